//! The blob file format: a small header (magic, format version, dtype, shape, checksum) followed
//! by the zstd-compressed little-endian payload. Blobs are content-addressed: the file name is the
//! blake3 checksum of dtype, shape and payload, so a blob is immutable and verifiable on its own.

use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::StoreError;

/// First bytes of every blob file.
pub const MAGIC: &[u8; 8] = b"RPBLOB\r\n";
/// Version of the blob layout; a layout change bumps it and older readers refuse newer blobs.
pub const BLOB_FORMAT_VERSION: u16 = 1;
/// Most dimensions a blob may have.
pub const MAX_DIMS: usize = 6;

/// Element type of a blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    U8,
    U16,
    U32,
    I32,
    I64,
    F32,
    F64,
}

impl DType {
    pub fn code(self) -> u8 {
        match self {
            DType::U8 => 1,
            DType::U16 => 2,
            DType::U32 => 3,
            DType::I32 => 4,
            DType::I64 => 5,
            DType::F32 => 6,
            DType::F64 => 7,
        }
    }

    pub fn from_code(code: u8) -> Option<DType> {
        Some(match code {
            1 => DType::U8,
            2 => DType::U16,
            3 => DType::U32,
            4 => DType::I32,
            5 => DType::I64,
            6 => DType::F32,
            7 => DType::F64,
            _ => return None,
        })
    }

    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::U16 => 2,
            DType::U32 | DType::I32 | DType::F32 => 4,
            DType::I64 | DType::F64 => 8,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "u8",
            DType::U16 => "u16",
            DType::U32 => "u32",
            DType::I32 => "i32",
            DType::I64 => "i64",
            DType::F32 => "f32",
            DType::F64 => "f64",
        }
    }

    pub fn parse(name: &str) -> Option<DType> {
        [DType::U8, DType::U16, DType::U32, DType::I32, DType::I64, DType::F32, DType::F64]
            .into_iter()
            .find(|d| d.name() == name)
    }
}

/// A type that can be stored in a blob.
pub trait Element: bytemuck::Pod + Send + Sync {
    const DTYPE: DType;
}

macro_rules! element {
    ($t:ty, $d:expr) => {
        impl Element for $t {
            const DTYPE: DType = $d;
        }
    };
}
element!(u8, DType::U8);
element!(u16, DType::U16);
element!(u32, DType::U32);
element!(i32, DType::I32);
element!(i64, DType::I64);
element!(f32, DType::F32);
element!(f64, DType::F64);

/// A typed N-dimensional array with its shape (row-major, last dimension fastest).
#[derive(Clone, Debug, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

impl<T: Element> Array<T> {
    /// Wraps data with a shape; `None` if the element count does not match.
    pub fn new(shape: Vec<usize>, data: Vec<T>) -> Option<Self> {
        (shape.iter().product::<usize>() == data.len()).then_some(Array { shape, data })
    }
}

/// An untyped array ready to be written: dtype, shape and little-endian bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct RawArray {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl RawArray {
    /// Converts a typed array (the store only runs on little-endian machines, checked at open).
    pub fn from_array<T: Element>(a: &Array<T>) -> Self {
        RawArray { dtype: T::DTYPE, shape: a.shape.clone(), bytes: bytemuck::cast_slice(&a.data).to_vec() }
    }

    /// Converts into a typed array, checking dtype.
    pub fn into_array<T: Element>(self) -> Result<Array<T>, String> {
        if self.dtype != T::DTYPE {
            return Err(format!("dtype is {}, expected {}", self.dtype.name(), T::DTYPE.name()));
        }
        let data: Vec<T> = match bytemuck::allocation::try_cast_vec(self.bytes) {
            Ok(v) => v,
            Err((_, bytes)) => bytemuck::pod_collect_to_vec(&bytes),
        };
        Ok(Array { shape: self.shape, data })
    }

    /// The content address: blake3 over dtype, shape and payload.
    pub fn checksum(&self) -> blake3::Hash {
        let mut h = blake3::Hasher::new();
        h.update(&[self.dtype.code(), self.shape.len() as u8]);
        for d in &self.shape {
            h.update(&(*d as u64).to_le_bytes());
        }
        h.update(&self.bytes);
        h.finalize()
    }
}

/// Metadata read from a blob header without decompressing the payload.
#[derive(Clone, Debug, PartialEq)]
pub struct BlobHeader {
    pub format_version: u16,
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub raw_len: u64,
    pub checksum: [u8; 32],
}

