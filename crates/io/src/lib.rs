//! Bounded file reads. Every reader of a dataset file whose size follows from its header or its
//! sensor, and every reader of a text file, goes through these, so a file far larger than it can
//! be (a symlink to `/dev/zero`, a damaged or wrong file) is refused after at most `limit + 1`
//! bytes instead of filling the memory or reading forever.
//!
//! The errors are [`std::io::Error`]s of kind `InvalidData` whose message says what is wrong
//! (the callers add the file name as for any other I/O error).

use std::io::{self, BufRead, BufReader, Read};
use std::path::Path;

/// Default bounds of a text file (a manifest, a kapture table, a candidate list).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TextLimits {
    /// Largest file, in bytes.
    pub max_bytes: u64,
    /// Longest line, in bytes (without its line break).
    pub max_line: usize,
}

impl TextLimits {
    /// 256 MiB and lines of 64 KiB: far above any real table (a kapture records file of a
    /// million images is about 60 MB), far below what would exhaust the memory.
    pub const DEFAULT: TextLimits = TextLimits { max_bytes: 256 << 20, max_line: 64 << 10 };
}

fn too_large(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, message)
}

/// Reads the whole file if it has at most `limit` bytes; `what` completes the message ("a
/// 640 x 480 float32 depth map has"). A regular file is judged by its size before anything is
/// read; anything else (a device, a pipe) by reading at most `limit + 1` bytes.
pub fn read_at_most(path: &Path, limit: u64, what: &str) -> io::Result<Vec<u8>> {
    let f = std::fs::File::open(path)?;
    let meta = f.metadata()?;
    if meta.is_file() && meta.len() > limit {
        return Err(too_large(format!("{} bytes, more than the {limit} bytes {what}", meta.len())));
    }
    let mut out = Vec::with_capacity(if meta.is_file() { meta.len() as usize } else { 0 });
    f.take(limit + 1).read_to_end(&mut out)?;
    if out.len() as u64 > limit {
        let kind = if meta.is_file() { "the file grew while read" } else { "not a regular file" };
        return Err(too_large(format!("more than the {limit} bytes {what} ({kind})")));
    }
    Ok(out)
}

/// Reads a UTF-8 text file within `limits`: a file over `max_bytes` or a line over `max_line`
/// is an error (naming the line), found while streaming, so a file without line breaks such as
/// `/dev/zero` fails after `max_line` bytes.
pub fn read_text(path: &Path, limits: TextLimits) -> io::Result<String> {
    let f = std::fs::File::open(path)?;
    let meta = f.metadata()?;
    if meta.is_file() && meta.len() > limits.max_bytes {
        return Err(too_large(format!(
            "{} bytes, more than the {} bytes a text file may have",
            meta.len(),
            limits.max_bytes
        )));
    }
    let mut r = BufReader::new(f.take(limits.max_bytes + 1));
    let mut bytes = Vec::new();
    let mut line = 1usize;
    let mut line_len = 0usize;
    loop {
        let chunk = r.fill_buf()?;
        if chunk.is_empty() {
            break;
        }
        for &b in chunk {
            if b == b'\n' {
                line += 1;
                line_len = 0;
            } else {
                line_len += 1;
                if line_len > limits.max_line {
                    return Err(too_large(format!(
                        "line {line} is longer than {} bytes (not a text file of this format?)",
                        limits.max_line
                    )));
                }
            }
        }
        let n = chunk.len();
        bytes.extend_from_slice(chunk);
        r.consume(n);
        if bytes.len() as u64 > limits.max_bytes {
            return Err(too_large(format!("more than the {} bytes a text file may have", limits.max_bytes)));
        }
    }
    String::from_utf8(bytes).map_err(|e| {
        let line = e.as_bytes()[..e.utf8_error().valid_up_to()].iter().filter(|b| **b == b'\n').count() + 1;
        io::Error::new(io::ErrorKind::InvalidData, format!("line {line} is not valid UTF-8"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_the_limit_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, vec![7u8; 100]).unwrap();
        assert_eq!(read_at_most(&p, 100, "x").unwrap().len(), 100);
        let e = read_at_most(&p, 99, "a 3 x 33 map has").unwrap_err();
        assert_eq!(e.to_string(), "100 bytes, more than the 99 bytes a 3 x 33 map has");
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
    }

    #[test]
    fn a_device_is_read_to_the_limit_only() {
        let e = read_at_most(Path::new("/dev/zero"), 1 << 20, "a depth map has").unwrap_err();
        assert_eq!(e.to_string(), "more than the 1048576 bytes a depth map has (not a regular file)");
        let t = TextLimits { max_bytes: 1 << 30, max_line: 1000 };
        let e = read_text(Path::new("/dev/zero"), t).unwrap_err();
        assert_eq!(e.to_string(), "line 1 is longer than 1000 bytes (not a text file of this format?)");
    }

    #[test]
    fn text_limits_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.txt");
        std::fs::write(&p, "a\nbb\nccccc\n").unwrap();
        let t = |max_bytes, max_line| read_text(&p, TextLimits { max_bytes, max_line });
        assert_eq!(t(100, 5).unwrap(), "a\nbb\nccccc\n");
        assert_eq!(
            t(100, 4).unwrap_err().to_string(),
            "line 3 is longer than 4 bytes (not a text file of this format?)"
        );
        assert_eq!(t(10, 5).unwrap_err().to_string(), "11 bytes, more than the 10 bytes a text file may have");
        std::fs::write(&p, b"ok\n\xff\n").unwrap();
        assert_eq!(t(100, 5).unwrap_err().to_string(), "line 2 is not valid UTF-8");
    }
}
