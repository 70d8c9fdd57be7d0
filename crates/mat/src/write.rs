//! Writer for Level-5 MAT files: v6 (uncompressed) or v7 (one zlib element per variable),
//! little- or big-endian, for numeric, logical, char, cell and struct values.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use flate2::Compression;
use flate2::write::ZlibEncoder;

use crate::error::{ErrorKind, MatError};
use crate::format::{Endian, FLAG_LOGICAL, HEADER_TEXT_LEN, MiType, VERSION_5, pad8};
use crate::value::{NumericData, Value};

/// Bytes encoded per chunk while writing numeric data.
const CHUNK_VALUES: usize = 8192;
/// MATLAB's limit on variable and field name length.
const MAX_NAME_LEN: usize = 63;
/// mxCHAR_CLASS, mxCELL_CLASS, mxSTRUCT_CLASS and mxUINT8_CLASS (logicals).
const MX_CELL: u32 = 1;
const MX_STRUCT: u32 = 2;
const MX_CHAR: u32 = 4;
const MX_UINT8: u32 = 9;

/// Options for [`MatWriter`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteOptions {
    /// Write each variable as a zlib-compressed element (what MATLAB's `save -v7` does).
    pub compress: bool,
    /// zlib level 0–9 when compressing.
    pub compression_level: u32,
    /// Byte order of the file (readers handle both; little-endian is the norm).
    pub endian: Endian,
    /// Descriptive text at the start of the header (truncated to 116 bytes). Fixed by default
    /// so that equal inputs give identical files.
    pub header_text: String,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            compress: true,
            compression_level: 6,
            endian: Endian::Little,
            header_text: "MATLAB 5.0 MAT-file, written by rp-mat".to_string(),
        }
    }
}

impl WriteOptions {
    /// Uncompressed (v6-style) options.
    pub fn uncompressed() -> Self {
        WriteOptions { compress: false, ..WriteOptions::default() }
    }
}

/// Writes a MAT file variable by variable. The header is written by [`MatWriter::new`].
pub struct MatWriter<W: Write> {
    w: W,
    opts: WriteOptions,
    target: PathBuf,
}

impl<W: Write> MatWriter<W> {
    /// Start a file on `w`; `target` names it in error messages.
    pub fn new(mut w: W, target: impl Into<PathBuf>, opts: WriteOptions) -> Result<Self, MatError> {
        let target = target.into();
        let mut header = [b' '; 128];
        let text = opts.header_text.as_bytes();
        let n = text.len().min(HEADER_TEXT_LEN);
        header[..n].copy_from_slice(&text[..n]);
        header[HEADER_TEXT_LEN..HEADER_TEXT_LEN + 8].fill(0);
        header[124..126].copy_from_slice(&opts.endian.u16_bytes(VERSION_5));
        header[126..128].copy_from_slice(match opts.endian {
            Endian::Little => b"IM",
            Endian::Big => b"MI",
        });
        w.write_all(&header).map_err(|e| ErrorKind::Io(e).in_file(&target))?;
        Ok(MatWriter { w, opts, target })
    }

    /// Append one variable.
    pub fn write_variable(&mut self, name: &str, value: &Value) -> Result<(), MatError> {
        self.write_variable_inner(name, value).map_err(|k| k.in_file(&self.target))
    }

    fn write_variable_inner(&mut self, name: &str, value: &Value) -> Result<(), ErrorKind> {
        check_name(name, "variable")?;
        validate(value, name)?;
        let size = matrix_size(name, value);
        let size32 = u32::try_from(size).map_err(|_| {
            ErrorKind::Write(format!(
                "variable `{name}` needs {size} bytes; a Level-5 MAT element holds at most 4 GiB \
                 (MATLAB itself limits variables to 2 GiB in v6/v7 files)"
            ))
        })?;
        let endian = self.opts.endian;
        if self.opts.compress {
            let level = Compression::new(self.opts.compression_level.min(9));
            let mut enc = Enc { w: ZlibEncoder::new(Vec::new(), level), endian };
            enc.matrix(name, value, size32)?;
            let bytes = enc.w.finish()?;
            let n = u32::try_from(bytes.len())
                .map_err(|_| ErrorKind::Write(format!("compressed variable `{name}` exceeds 4 GiB")))?;
            self.w.write_all(&endian.u32_bytes(MiType::Compressed as u32))?;
            self.w.write_all(&endian.u32_bytes(n))?;
            self.w.write_all(&bytes)?;
        } else {
            let mut enc = Enc { w: &mut self.w, endian };
            enc.matrix(name, value, size32)?;
        }
        Ok(())
    }