/// Where a blob with this hash lives below `blob_dir`.
pub fn blob_path(blob_dir: &Path, hash_hex: &str) -> PathBuf {
    blob_dir.join(&hash_hex[..2]).join(&hash_hex[2..])
}

/// Writes a blob into `blob_dir` (if not already there) through a temporary file in `tmp_dir`,
/// synced when `sync` is set, and then renamed into place. Returns the hex hash.
pub fn write_blob(
    blob_dir: &Path,
    tmp_dir: &Path,
    raw: &RawArray,
    level: i32,
    sync: bool,
) -> Result<String, StoreError> {
    if raw.shape.len() > MAX_DIMS {
        return Err(StoreError::Invalid(format!("blob has {} dimensions, at most {MAX_DIMS}", raw.shape.len())));
    }
    if raw.shape.iter().product::<usize>() * raw.dtype.size() != raw.bytes.len() {
        return Err(StoreError::Invalid(format!(
            "blob payload has {} bytes, shape {:?} of {} needs {}",
            raw.bytes.len(),
            raw.shape,
            raw.dtype.name(),
            raw.shape.iter().product::<usize>() * raw.dtype.size()
        )));
    }
    let hash = raw.checksum();
    let hex = hash.to_hex().to_string();
    let path = blob_path(blob_dir, &hex);
    // Already there (identical content): refresh its time instead, so that `gc`, which spares
    // recently written unreferenced blobs while a run is live, treats it as just written. If it
    // vanished meanwhile it is written afresh.
    if path.exists()
        && File::options().write(true).open(&path).and_then(|f| f.set_modified(std::time::SystemTime::now())).is_ok()
    {
        return Ok(hex);
    }
    let mut header = Vec::with_capacity(64);
    header.extend_from_slice(MAGIC);
    header.extend_from_slice(&BLOB_FORMAT_VERSION.to_le_bytes());
    header.push(raw.dtype.code());
    header.push(raw.shape.len() as u8);
    for d in &raw.shape {
        header.extend_from_slice(&(*d as u64).to_le_bytes());
    }
    header.extend_from_slice(&(raw.bytes.len() as u64).to_le_bytes());
    header.extend_from_slice(hash.as_bytes());
    let compressed = zstd::bulk::compress(&raw.bytes, level).map_err(|e| StoreError::io(&path, e))?;

    let parent = path.parent().expect("blob path has a parent");
    fs::create_dir_all(parent).map_err(|e| StoreError::io(parent, e))?;
    let mut tmp = tempfile_in(tmp_dir)?;
    let write = |f: &mut File| -> std::io::Result<()> {
        f.write_all(&header)?;
        f.write_all(&compressed)?;
        if sync { f.sync_all() } else { Ok(()) }
    };
    // A failed write (out of space, …) leaves no temporary file behind.
    if let Err(e) = write(&mut tmp.1) {
        drop(tmp.1);
        let _ = fs::remove_file(&tmp.0);
        return Err(StoreError::io(&tmp.0, e));
    }
    drop(tmp.1);
    if let Err(e) = fs::rename(&tmp.0, &path) {
        let _ = fs::remove_file(&tmp.0);
        return Err(StoreError::io(&path, e));
    }
    if sync {
        sync_dir(parent);
    }
    Ok(hex)
}

/// Creates a uniquely named temporary file in `dir`.
pub(crate) fn tempfile_in(dir: &Path) -> Result<(PathBuf, File), StoreError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let path = dir.join(format!("blob-{}-{n}.tmp", std::process::id()));
    let f = File::options().write(true).create_new(true).open(&path).map_err(|e| StoreError::io(&path, e))?;
    Ok((path, f))
}

/// Makes a rename durable; failures only weaken durability against power loss, not correctness.
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

