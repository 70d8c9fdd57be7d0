//! Minimal `.npy` (NumPy format 1.0/2.0) reader and writer for little-endian float32 arrays.

use crate::error::{DatasetError, Result, io_err};
use std::path::Path;

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Header (magic + version + length + dict) is padded to a multiple of this.
const HEADER_ALIGN: usize = 64;

/// Encodes a C-order float32 array.
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat((HEADER_ALIGN - unpadded % HEADER_ALIGN) % HEADER_ALIGN));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes a float32 array to `path`.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    std::fs::write(path, encode_f32(shape, data)).map_err(|e| io_err(path, e))
}

/// Longest header read (format 2.0 allows 4 GiB; NumPy writes a few hundred bytes).
const MAX_HEADER: usize = 1 << 16;

/// Reads a float32 array of at most `max_elements` values: `(shape, data)`. A larger file (or a
/// device such as `/dev/zero`) is refused without being read whole.
pub fn read_f32_at_most(path: &Path, max_elements: usize) -> Result<(Vec<usize>, Vec<f32>)> {
    let limit = (MAX_HEADER + 12 + max_elements.saturating_mul(4)) as u64;
    let what = format!("an .npy file of at most {max_elements} float32 values has");
    let bytes = rp_io::read_at_most(path, limit, &what).map_err(|e| io_err(path, e))?;
    decode_f32(&bytes).map_err(|message| DatasetError::Npy { path: path.to_path_buf(), message })
}

/// Decodes a float32 array from bytes.
pub fn decode_f32(bytes: &[u8]) -> std::result::Result<(Vec<usize>, Vec<f32>), String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not an .npy file (bad magic)".into());
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated header".into());
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(format!("unsupported format version {v}")),
    };
    let end = start + header_len;
    if bytes.len() < end {
        return Err("truncated header".into());
    }
    let header = std::str::from_utf8(&bytes[start..end]).map_err(|_| "header is not text".to_string())?;
    let descr = dict_value(header, "descr").ok_or("header has no descr")?;
    if !descr.contains("<f4") {
        return Err(format!("dtype {descr} is not little-endian float32 ('<f4')"));
    }
    let fortran = dict_value(header, "fortran_order").ok_or("header has no fortran_order")?;
    if fortran.trim().starts_with("True") {
        return Err("Fortran-order arrays are not supported".into());
    }
    let shape_text = dict_value(header, "shape").ok_or("header has no shape")?;
    let inner = shape_text.trim().trim_start_matches('(');
    let inner = inner.split(')').next().unwrap_or("");
    let shape: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape entry {s:?}")))
        .collect::<std::result::Result<_, _>>()?;
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("shape overflows")?;
    let need = count.checked_mul(4).ok_or("shape overflows")?;
    let body = &bytes[end..];
    if body.len() != need {
        return Err(format!("data has {} bytes, shape {shape:?} needs {need} (truncated?)", body.len()));
    }
    let data = body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok((shape, data))
}

/// The text after `'key':` up to the next top-level comma (or the closing tuple for shape).
fn dict_value<'h>(header: &'h str, key: &str) -> Option<&'h str> {
    let pat = format!("'{key}':");
    let i = header.find(&pat)? + pat.len();
    let rest = &header[i..];
    if rest.trim_start().starts_with('(') {
        let close = rest.find(')')?;
        return Some(&rest[..=close]);
    }
    Some(rest.split(',').next().unwrap_or(rest))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_nan() {
        let data = vec![1.0, f32::NAN, -2.5, 0.0, 3.0, 4.0];
        let bytes = encode_f32(&[1, 2, 3], &data);
        assert_eq!((bytes.len() - data.len() * 4) % HEADER_ALIGN, 0);
        let (shape, back) = decode_f32(&bytes).unwrap();
        assert_eq!(shape, vec![1, 2, 3]);
        assert!(back[1].is_nan());
        assert_eq!(back[2], -2.5);
        assert!(decode_f32(&bytes[..bytes.len() - 1]).unwrap_err().contains("truncated"));
        assert!(decode_f32(b"hello world").is_err());
    }
}