    /// Flush and return the inner writer.
    pub fn finish(mut self) -> Result<W, MatError> {
        self.w.flush().map_err(|e| ErrorKind::Io(e).in_file(&self.target))?;
        Ok(self.w)
    }
}

/// Write a whole file to `w` (`target` names it in error messages).
pub fn write_to<W: Write>(
    w: W,
    target: impl Into<PathBuf>,
    vars: &[(&str, &Value)],
    opts: &WriteOptions,
) -> Result<W, MatError> {
    let mut mw = MatWriter::new(w, target, opts.clone())?;
    for (name, v) in vars {
        mw.write_variable(name, v)?;
    }
    mw.finish()
}

/// Create (or truncate) `path` and write the variables. Not atomic: for that, write to a
/// temporary file in the same folder and rename it.
pub fn write_file(path: impl AsRef<Path>, vars: &[(&str, &Value)], opts: &WriteOptions) -> Result<(), MatError> {
    let path = path.as_ref();
    let f = File::create(path).map_err(|e| ErrorKind::Io(e).in_file(path))?;
    let w = write_to(BufWriter::new(f), path, vars, opts)?;
    w.into_inner()
        .map_err(|e| ErrorKind::Io(e.into_error()).in_file(path))?
        .sync_all()
        .map_err(|e| ErrorKind::Io(e).in_file(path))
}

fn check_name(name: &str, what: &str) -> Result<(), ErrorKind> {
    let mut chars = name.chars();
    let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && name.len() <= MAX_NAME_LEN;
    if ok {
        Ok(())
    } else {
        Err(ErrorKind::Write(format!(
            "invalid {what} name `{name}`: MATLAB names start with a letter, hold only letters, \
             digits and underscores, and have at most {MAX_NAME_LEN} characters"
        )))
    }
}

/// Check dims against data everywhere in the tree before writing anything.
fn validate(v: &Value, path: &str) -> Result<(), ErrorKind> {
    let dims = v.dims();
    let numel = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let len = match v {
        Value::Numeric(a) => a.data.len(),
        Value::Logical(a) => a.data.len(),
        Value::Char(a) => a.data.len(),
        Value::Cell(a) => a.data.len(),
        Value::Struct(a) => a.values.len() / a.field_names.len().max(1),
    };
    if dims.len() < 2 || numel != Some(len) || dims.iter().any(|&d| d > i32::MAX as usize) {
        return Err(ErrorKind::Write(format!("`{path}`: dims {dims:?} do not match its {len} elements")));
    }
    match v {
        Value::Cell(c) => {
            for (i, e) in c.data.iter().enumerate() {
                validate(e, &format!("{path}{{{}}}", i + 1))?;
            }
        }
        Value::Struct(s) => {
            if s.values.len() != len * s.field_names.len() {
                return Err(ErrorKind::Write(format!(
                    "`{path}`: {} values for {len} elements × {} fields",
                    s.values.len(),
                    s.field_names.len()
                )));
            }
            for f in &s.field_names {
                check_name(f, "field")?;
            }
            let nf = s.field_names.len();
            for (i, e) in s.values.iter().enumerate() {
                validate(e, &format!("{path}({}).{}", i / nf + 1, s.field_names[i % nf]))?;
            }
        }
        _ => {}
    }
    Ok(())
}

/// Bytes of a data element (tag included, padded), as written by [`Enc::element`].
fn element_size(nbytes: u64) -> u64 {
    if nbytes <= 4 { 8 } else { 8 + pad8(nbytes) }
}