fn corrupt(path: &Path, reason: impl Into<String>) -> StoreError {
    StoreError::CorruptBlob { path: path.to_path_buf(), reason: reason.into() }
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<(BlobHeader, usize), StoreError> {
    let need = |n: usize| -> Result<(), StoreError> {
        if bytes.len() < n { Err(corrupt(path, format!("truncated header ({} bytes)", bytes.len()))) } else { Ok(()) }
    };
    need(12)?;
    if &bytes[..8] != MAGIC {
        return Err(corrupt(path, "not a rightplace blob (bad magic)"));
    }
    let format_version = u16::from_le_bytes([bytes[8], bytes[9]]);
    if format_version > BLOB_FORMAT_VERSION {
        return Err(StoreError::NewerFormat {
            path: path.to_path_buf(),
            what: "blob",
            found: format_version as u32,
            supported: BLOB_FORMAT_VERSION as u32,
        });
    }
    let dtype =
        DType::from_code(bytes[10]).ok_or_else(|| corrupt(path, format!("unknown dtype code {}", bytes[10])))?;
    let ndim = bytes[11] as usize;
    if ndim > MAX_DIMS {
        return Err(corrupt(path, format!("{ndim} dimensions")));
    }
    let mut off = 12;
    need(off + ndim * 8 + 8 + 32)?;
    let mut shape = Vec::with_capacity(ndim);
    for _ in 0..ndim {
        shape.push(u64::from_le_bytes(bytes[off..off + 8].try_into().unwrap()) as usize);
        off += 8;
    }
    let raw_len = u64::from_le_bytes(bytes[off..off + 8].try_into().unwrap());
    off += 8;
    let checksum: [u8; 32] = bytes[off..off + 32].try_into().unwrap();
    off += 32;
    let expected = shape.iter().try_fold(dtype.size() as u64, |acc, d| acc.checked_mul(*d as u64));
    if expected != Some(raw_len) {
        return Err(corrupt(path, format!("payload length {raw_len} does not match shape {shape:?}")));
    }
    Ok((BlobHeader { format_version, dtype, shape, raw_len, checksum }, off))
}

/// Reads only the header of a blob.
pub fn read_header(path: &Path) -> Result<BlobHeader, StoreError> {
    let mut f = File::open(path).map_err(|e| StoreError::io(path, e))?;
    let mut buf = [0u8; 12 + MAX_DIMS * 8 + 40];
    let mut n = 0;
    while n < buf.len() {
        let r = f.read(&mut buf[n..]).map_err(|e| StoreError::io(path, e))?;
        if r == 0 {
            break;
        }
        n += r;
    }
    parse_header(path, &buf[..n]).map(|(h, _)| h)
}

/// Reads and fully verifies a blob: header, decompression, length and checksum (which must also
/// equal the name the blob was asked for).
pub fn read_blob(path: &Path, expected_hex: &str) -> Result<RawArray, StoreError> {
    let bytes = fs::read(path).map_err(|e| StoreError::io(path, e))?;
    let (header, off) = parse_header(path, &bytes)?;
    let payload = zstd::bulk::decompress(&bytes[off..], header.raw_len as usize)
        .map_err(|e| corrupt(path, format!("zstd payload does not decompress: {e}")))?;
    if payload.len() as u64 != header.raw_len {
        return Err(corrupt(path, format!("payload is {} bytes, header says {}", payload.len(), header.raw_len)));
    }
    let raw = RawArray { dtype: header.dtype, shape: header.shape, bytes: payload };
    let hash = raw.checksum();
    if hash.as_bytes() != &header.checksum || hash.to_hex().as_str() != expected_hex {
        return Err(corrupt(path, "checksum mismatch"));
    }
    Ok(raw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtype_codes_round_trip() {
        for d in [DType::U8, DType::U16, DType::U32, DType::I32, DType::I64, DType::F32, DType::F64] {
            assert_eq!(DType::from_code(d.code()), Some(d));
            assert_eq!(DType::parse(d.name()), Some(d));
        }
        assert_eq!(DType::from_code(0), None);
    }

    #[test]
    fn truncated_and_foreign_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let raw = RawArray::from_array(&Array::new(vec![2, 3], vec![1.0f32; 6]).unwrap());
        let tmp = dir.path().join("tmp");
        fs::create_dir_all(&tmp).unwrap();
        let hex = write_blob(dir.path(), &tmp, &raw, 3, true).unwrap();
        let path = blob_path(dir.path(), &hex);
        let full = fs::read(&path).unwrap();
        for cut in [0, 5, 11, 30, full.len() - 1] {
            fs::write(&path, &full[..cut]).unwrap();
            let e = read_blob(&path, &hex).unwrap_err();
            assert!(matches!(e, StoreError::CorruptBlob { .. }), "cut {cut}: {e}");
            assert!(e.to_string().contains(&hex[2..]), "{e}");
        }
        fs::write(&path, b"hello world, not a blob at all").unwrap();
        assert!(read_blob(&path, &hex).unwrap_err().to_string().contains("bad magic"));
    }
}