fn numeric_mi(d: &NumericData) -> MiType {
    d.class().mi_type()
}

/// Bytes of the content of a miMATRIX element (its tag excluded).
fn matrix_size(name: &str, v: &Value) -> u64 {
    let header = 16 + element_size(4 * v.dims().len() as u64) + element_size(name.len() as u64);
    let body = match v {
        Value::Numeric(a) => element_size(a.data.len() as u64 * numeric_mi(&a.data).size() as u64),
        Value::Logical(a) => element_size(a.data.len() as u64),
        Value::Char(a) => element_size(char_payload(&a.data, Endian::Little).1.len() as u64),
        Value::Cell(c) => c.data.iter().map(|e| 8 + matrix_size("", e)).sum(),
        Value::Struct(s) => {
            let len = field_name_len(&s.field_names);
            element_size(4)
                + element_size((len * s.field_names.len()) as u64)
                + s.values.iter().map(|e| 8 + matrix_size("", e)).sum::<u64>()
        }
    };
    header + body
}

/// Char data as miUTF8 (what scipy writes and MATLAB reads; scipy misreads non-ASCII
/// miUINT16 data by default), or as miUINT16 code units when the text is not valid UTF-16.
fn char_payload(units: &[u16], endian: Endian) -> (MiType, Vec<u8>) {
    match String::from_utf16(units) {
        Ok(s) => (MiType::Utf8, s.into_bytes()),
        Err(_) => {
            let mut b = Vec::with_capacity(2 * units.len());
            for &u in units {
                b.extend_from_slice(&endian.u16_bytes(u));
            }
            (MiType::UInt16, b)
        }
    }
}

/// Bytes reserved per field name: longest name plus a terminating NUL.
fn field_name_len(names: &[String]) -> usize {
    names.iter().map(String::len).max().unwrap_or(0) + 1
}

struct Enc<W: Write> {
    w: W,
    endian: Endian,
}

impl<W: Write> Enc<W> {
    fn u32(&mut self, v: u32) -> io::Result<()> {
        self.w.write_all(&self.endian.u32_bytes(v))
    }

    /// A data element from raw bytes already in file byte order.
    fn element(&mut self, ty: MiType, bytes: &[u8]) -> io::Result<()> {
        let n = bytes.len() as u32;
        if n <= 4 {
            self.u32((n << 16) | ty as u32)?;
            let mut d = [0u8; 4];
            d[..bytes.len()].copy_from_slice(bytes);
            self.w.write_all(&d)
        } else {
            self.u32(ty as u32)?;
            self.u32(n)?;
            self.w.write_all(bytes)?;
            self.pad(u64::from(n))
        }
    }

    fn pad(&mut self, n: u64) -> io::Result<()> {
        let p = (pad8(n) - n) as usize;
        self.w.write_all(&[0u8; 8][..p])
    }

    fn matrix(&mut self, name: &str, v: &Value, size: u32) -> Result<(), ErrorKind> {
        self.u32(MiType::Matrix as u32)?;
        self.u32(size)?;
        let (class, logical) = match v {
            Value::Numeric(a) => (u32::from(a.class().mx_code()), false),
            Value::Logical(_) => (MX_UINT8, true),
            Value::Char(_) => (MX_CHAR, false),
            Value::Cell(_) => (MX_CELL, false),
            Value::Struct(_) => (MX_STRUCT, false),
        };
        let flags = class | if logical { FLAG_LOGICAL } else { 0 };
        let mut fb = Vec::with_capacity(8);
        fb.extend_from_slice(&self.endian.u32_bytes(flags));
        fb.extend_from_slice(&[0u8; 4]);
        self.element(MiType::UInt32, &fb)?;
        let mut db = Vec::with_capacity(4 * v.dims().len());
        for &d in v.dims() {
            // validate() has checked that every dim fits in i32.
            db.extend_from_slice(&self.endian.u32_bytes(d as u32));
        }
        self.element(MiType::Int32, &db)?;
        self.element(MiType::Int8, name.as_bytes())?;
        match v {
            Value::Numeric(a) => self.numeric(&a.data)?,
            Value::Logical(a) => {
                let b: Vec<u8> = a.data.iter().map(|&x| u8::from(x)).collect();
                self.element(MiType::UInt8, &b)?;
            }
            Value::Char(a) => {
                let (ty, b) = char_payload(&a.data, self.endian);
                self.element(ty, &b)?;
            }
            Value::Cell(c) => {
                for e in &c.data {
                    self.nested(e)?;
                }
            }
            Value::Struct(s) => {
                let len = field_name_len(&s.field_names);
                self.element(MiType::Int32, &self.endian.u32_bytes(len as u32))?;
                let mut names = vec![0u8; len * s.field_names.len()];
                for (i, f) in s.field_names.iter().enumerate() {
                    names[i * len..i * len + f.len()].copy_from_slice(f.as_bytes());
                }
                self.element(MiType::Int8, &names)?;
                for e in &s.values {
                    self.nested(e)?;
                }
            }
        }
        Ok(())
    }

    fn nested(&mut self, v: &Value) -> Result<(), ErrorKind> {
        let size = matrix_size("", v);
        let size = u32::try_from(size)
            .map_err(|_| ErrorKind::Write(format!("nested value needs {size} bytes (over 4 GiB)")))?;
        self.matrix("", v, size)
    }

    fn numeric(&mut self, d: &NumericData) -> io::Result<()> {
        let ty = numeric_mi(d);
        let nbytes = (d.len() * ty.size()) as u64;
        if nbytes <= 4 {
            let mut b = Vec::with_capacity(4);
            encode_all(d, self.endian, 0, d.len(), &mut b);
            return self.element(ty, &b);
        }
        self.u32(ty as u32)?;
        self.u32(nbytes as u32)?;
        let mut buf = Vec::with_capacity(CHUNK_VALUES * 8);
        let mut start = 0;
        while start < d.len() {
            let end = (start + CHUNK_VALUES).min(d.len());
            buf.clear();
            encode_all(d, self.endian, start, end, &mut buf);
            self.w.write_all(&buf)?;
            start = end;
        }
        self.pad(nbytes)
    }
}

/// Encode values `start..end` of `d` in file byte order.
fn encode_all(d: &NumericData, endian: Endian, start: usize, end: usize, out: &mut Vec<u8>) {
    macro_rules! enc {
        ($v:ident) => {
            match endian {
                Endian::Little => {
                    for x in &$v[start..end] {
                        out.extend_from_slice(&x.to_le_bytes());
                    }
                }
                Endian::Big => {
                    for x in &$v[start..end] {
                        out.extend_from_slice(&x.to_be_bytes());
                    }
                }
            }
        };
    }
    match d {
        NumericData::F64(v) => enc!(v),
        NumericData::F32(v) => enc!(v),
        NumericData::I8(v) => enc!(v),
        NumericData::U8(v) => enc!(v),
        NumericData::I16(v) => enc!(v),
        NumericData::U16(v) => enc!(v),
        NumericData::I32(v) => enc!(v),
        NumericData::U32(v) => enc!(v),
        NumericData::I64(v) => enc!(v),
        NumericData::U64(v) => enc!(v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::{MatReader, ReadOptions};
    use crate::value::{CharArray, LogicalArray, NumericArray, StructArray};
    use std::io::Cursor;

    fn sample() -> Vec<(&'static str, Value)> {
        let img_list = StructArray::row(
            &["queryname", "topNname", "topNscore", "P"],
            vec![
                vec![
                    Value::string("query/IMG_0731.JPG"),
                    Value::cell_row(vec![Value::string("DUC1/a.jpg"), Value::string("DUC2/b.jpg")]),
                    Value::row(vec![0.9, 0.5]),
                    Value::cell_row(vec![
                        Value::numeric(vec![3, 4], (0..12).map(f64::from).collect::<Vec<_>>()).unwrap(),
                        Value::numeric(vec![3, 4], vec![f64::NAN; 12]).unwrap(),
                    ]),
                ],
                vec![Value::string("q2"), Value::cell_row(vec![]), Value::empty(), Value::cell_row(vec![])],
            ],
        )
        .unwrap();
        vec![
            ("d", Value::numeric(vec![2, 3], vec![1.0, f64::NAN, f64::INFINITY, -0.0, 5.5, -1e300]).unwrap()),
            ("s", Value::row(vec![1.5f32, -2.0])),
            ("u8", Value::numeric(vec![1, 2, 2], vec![0u8, 1, 254, 255]).unwrap()),
            ("i64", Value::row(vec![i64::MIN, i64::MAX, 0])),
            ("u16", Value::scalar(0.0)),
            ("b", Value::Logical(LogicalArray { dims: vec![1, 3], data: vec![true, false, true] })),
            ("c", Value::string("hello, wörld")),
            ("rows", Value::Char(CharArray::from_rows(&["ab", "cde"]))),
            // A lone surrogate is not UTF-8-encodable: written as miUINT16 code units instead.
            ("lone", Value::Char(CharArray { dims: vec![1, 2], data: vec![0xD800, 0x41] })),
            ("e", Value::empty()),
            ("nd", Value::Numeric(NumericArray::new(vec![2, 1, 2, 2], vec![1i16, 2, 3, 4, 5, 6, 7, 8]).unwrap())),
            ("ImgList", Value::Struct(img_list)),
        ]
    }

    fn roundtrip(opts: &WriteOptions) {
        let vars = sample();
        let refs: Vec<(&str, &Value)> = vars.iter().map(|(n, v)| (*n, v)).collect();
        let bytes = write_to(Vec::new(), "mem.mat", &refs, opts).unwrap();
        let mut r = MatReader::new(Cursor::new(bytes), "mem.mat").unwrap();
        assert_eq!(r.endian(), opts.endian);
        let got = r.read_all(&ReadOptions::default()).unwrap();
        assert_eq!(got.len(), vars.len());
        for ((n1, v1), (n2, v2)) in vars.iter().zip(&got) {
            assert_eq!(n1, n2);
            // NaN != NaN, so compare the debug text (identical bit patterns print the same).
            assert_eq!(format!("{v1:?}"), format!("{v2:?}"), "{n1}");
        }
        let infos = r.variables().unwrap();
        assert_eq!(infos[0].dims, vec![2, 3]);
        assert_eq!(infos.iter().all(|i| i.compressed), opts.compress);
    }

    #[test]
    fn roundtrip_all_layouts() {
        for compress in [false, true] {
            for endian in [Endian::Little, Endian::Big] {
                roundtrip(&WriteOptions { compress, endian, ..WriteOptions::default() });
            }
        }
    }

    #[test]
    fn output_is_deterministic() {
        let vars = sample();
        let refs: Vec<(&str, &Value)> = vars.iter().map(|(n, v)| (*n, v)).collect();
        let a = write_to(Vec::new(), "a", &refs, &WriteOptions::default()).unwrap();
        let b = write_to(Vec::new(), "b", &refs, &WriteOptions::default()).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn rejects_bad_names_and_dims() {
        let v = Value::scalar(1.0);
        let e = write_to(Vec::new(), "out.mat", &[("1x", &v)], &WriteOptions::default()).unwrap_err();
        assert!(e.to_string().contains("out.mat") && e.to_string().contains("`1x`"), "{e}");
        let bad = Value::Numeric(NumericArray { dims: vec![2, 2], data: NumericData::F64(vec![1.0]) });
        let cell = Value::cell_row(vec![bad]);
        let e = write_to(Vec::new(), "out.mat", &[("x", &cell)], &WriteOptions::default()).unwrap_err();
        assert!(e.to_string().contains("x{1}"), "{e}");
    }

    #[test]
    fn uncompressed_size_matches_bytes_written() {
        let vars = sample();
        for (n, v) in &vars {
            let bytes = write_to(Vec::new(), "m", &[(n, v)], &WriteOptions::uncompressed()).unwrap();
            assert_eq!(bytes.len() as u64, 128 + 8 + matrix_size(n, v), "{n}");
        }
    }
}
