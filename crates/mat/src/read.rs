//! Reader for Level-5 MAT files (v6 uncompressed and v7 zlib-compressed, either byte order),
//! streaming each variable's data straight into its destination vector.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use std::cell::RefCell;
use std::rc::Rc;

use flate2::read::ZlibDecoder;

use crate::error::{ErrorKind, Location, MatError};
use crate::format::{
    Class, Endian, FLAG_COMPLEX, FLAG_LOGICAL, HDF5_SIGNATURE, HEADER_LEN, HEADER_TEXT_LEN, MiType, NumericClass,
    VERSION_5, VERSION_73, pad8,
};
use crate::value::{CellArray, CharArray, LogicalArray, NumericArray, NumericData, StructArray, Value};

/// Deepest nesting of cells/structs accepted (guards the stack against crafted files).
const MAX_DEPTH: usize = 64;
/// Bytes decoded per chunk while streaming numeric data.
const CHUNK_BYTES: usize = 256 * 1024;
/// zlib cannot expand data by more than about 1032:1; anything claiming more is corrupt.
const MAX_ZLIB_RATIO: u64 = 1032;
/// Slack added to the decompressed-size bound for tiny compressed elements.
const ZLIB_BOUND_SLACK: u64 = 1 << 20;
/// Each element of a cell or struct takes at least one 8-byte tag.
const MIN_ELEMENT_BYTES: u64 = 8;

/// How to store numeric data while reading.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Store `double` arrays as f32 (`NumericData::F32`), converting while streaming, so that
    /// a large scan never exists as f64 in memory. Other classes are kept as they are.
    pub doubles_as_f32: bool,
}

/// A variable found by [`list_variables`] / [`MatReader::variables`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VariableInfo {
    pub name: String,
    pub class: Class,
    /// Dimensions in MATLAB order.
    pub dims: Vec<usize>,
    /// Stored in a zlib-compressed element (v7).
    pub compressed: bool,
    /// File offset of the variable's top-level element tag.
    pub offset: u64,
}

#[derive(Debug, Clone, Copy)]
struct TopElement {
    offset: u64,
    ty: u32,
    nbytes: u64,
}

/// A Level-5 MAT file opened for reading. The header and the list of top-level elements are
/// read at open; variables are decoded on request, skipping the others by seeking.
pub struct MatReader<R> {
    r: R,
    file: PathBuf,
    endian: Endian,
    elements: Vec<TopElement>,
}

impl MatReader<BufReader<File>> {
    /// Open a file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, MatError> {
        let path = path.as_ref();
        let f = File::open(path).map_err(|e| ErrorKind::Io(e).in_file(path))?;
        MatReader::new(BufReader::with_capacity(CHUNK_BYTES, f), path)
    }
}

impl<R: Read + Seek> MatReader<R> {
    /// Read from any seekable stream; `name` is used in error messages.
    pub fn new(mut r: R, name: impl Into<PathBuf>) -> Result<Self, MatError> {
        let file = name.into();
        let (endian, elements) = scan(&mut r).map_err(|k| k.in_file(&file))?;
        Ok(MatReader { r, file, endian, elements })
    }

    /// Byte order of the file.
    pub fn endian(&self) -> Endian {
        self.endian
    }

    /// Name, class and dims of every variable (decompresses only each variable's first bytes).
    pub fn variables(&mut self) -> Result<Vec<VariableInfo>, MatError> {
        let mut out = Vec::new();
        for i in 0..self.elements.len() {
            let el = self.elements[i];
            let info = self.with_element(el, false, |src, h| {
                Ok(VariableInfo {
                    name: h.name.clone(),
                    class: h.class,
                    dims: h.dims.clone(),
                    compressed: src.compressed_at.is_some(),
                    offset: el.offset,
                })
            });
            if let Some(info) = info.map_err(|k| k.in_file(&self.file))? {
                out.push(info);
            }
        }
        Ok(out)
    }

    /// Read one variable with default options.
    pub fn read(&mut self, name: &str) -> Result<Value, MatError> {
        self.read_with(name, &ReadOptions::default())
    }

    /// Read one variable.
    pub fn read_with(&mut self, name: &str, opts: &ReadOptions) -> Result<Value, MatError> {
        let mut v = self.read_many(&[name], opts)?;
        v.pop().ok_or_else(|| ErrorKind::Io(io::ErrorKind::NotFound.into()).in_file(&self.file))
    }

    /// Read the named variables in one pass, returned in the order asked; others are skipped.
    pub fn read_many(&mut self, names: &[&str], opts: &ReadOptions) -> Result<Vec<Value>, MatError> {
        let mut found: Vec<Option<Value>> = vec![None; names.len()];
        let mut seen = Vec::new();
        for i in 0..self.elements.len() {
            if found.iter().all(Option::is_some) {
                break;
            }
            let el = self.elements[i];
            let got = self.with_element(el, true, |src, h| {
                let want = names.iter().enumerate().find(|(j, n)| **n == h.name && found[*j].is_none()).map(|(j, _)| j);
                match want {
                    Some(j) => {
                        let v = src.read_body(h, opts, 0)?;
                        src.finish(el.nbytes)?;
                        Ok((h.name.clone(), Some((j, v))))
                    }
                    None => Ok((h.name.clone(), None)),
                }
            });
            match got.map_err(|k| k.in_file(&self.file))? {
                Some((_, Some((j, v)))) => found[j] = Some(v),
                Some((n, None)) => seen.push(n),
                None => {}
            }
        }
        let mut out = Vec::with_capacity(names.len());
        for (j, v) in found.into_iter().enumerate() {
            match v {
                Some(v) => out.push(v),
                None => {
                    // Finish the list of names for the message.
                    let available =
                        self.variables().map(|v| v.into_iter().map(|i| i.name).collect()).unwrap_or(seen.clone());
                    return Err(
                        ErrorKind::VariableNotFound { name: names[j].to_string(), available }.in_file(&self.file)
                    );
                }
            }
        }
        Ok(out)
    }

    /// Read those of the named variables that are present (`None` for an absent one), each
    /// with its own options, in one pass that checks every element of the file to its end as a
    /// variable read is checked — the elements of the other variables too, so that damage
    /// there (a garbled name in a compressed element) is an error instead of making an optional
    /// variable vanish.
    pub fn read_present(&mut self, wanted: &[(&str, ReadOptions)]) -> Result<Vec<Option<Value>>, MatError> {
        let mut found: Vec<Option<Value>> = vec![None; wanted.len()];
        for i in 0..self.elements.len() {
            let el = self.elements[i];
            let got = self.with_element(el, true, |src, h| {
                let want = (0..wanted.len()).find(|&j| wanted[j].0 == h.name && found[j].is_none());
                match want {
                    Some(j) => {
                        let v = src.read_body(h, &wanted[j].1, 0)?;
                        src.finish(el.nbytes)?;
                        Ok(Some((j, v)))
                    }
                    None => {
                        src.skip(src.limit - src.pos)?;
                        src.finish(el.nbytes)?;
                        Ok(None)
                    }
                }
            });
            if let Some(Some((j, v))) = got.map_err(|k| k.in_file(&self.file))? {
                found[j] = Some(v);
            }
        }
        Ok(found)
    }

    /// Read every variable, in file order.
    pub fn read_all(&mut self, opts: &ReadOptions) -> Result<Vec<(String, Value)>, MatError> {
        let mut out = Vec::new();
        for i in 0..self.elements.len() {
            let el = self.elements[i];
            let got = self.with_element(el, true, |src, h| {
                let v = src.read_body(h, opts, 0)?;
                src.finish(el.nbytes)?;
                Ok((h.name.clone(), v))
            });
            if let Some(v) = got.map_err(|k| k.in_file(&self.file))? {
                out.push(v);
            }
        }
        Ok(out)
    }

    /// Open a top-level element, read its array header and hand both to `f`. Returns `None`
    /// for elements that hold no named variable (subsystem data, unknown element types).
    ///
    /// With `verify`, an element that holds no variable is checked whole as [`Src::finish`]
    /// does (so a damaged stream cannot make a variable vanish silently); the caller checks an
    /// element whose variable it reads.
    fn with_element<T>(
        &mut self,
        el: TopElement,
        verify: bool,
        f: impl FnOnce(&mut Src<'_>, &ArrayHeader) -> Result<T, ErrorKind>,
    ) -> Result<Option<T>, ErrorKind> {
        let endian = self.endian;
        self.r.seek(SeekFrom::Start(el.offset + 8))?;
        let inner: &mut dyn ReadSeek = &mut self.r;
        let limited = inner.take(el.nbytes);
        let mut src = if el.ty == MiType::Compressed as u32 {
            let tail = Tail { inner: limited, last: [0; 4], seen: 0 };
            let z = Rc::new(RefCell::new(Checked::new(tail)));
            let mut src = Src {
                r: Box::new(Shared(z.clone())),
                zlib: Some(z),
                pos: 0,
                limit: u64::MAX,
                endian,
                compressed_at: Some(el.offset),
                alloc_bound: el.nbytes.saturating_mul(MAX_ZLIB_RATIO).saturating_add(ZLIB_BOUND_SLACK),
                path: String::new(),
            };
            let tag = src.read_tag()?;
            if tag.ty != MiType::Matrix as u32 {
                return Err(
                    src.malformed(tag.at, format!("compressed element holds data type {} instead of miMATRIX", tag.ty))
                );
            }
            if tag.nbytes == 0 {
                if verify {
                    src.limit = src.pos;
                    src.finish(el.nbytes)?;
                }
                return Ok(None);
            }
            if u64::from(tag.nbytes) > src.alloc_bound {
                return Err(src.malformed(
                    tag.at,
                    format!("array claims {} bytes, more than {} compressed bytes can hold", tag.nbytes, el.nbytes),
                ));
            }
            src.limit = src.pos + u64::from(tag.nbytes);
            src
        } else if el.ty == MiType::Matrix as u32 {
            if el.nbytes == 0 {
                return Ok(None);
            }
            Src {
                r: Box::new(limited),
                zlib: None,
                pos: el.offset + 8,
                limit: el.offset + 8 + el.nbytes,
                endian,
                compressed_at: None,
                alloc_bound: el.nbytes,
                path: String::new(),
            }
        } else {
            return Ok(None);
        };
        let header = src.read_array_header()?;
        if header.name.is_empty() {
            // Subsystem data (used by MATLAB objects) has no name; it is not a variable.
            if verify {
                src.skip(src.limit - src.pos)?;
                src.finish(el.nbytes)?;
            }
            return Ok(None);
        }
        src.path = header.name.clone();
        f(&mut src, &header).map(Some)
    }
}

/// Parse the header and list the top-level elements.
fn scan<R: Read + Seek>(r: &mut R) -> Result<(Endian, Vec<TopElement>), ErrorKind> {
    let file_len = r.seek(SeekFrom::End(0))?;
    r.seek(SeekFrom::Start(0))?;
    let mut head = vec![0u8; (file_len.min(HEADER_LEN as u64)) as usize];
    r.read_exact(&mut head)?;
    if head.starts_with(&HDF5_SIGNATURE) || head.starts_with(b"MATLAB 7.3") {
        return Err(ErrorKind::UnsupportedV73);
    }
    if head.len() < HEADER_LEN {
        return Err(ErrorKind::Truncated { at: Location::File(0), needed: HEADER_LEN as u64 });
    }
    let endian = match &head[126..128] {
        b"IM" => Endian::Little,
        b"MI" => Endian::Big,
        _ => {
            if has_hdf5_at_512(r, file_len)? {
                return Err(ErrorKind::UnsupportedV73);
            }
            return Err(ErrorKind::BadHeader(
                "no endian indicator (\"IM\" or \"MI\") at bytes 126-127: not a Level-5 MAT file \
                 (Level-4 files are not supported)"
                    .into(),
            ));
        }
    };
    let version = endian.u16([head[124], head[125]]);
    if version == VERSION_73 || has_hdf5_at_512(r, file_len)? {
        return Err(ErrorKind::UnsupportedV73);
    }
    if version != VERSION_5 {
        return Err(ErrorKind::BadHeader(format!("unknown version 0x{version:04x} (expected 0x0100)")));
    }
    let subsys = &head[HEADER_TEXT_LEN..HEADER_TEXT_LEN + 8];
    let subsys_offset = if subsys.iter().all(|&b| b == 0 || b == b' ') {
        None
    } else {
        let mut b = [0u8; 8];
        b.copy_from_slice(subsys);
        Some(match endian {
            Endian::Little => u64::from_le_bytes(b),
            Endian::Big => u64::from_be_bytes(b),
        })
    };

    let mut elements = Vec::new();
    let mut off = HEADER_LEN as u64;
    r.seek(SeekFrom::Start(off))?;
    while off < file_len {
        if file_len - off < 8 {
            return Err(ErrorKind::Truncated { at: Location::File(off), needed: 8 });
        }
        r.seek(SeekFrom::Start(off))?;
        let mut tag = [0u8; 8];
        r.read_exact(&mut tag)?;
        let ty = endian.u32([tag[0], tag[1], tag[2], tag[3]]);
        let nbytes = u64::from(endian.u32([tag[4], tag[5], tag[6], tag[7]]));
        if ty >> 16 != 0 {
            return Err(ErrorKind::Malformed {
                at: Location::File(off),
                what: format!("top-level element has invalid data type 0x{ty:08x}"),
            });
        }
        // Level-5 files hold only arrays at the top level; any other type is a damaged tag (it
        // would otherwise make a whole variable vanish without a word).
        if ty != MiType::Matrix as u32 && ty != MiType::Compressed as u32 {
            return Err(ErrorKind::Malformed {
                at: Location::File(off),
                what: format!("top-level element has data type {ty}, not miMATRIX or miCOMPRESSED"),
            });
        }
        let data_end = off + 8 + nbytes;
        if data_end > file_len {
            return Err(ErrorKind::Truncated { at: Location::File(off), needed: 8 + nbytes });
        }
        if Some(off) != subsys_offset {
            elements.push(TopElement { offset: off, ty, nbytes });
        }
        off = if ty == MiType::Compressed as u32 { data_end } else { (off + 8 + pad8(nbytes)).min(file_len) };
    }
    Ok((endian, elements))
}

fn has_hdf5_at_512<R: Read + Seek>(r: &mut R, file_len: u64) -> Result<bool, ErrorKind> {
    if file_len < 520 {
        return Ok(false);
    }
    r.seek(SeekFrom::Start(512))?;
    let mut sig = [0u8; 8];
    r.read_exact(&mut sig)?;
    Ok(sig == HDF5_SIGNATURE)
}

/// Header of one miMATRIX element: flags, dims, name.
#[derive(Debug)]
struct ArrayHeader {
    flags: u32,
    class: Class,
    dims: Vec<usize>,
    numel: usize,
    name: String,
}

#[derive(Debug)]
struct Tag {
    ty: u32,
    nbytes: u32,
    small: Option<[u8; 4]>,
    /// Position of the tag.
    at: u64,
}

/// A byte stream inside one top-level element, with position tracking and nested limits.
struct Src<'a> {
    r: Box<dyn Read + 'a>,
    /// The zlib stream of a compressed element, shared with `r`, for the end-of-stream check.
    zlib: Option<Rc<RefCell<Checked<ElementInput<'a>>>>>,
    /// File offset (uncompressed) or offset in the decompressed data.
    pos: u64,
    /// End of the innermost enclosing element.
    limit: u64,
    endian: Endian,
    compressed_at: Option<u64>,
    /// Largest data element believable here (bounds allocations on corrupt input).
    alloc_bound: u64,
    /// MATLAB-style path of the value being read, for messages (`ImgList(3).P{2}`).
    path: String,
}

/// Destination element types for streamed numeric data.
trait Target: Copy {
    fn from_f64(v: f64) -> Self;
    fn from_i64(v: i64) -> Self;
    fn from_u64(v: u64) -> Self;
}

macro_rules! impl_target_float {
    ($($t:ty),*) => {$(
        impl Target for $t {
            fn from_f64(v: f64) -> Self { v as $t }
            fn from_i64(v: i64) -> Self { v as $t }
            fn from_u64(v: u64) -> Self { v as $t }
        }
    )*};
}
impl_target_float!(f64, f32);

macro_rules! impl_target_int {
    ($($t:ty),*) => {$(
        impl Target for $t {
            // Float-to-int `as` saturates (and maps NaN to 0), like MATLAB's casts.
            fn from_f64(v: f64) -> Self { v as $t }
            fn from_i64(v: i64) -> Self { <$t>::try_from(v).unwrap_or(if v < 0 { <$t>::MIN } else { <$t>::MAX }) }
            fn from_u64(v: u64) -> Self { <$t>::try_from(v).unwrap_or(<$t>::MAX) }
        }
    )*};
}
impl_target_int!(i8, u8, i16, u16, i32, u32, i64, u64);

impl Target for bool {
    fn from_f64(v: f64) -> Self {
        v != 0.0
    }
    fn from_i64(v: i64) -> Self {
        v != 0
    }
    fn from_u64(v: u64) -> Self {
        v != 0
    }
}

fn arr<const N: usize>(c: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&c[..N]);
    a
}

macro_rules! decode_as {
    ($out:ident, $bytes:ident, $endian:ident, $t:ty, $conv:ident, $wide:ty) => {{
        const N: usize = std::mem::size_of::<$t>();
        match $endian {
            Endian::Little => {
                $out.extend($bytes.chunks_exact(N).map(|c| T::$conv(<$t>::from_le_bytes(arr(c)) as $wide)))
            }
            Endian::Big => $out.extend($bytes.chunks_exact(N).map(|c| T::$conv(<$t>::from_be_bytes(arr(c)) as $wide))),
        }
    }};
}

/// Decode whole values of type `ty` from `bytes` and append them to `out`.
fn decode_into<T: Target>(ty: MiType, endian: Endian, bytes: &[u8], out: &mut Vec<T>) {
    match ty {
        MiType::Double => decode_as!(out, bytes, endian, f64, from_f64, f64),
        MiType::Single => decode_as!(out, bytes, endian, f32, from_f64, f64),
        MiType::Int8 => decode_as!(out, bytes, endian, i8, from_i64, i64),
        MiType::UInt8 | MiType::Utf8 => decode_as!(out, bytes, endian, u8, from_u64, u64),
        MiType::Int16 => decode_as!(out, bytes, endian, i16, from_i64, i64),
        MiType::UInt16 | MiType::Utf16 => decode_as!(out, bytes, endian, u16, from_u64, u64),
        MiType::Int32 => decode_as!(out, bytes, endian, i32, from_i64, i64),
        MiType::UInt32 | MiType::Utf32 => decode_as!(out, bytes, endian, u32, from_u64, u64),
        MiType::Int64 => decode_as!(out, bytes, endian, i64, from_i64, i64),
        MiType::UInt64 => decode_as!(out, bytes, endian, u64, from_u64, u64),
        MiType::Matrix | MiType::Compressed => {}
    }
}

impl Src<'_> {
    /// An array's element must end where its data ends: bytes left over mean the dims disagree
    /// with what was stored (a struct whose dims say 1×3 followed by 4 elements).
    fn expect_end(&mut self, end: u64, h: &ArrayHeader) -> Result<(), ErrorKind> {
        if self.pos < end {
            let left = end - self.pos;
            // A final data element's padding may be present or not.
            if left < 8 && matches!(h.class, Class::Numeric(_) | Class::Logical | Class::Char) {
                return self.skip(left);
            }
            return Err(self.malformed(
                self.pos,
                format!(
                    "{left} bytes left over after the array's data (its dims {:?} call for less than was stored)",
                    h.dims
                ),
            ));
        }
        Ok(())
    }

    /// After a top-level variable was read: nothing may be left in its element, and a
    /// compressed element's zlib stream must end exactly at the element's end with a matching
    /// Adler-32 checksum (so a damaged stream is an error, not other values).
    fn finish(&mut self, element_bytes: u64) -> Result<(), ErrorKind> {
        if self.pos < self.limit {
            let left = self.limit - self.pos;
            if left >= 8 {
                return Err(self.malformed(self.pos, format!("{left} bytes left over after the variable's data")));
            }
            self.skip(left)?;
        }
        let Some(z) = self.zlib.clone() else { return Ok(()) };
        let element = self.compressed_at.unwrap_or(0);
        let mut z = z.borrow_mut();
        // Drain: the stream must end here (a few bytes of padding at most).
        if z.drain(element)? > 7 {
            return Err(self.malformed(self.pos, "data after the variable in its compressed element"));
        }
        z.check_end(element, element_bytes)?;
        Ok(())
    }

    fn loc(&self, pos: u64) -> Location {
        match self.compressed_at {
            None => Location::File(pos),
            Some(element) => Location::Compressed { element, offset: pos },
        }
    }

    fn malformed(&self, at: u64, what: impl Into<String>) -> ErrorKind {
        let what = what.into();
        let what = if self.path.is_empty() { what } else { format!("{} (in `{}`)", what, self.path) };
        ErrorKind::Malformed { at: self.loc(at), what }
    }

    fn unsupported(&self, what: impl Into<String>) -> ErrorKind {
        ErrorKind::Unsupported { variable: self.path.clone(), what: what.into() }
    }

    fn io_err(&self, e: io::Error, at: u64, needed: u64) -> ErrorKind {
        match (e.kind(), self.compressed_at) {
            (io::ErrorKind::UnexpectedEof, _) => ErrorKind::Truncated { at: self.loc(at), needed },
            (io::ErrorKind::InvalidInput | io::ErrorKind::InvalidData | io::ErrorKind::Other, Some(element)) => {
                ErrorKind::Decompress { element, source: e }
            }
            _ => ErrorKind::Io(e),
        }
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), ErrorKind> {
        let n = buf.len() as u64;
        if self.pos.saturating_add(n) > self.limit {
            return Err(self.malformed(
                self.pos,
                format!(
                    "reading {n} bytes would run past the end of the enclosing element ({} bytes left)",
                    self.limit - self.pos
                ),
            ));
        }
        if let Err(e) = self.r.read_exact(buf) {
            return Err(self.io_err(e, self.pos, n));
        }
        self.pos += n;
        Ok(())
    }

    fn skip(&mut self, n: u64) -> Result<(), ErrorKind> {
        if n == 0 {
            return Ok(());
        }
        let n = n.min(self.limit - self.pos);
        let copied = io::copy(&mut (&mut self.r).take(n), &mut io::sink()).map_err(|e| self.io_err(e, self.pos, n))?;
        if copied < n {
            return Err(ErrorKind::Truncated { at: self.loc(self.pos + copied), needed: n - copied });
        }
        self.pos += n;
        Ok(())
    }

    fn read_u32(&mut self) -> Result<u32, ErrorKind> {
        let mut b = [0u8; 4];
        self.read_exact(&mut b)?;
        Ok(self.endian.u32(b))
    }

    fn read_tag(&mut self) -> Result<Tag, ErrorKind> {
        let at = self.pos;
        let first = self.read_u32()?;
        if first >> 16 != 0 {
            // Small data element: byte count in the upper half, type in the lower half, data
            // in the tag's second word.
            let nbytes = first >> 16;
            if nbytes > 4 {
                return Err(self.malformed(at, format!("small data element claims {nbytes} bytes (at most 4 fit)")));
            }
            let mut data = [0u8; 4];
            self.read_exact(&mut data)?;
            Ok(Tag { ty: first & 0xffff, nbytes, small: Some(data), at })
        } else {
            let nbytes = self.read_u32()?;
            Ok(Tag { ty: first, nbytes, small: None, at })
        }
    }

    fn mi_type(&self, tag: &Tag) -> Result<MiType, ErrorKind> {
        MiType::from_u32(tag.ty).ok_or_else(|| self.malformed(tag.at, format!("unknown data type {}", tag.ty)))
    }

    /// Check that a regular element's data fits in the enclosing element.
    fn check_fits(&self, tag: &Tag) -> Result<(), ErrorKind> {
        let n = u64::from(tag.nbytes);
        if tag.small.is_none() && (self.pos + n > self.limit || n > self.alloc_bound) {
            return Err(self.malformed(
                tag.at,
                format!("data element claims {n} bytes but its enclosing element has {} left", self.limit - self.pos),
            ));
        }
        Ok(())
    }

    /// Skip the padding after a regular element's data (tolerating a missing final pad).
    fn skip_padding(&mut self, tag: &Tag) -> Result<(), ErrorKind> {
        if tag.small.is_none() {
            let n = u64::from(tag.nbytes);
            self.skip(pad8(n) - n)?;
        }
        Ok(())
    }

    /// The raw bytes of a (small, metadata) element.
    fn element_bytes(&mut self, tag: &Tag) -> Result<Vec<u8>, ErrorKind> {
        if let Some(d) = tag.small {
            return Ok(d[..tag.nbytes as usize].to_vec());
        }
        self.check_fits(tag)?;
        let mut v = vec![0u8; tag.nbytes as usize];
        self.read_exact(&mut v)?;
        self.skip_padding(tag)?;
        Ok(v)
    }

    /// An integer element (dims, field-name length) as i64 values.
    fn int_element(&mut self, what: &str) -> Result<Vec<i64>, ErrorKind> {
        let tag = self.read_tag()?;
        let ty = self.mi_type(&tag)?;
        let ok = matches!(
            ty,
            MiType::Int8
                | MiType::UInt8
                | MiType::Int16
                | MiType::UInt16
                | MiType::Int32
                | MiType::UInt32
                | MiType::Int64
                | MiType::UInt64
        );
        if !ok || !(tag.nbytes as usize).is_multiple_of(ty.size()) {
            return Err(self.malformed(tag.at, format!("{what} stored as {ty} with {} bytes", tag.nbytes)));
        }
        let bytes = self.element_bytes(&tag)?;
        let mut out: Vec<i64> = Vec::with_capacity(bytes.len() / ty.size());
        decode_into(ty, self.endian, &bytes, &mut out);
        Ok(out)
    }

    fn read_array_header(&mut self) -> Result<ArrayHeader, ErrorKind> {
        // Array flags.
        let tag = self.read_tag()?;
        let flag_bytes = self.element_bytes(&tag)?;
        if tag.ty != MiType::UInt32 as u32 || flag_bytes.len() < 4 {
            return Err(self.malformed(
                tag.at,
                format!("array flags should be miUINT32 of 8 bytes, found type {} of {} bytes", tag.ty, tag.nbytes),
            ));
        }
        let flags = self.endian.u32(arr(&flag_bytes));
        let code = (flags & 0xff) as u8;
        let mut class =
            Class::from_code(code).ok_or_else(|| self.malformed(tag.at, format!("unknown array class {code}")))?;
        if flags & FLAG_LOGICAL != 0 && matches!(class, Class::Numeric(_)) {
            class = Class::Logical;
        }

        // Dimensions.
        let at = self.pos;
        let raw = self.int_element("dimensions")?;
        if raw.is_empty() {
            return Err(self.malformed(at, "array has no dimensions"));
        }
        let mut dims = Vec::with_capacity(raw.len());
        let mut numel: usize = 1;
        for &d in &raw {
            let d = usize::try_from(d).map_err(|_| self.malformed(at, format!("negative dimension {d}")))?;
            numel = numel.checked_mul(d).ok_or_else(|| self.malformed(at, format!("dimensions {raw:?} overflow")))?;
            dims.push(d);
        }
        if dims.len() == 1 {
            dims.push(1);
        }

        // Name.
        let tag = self.read_tag()?;
        let ty = self.mi_type(&tag)?;
        if !matches!(ty, MiType::Int8 | MiType::UInt8 | MiType::Utf8) {
            return Err(self.malformed(tag.at, format!("array name stored as {ty}")));
        }
        let name_bytes = self.element_bytes(&tag)?;
        let end = name_bytes.iter().position(|&b| b == 0).unwrap_or(name_bytes.len());
        let name = String::from_utf8_lossy(&name_bytes[..end]).into_owned();
        Ok(ArrayHeader { flags, class, dims, numel, name })
    }

    /// Read a nested miMATRIX element (a cell element or struct field value).
    fn read_nested(&mut self, opts: &ReadOptions, depth: usize) -> Result<Value, ErrorKind> {
        if depth > MAX_DEPTH {
            return Err(self.malformed(self.pos, format!("nesting deeper than {MAX_DEPTH} levels")));
        }
        let tag = self.read_tag()?;
        if tag.ty != MiType::Matrix as u32 || tag.small.is_some() {
            return Err(
                self.malformed(tag.at, format!("cell or struct element has data type {} instead of miMATRIX", tag.ty))
            );
        }
        if tag.nbytes == 0 {
            return Ok(Value::empty());
        }
        self.check_fits(&tag)?;
        let outer = self.limit;
        let end = self.pos + u64::from(tag.nbytes);
        self.limit = end;
        let h = self.read_array_header()?;
        let v = self.read_body(&h, opts, depth + 1)?;
        self.expect_end(end, &h)?;
        self.limit = outer;
        self.skip_padding(&tag)?;
        Ok(v)
    }

    /// Number of elements to reserve for a container, bounded by the bytes left.
    fn container_capacity(&self, n: usize) -> usize {
        let left = (self.limit - self.pos) / MIN_ELEMENT_BYTES;
        n.min(usize::try_from(left).unwrap_or(usize::MAX))
    }

    fn read_body(&mut self, h: &ArrayHeader, opts: &ReadOptions, depth: usize) -> Result<Value, ErrorKind> {
        let dims = h.dims.clone();
        match h.class {
            Class::Cell => {
                let mut data = Vec::with_capacity(self.container_capacity(h.numel));
                let base = self.path.len();
                for i in 0..h.numel {
                    let _ = write!(self.path, "{{{}}}", i + 1);
                    data.push(self.read_nested(opts, depth)?);
                    self.path.truncate(base);
                }
                Ok(Value::Cell(CellArray { dims, data }))
            }
            Class::Struct => self.read_struct(h, opts, depth),
            Class::Char => {
                if h.flags & FLAG_COMPLEX != 0 {
                    return Err(self.unsupported("complex char array"));
                }
                self.read_char(h)
            }
            Class::Numeric(c) => {
                if h.flags & FLAG_COMPLEX != 0 {
                    return Err(self.unsupported(format!("complex {c} array (only real arrays are read)")));
                }
                let data = self.read_numeric_data(c, h.numel, opts)?;
                Ok(Value::Numeric(NumericArray { dims, data }))
            }
            Class::Logical => {
                let mut data = Vec::new();
                self.read_data_into(h.numel, &mut data)?;
                Ok(Value::Logical(LogicalArray { dims, data }))
            }
            Class::Sparse => Err(self.unsupported("sparse array (convert with full() before saving)")),
            Class::Object => Err(self.unsupported("MATLAB object (classdef/old-style object)")),
            Class::Function => Err(self.unsupported("function handle")),
            Class::Opaque => {
                Err(self.unsupported("opaque object (e.g. string, table, datetime; save as char/cell/struct instead)"))
            }
        }
    }

    fn read_numeric_data(
        &mut self,
        class: NumericClass,
        n: usize,
        opts: &ReadOptions,
    ) -> Result<NumericData, ErrorKind> {
        macro_rules! go {
            ($var:ident) => {{
                let mut v = Vec::new();
                self.read_data_into(n, &mut v)?;
                NumericData::$var(v)
            }};
        }
        Ok(match class {
            NumericClass::Double if opts.doubles_as_f32 => go!(F32),
            NumericClass::Double => go!(F64),
            NumericClass::Single => go!(F32),
            NumericClass::Int8 => go!(I8),
            NumericClass::UInt8 => go!(U8),
            NumericClass::Int16 => go!(I16),
            NumericClass::UInt16 => go!(U16),
            NumericClass::Int32 => go!(I32),
            NumericClass::UInt32 => go!(U32),
            NumericClass::Int64 => go!(I64),
            NumericClass::UInt64 => go!(U64),
        })
    }

    /// Read one numeric data element holding `n` values (of whatever storage type the writer
    /// chose) and append them, converted, to `out`, streaming in chunks.
    fn read_data_into<T: Target>(&mut self, n: usize, out: &mut Vec<T>) -> Result<(), ErrorKind> {
        let tag = self.read_tag()?;
        let ty = self.mi_type(&tag)?;
        let size = ty.size();
        if size == 0 || !(tag.nbytes as usize).is_multiple_of(size) || tag.nbytes as usize / size != n {
            return Err(self.malformed(
                tag.at,
                format!("data element of {} bytes of {ty} does not hold the {n} values the dims call for", tag.nbytes),
            ));
        }
        if let Some(d) = tag.small {
            decode_into(ty, self.endian, &d[..tag.nbytes as usize], out);
            return Ok(());
        }
        self.check_fits(&tag)?;
        out.reserve_exact(n);
        let mut left = tag.nbytes as usize;
        let mut buf = vec![0u8; left.min(CHUNK_BYTES)];
        while left > 0 {
            let k = left.min(buf.len());
            self.read_exact(&mut buf[..k])?;
            decode_into(ty, self.endian, &buf[..k], out);
            left -= k;
        }
        self.skip_padding(&tag)
    }

    fn read_char(&mut self, h: &ArrayHeader) -> Result<Value, ErrorKind> {
        let tag = self.read_tag()?;
        let ty = self.mi_type(&tag)?;
        let bytes = self.element_bytes(&tag)?;
        let data: Vec<u16> = match ty {
            MiType::Utf8 => String::from_utf8_lossy(&bytes).encode_utf16().collect(),
            MiType::UInt16 | MiType::Utf16 | MiType::Int16 => {
                let mut v = Vec::with_capacity(bytes.len() / 2);
                decode_into(MiType::UInt16, self.endian, &bytes, &mut v);
                v
            }
            MiType::UInt8 | MiType::Int8 => bytes.iter().map(|&b| u16::from(b)).collect(),
            MiType::Utf32 | MiType::UInt32 | MiType::Int32 => {
                let mut cps: Vec<u32> = Vec::with_capacity(bytes.len() / 4);
                decode_into(MiType::UInt32, self.endian, &bytes, &mut cps);
                cps.iter()
                    .map(|&c| char::from_u32(c).unwrap_or(char::REPLACEMENT_CHARACTER))
                    .collect::<String>()
                    .encode_utf16()
                    .collect()
            }
            other => {
                return Err(self.malformed(tag.at, format!("char data stored as {other}")));
            }
        };
        let mut dims = h.dims.clone();
        if data.len() != h.numel {
            // A UTF-8 row may hold characters outside the BMP that take two UTF-16 units.
            if dims.len() == 2 && dims[0] == 1 {
                dims[1] = data.len();
            } else {
                return Err(self.malformed(
                    tag.at,
                    format!("char data has {} characters but dims {:?} call for {}", data.len(), h.dims, h.numel),
                ));
            }
        }
        Ok(Value::Char(CharArray { dims, data }))
    }

    fn read_struct(&mut self, h: &ArrayHeader, opts: &ReadOptions, depth: usize) -> Result<Value, ErrorKind> {
        let at = self.pos;
        let len = self.int_element("field name length")?;
        let len = match len.as_slice() {
            [l] if *l >= 0 => *l as usize,
            _ => return Err(self.malformed(at, format!("bad field name length {len:?}"))),
        };
        let tag = self.read_tag()?;
        let names_bytes = self.element_bytes(&tag)?;
        let field_names: Vec<String> = if len == 0 {
            if !names_bytes.is_empty() {
                return Err(self.malformed(tag.at, "field names present with name length 0"));
            }
            Vec::new()
        } else {
            if names_bytes.len() % len != 0 {
                return Err(self.malformed(
                    tag.at,
                    format!("{} bytes of field names is not a multiple of {len}", names_bytes.len()),
                ));
            }
            names_bytes
                .chunks_exact(len)
                .map(|c| {
                    let end = c.iter().position(|&b| b == 0).unwrap_or(c.len());
                    String::from_utf8_lossy(&c[..end]).into_owned()
                })
                .collect()
        };
        let nf = field_names.len();
        let total = h.numel.checked_mul(nf).ok_or_else(|| self.malformed(at, "struct too large"))?;
        let mut values = Vec::with_capacity(self.container_capacity(total));
        let base = self.path.len();
        // A struct without fields holds no values, however many elements it has.
        for e in 0..if nf == 0 { 0 } else { h.numel } {
            for f in &field_names {
                let _ = write!(self.path, "({}).{}", e + 1, f);
                values.push(self.read_nested(opts, depth)?);
                self.path.truncate(base);
            }
        }
        Ok(Value::Struct(StructArray { dims: h.dims.clone(), field_names, values }))
    }
}

/// Running Adler-32 (RFC 1950) of the bytes seen.
#[derive(Debug, Clone, Copy)]
struct Adler32 {
    a: u32,
    b: u32,
}

impl Default for Adler32 {
    fn default() -> Self {
        Adler32 { a: 1, b: 0 }
    }
}

impl Adler32 {
    fn update(&mut self, bytes: &[u8]) {
        const MOD: u32 = 65521;
        // 5552 is the largest block for which the sums cannot overflow u32.
        for chunk in bytes.chunks(5552) {
            for &x in chunk {
                self.a += u32::from(x);
                self.b += self.a;
            }
            self.a %= MOD;
            self.b %= MOD;
        }
    }

    fn value(&self) -> u32 {
        (self.b << 16) | self.a
    }
}

/// The compressed input of one element, remembering its last 4 bytes (the zlib trailer).
struct Tail<R> {
    inner: R,
    last: [u8; 4],
    seen: u64,
}

impl<R> Tail<R> {
    fn tail(&self) -> Option<u32> {
        (self.seen >= 4).then(|| u32::from_be_bytes(self.last))
    }
}

impl<R: Read> Read for Tail<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        let got = &buf[..n];
        if n >= 4 {
            self.last.copy_from_slice(&got[n - 4..]);
        } else {
            for &x in got {
                self.last.rotate_left(1);
                self.last[3] = x;
            }
        }
        self.seen += n as u64;
        Ok(n)
    }
}

/// A zlib decoder that keeps the Adler-32 of what it hands out.
struct Checked<R> {
    z: ZlibDecoder<Tail<R>>,
    adler: Adler32,
    /// Decompressed bytes handed out.
    out: u64,
}

/// The compressed input of a top-level element as [`MatReader`] reads it.
type ElementInput<'a> = io::Take<&'a mut dyn ReadSeek>;

impl<R: Read> Checked<R> {
    fn new(tail: Tail<R>) -> Self {
        Checked { z: ZlibDecoder::new(tail), adler: Adler32::default(), out: 0 }
    }

    /// Reads the stream to its end; returns how many more decompressed bytes there were
    /// (stopping once more than 7, the most padding can explain).
    fn drain(&mut self, element: u64) -> Result<usize, ErrorKind> {
        let mut rest = [0u8; 64];
        let mut extra = 0usize;
        loop {
            match self.read(&mut rest) {
                Ok(0) => return Ok(extra),
                Ok(n) => {
                    extra += n;
                    if extra > 7 {
                        return Ok(extra);
                    }
                }
                Err(e) => return Err(ErrorKind::Decompress { element, source: e }),
            }
        }
    }

    /// After [`Checked::drain`]: the stream ended exactly at the element's end and the Adler-32
    /// of the decompressed data equals the stream's trailer.
    fn check_end(&self, element: u64, element_bytes: u64) -> Result<(), ErrorKind> {
        let consumed = self.z.total_in();
        if consumed != element_bytes {
            let what = if consumed < element_bytes {
                format!("zlib stream ends after {consumed} of the element's {element_bytes} bytes")
            } else {
                format!("zlib stream runs past the element's {element_bytes} bytes")
            };
            return Err(ErrorKind::Decompress { element, source: io::Error::new(io::ErrorKind::InvalidData, what) });
        }
        // The stream's last 4 bytes are the Adler-32 of the data, big-endian; the decoder hands
        // out only data, so the trailer is read back from the inner reader's tail.
        if self.z.get_ref().tail() != Some(self.adler.value()) {
            return Err(ErrorKind::Decompress {
                element,
                source: io::Error::new(
                    io::ErrorKind::InvalidData,
                    "Adler-32 checksum of the decompressed data does not match",
                ),
            });
        }
        Ok(())
    }
}

impl<R: Read> Read for Checked<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.z.read(buf)?;
        self.adler.update(&buf[..n]);
        self.out += n as u64;
        Ok(n)
    }
}

/// The zlib stream of one `miCOMPRESSED` element, decompressed as it is read, for a caller that
/// parses the element's array itself (rp-inloc streams scans this way). [`CompressedElement::finish`]
/// checks the end of the stream exactly as this crate's own reader checks a variable it read.
pub struct CompressedElement<R: Read> {
    z: Checked<io::Take<R>>,
    offset: u64,
    nbytes: u64,
}

impl<R: Read> CompressedElement<R> {
    /// `inner` is positioned just after the element's 8-byte tag; `offset` is the file offset
    /// of that tag (for messages) and `nbytes` the byte count it gives.
    pub fn new(inner: R, offset: u64, nbytes: u64) -> Self {
        CompressedElement { z: Checked::new(Tail { inner: inner.take(nbytes), last: [0; 4], seen: 0 }), offset, nbytes }
    }

    /// Decompressed bytes read so far.
    pub fn position(&self) -> u64 {
        self.z.out
    }

    /// Call after the array the element holds was read: the stream must end there (at most 7
    /// bytes of padding may follow), exactly at the element's last byte, with the Adler-32 of
    /// the decompressed data equal to the stream's trailer. Errors name no file: use
    /// [`ErrorKind::in_file`].
    pub fn finish(&mut self) -> Result<(), ErrorKind> {
        let at = self.z.out;
        if self.z.drain(self.offset)? > 7 {
            return Err(ErrorKind::Malformed {
                at: Location::Compressed { element: self.offset, offset: at },
                what: "data after the variable in its compressed element".into(),
            });
        }
        self.z.check_end(self.offset, self.nbytes)
    }
}

impl<R: Read> Read for CompressedElement<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.z.read(buf)
    }
}

/// [`Checked`] behind the `Src`'s reader, shared with its end-of-stream check.
struct Shared<'a>(Rc<RefCell<Checked<ElementInput<'a>>>>);

impl Read for Shared<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0.borrow_mut().read(buf)
    }
}

/// `Read + Seek` as one object type.
trait ReadSeek: Read + Seek {}
impl<T: Read + Seek> ReadSeek for T {}

// ----- path-level convenience functions -----

/// Name, class and dims of every variable in a file.
pub fn list_variables(path: impl AsRef<Path>) -> Result<Vec<VariableInfo>, MatError> {
    MatReader::open(path)?.variables()
}

/// Read one variable.
pub fn read_variable(path: impl AsRef<Path>, name: &str) -> Result<Value, MatError> {
    MatReader::open(path)?.read(name)
}

/// Read several variables in one pass, in the order asked.
pub fn read_variables(path: impl AsRef<Path>, names: &[&str], opts: &ReadOptions) -> Result<Vec<Value>, MatError> {
    MatReader::open(path)?.read_many(names, opts)
}

/// Read every variable, in file order.
pub fn read_all(path: impl AsRef<Path>) -> Result<Vec<(String, Value)>, MatError> {
    MatReader::open(path)?.read_all(&ReadOptions::default())
}

/// Read one variable and convert it with `f`; a [`crate::ValueError`] from `f` comes back as
/// a [`MatError`] naming the file and the variable.
///
/// ```no_run
/// let scores: Vec<f64> = rp_mat::read_variable_with("list.mat", "scores", &Default::default(), |v| {
///     v.to_f64_vec()
/// })?;
/// # Ok::<(), rp_mat::MatError>(())
/// ```
pub fn read_variable_with<T>(
    path: impl AsRef<Path>,
    name: &str,
    opts: &ReadOptions,
    f: impl FnOnce(Value) -> Result<T, crate::ValueError>,
) -> Result<T, MatError> {
    let path = path.as_ref();
    let v = MatReader::open(path)?.read_with(name, opts)?;
    f(v).map_err(|e| e.in_variable(path, name))
}

/// Read a numeric (or logical) variable with its values converted to f32 while streaming:
/// a double array never exists as f64 in memory. Returns the dims and the values.
pub fn read_numeric_as_f32(path: impl AsRef<Path>, name: &str) -> Result<(Vec<usize>, Vec<f32>), MatError> {
    let path = path.as_ref();
    let v = MatReader::open(path)?.read_with(name, &ReadOptions { doubles_as_f32: true })?;
    let dims = v.dims().to_vec();
    let data = v.into_f32_vec().map_err(|e| e.in_variable(path, name))?;
    Ok((dims, data))
}

/// Read a cell array of numeric vectors (a `*.ptx.mat` `A`: x, y, z, intensity, r, g, b) as
/// one f32 vector per cell, converting doubles while streaming.
pub fn read_cell_columns_as_f32(path: impl AsRef<Path>, name: &str) -> Result<Vec<Vec<f32>>, MatError> {
    let path = path.as_ref();
    let v = MatReader::open(path)?.read_with(name, &ReadOptions { doubles_as_f32: true })?;
    let cell = v.into_cell().map_err(|e| e.in_variable(path, name))?;
    cell.data
        .into_iter()
        .enumerate()
        .map(|(i, c)| c.into_f32_vec().map_err(|e| e.in_variable(path, &format!("{name}{{{}}}", i + 1))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    /// A little-endian data element (small format when it fits, as MATLAB writes).
    fn el(ty: u32, payload: &[u8]) -> Vec<u8> {
        let n = payload.len();
        let mut v = Vec::new();
        if n <= 4 {
            v.extend_from_slice(&((n as u32) << 16 | ty).to_le_bytes());
            v.extend_from_slice(payload);
            v.resize(8, 0);
        } else {
            v.extend_from_slice(&ty.to_le_bytes());
            v.extend_from_slice(&(n as u32).to_le_bytes());
            v.extend_from_slice(payload);
            v.resize(8 + (n as u64).div_ceil(8) as usize * 8, 0);
        }
        v
    }

    fn matrix(name: &str, class: u32, dims: &[i32], body: &[u8]) -> Vec<u8> {
        let mut content = el(6, &[class.to_le_bytes(), [0; 4]].concat());
        let d: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
        content.extend(el(5, &d));
        content.extend(el(1, name.as_bytes()));
        content.extend_from_slice(body);
        let mut v = 14u32.to_le_bytes().to_vec();
        v.extend_from_slice(&(content.len() as u32).to_le_bytes());
        v.extend(content);
        v
    }

    fn header(version: u16, text: &[u8]) -> Vec<u8> {
        let mut h = vec![b' '; 128];
        h[..text.len()].copy_from_slice(text);
        h[116..124].fill(0);
        h[124..126].copy_from_slice(&version.to_le_bytes());
        h[126..128].copy_from_slice(b"IM");
        h
    }

    fn file(parts: &[Vec<u8>]) -> Vec<u8> {
        let mut f = header(VERSION_5, b"MATLAB 5.0 MAT-file, unit test");
        for p in parts {
            f.extend_from_slice(p);
        }
        f
    }

    fn open(bytes: Vec<u8>) -> Result<MatReader<Cursor<Vec<u8>>>, MatError> {
        MatReader::new(Cursor::new(bytes), "unit.mat")
    }

    fn read_one(bytes: Vec<u8>, name: &str) -> Result<Value, MatError> {
        open(bytes)?.read(name)
    }

    #[test]
    fn detects_v73_and_bad_headers() {
        let mut v73 = header(VERSION_73, b"MATLAB 7.3 MAT-file");
        v73.resize(512, 0);
        v73.extend_from_slice(&HDF5_SIGNATURE);
        assert!(matches!(open(v73.clone()).err().unwrap().kind, ErrorKind::UnsupportedV73));
        // Even with a misleading text and no indicator, the HDF5 signature at 512 gives it away.
        v73[..10].copy_from_slice(b"something ");
        v73[126..128].copy_from_slice(b"\0\0");
        assert!(matches!(open(v73).err().unwrap().kind, ErrorKind::UnsupportedV73));
        let mut plain_hdf5 = HDF5_SIGNATURE.to_vec();
        plain_hdf5.resize(600, 0);
        assert!(matches!(open(plain_hdf5).err().unwrap().kind, ErrorKind::UnsupportedV73));

        let mut level4 = vec![0u8; 200];
        level4[0] = 0;
        let e = open(level4).err().unwrap();
        assert!(matches!(e.kind, ErrorKind::BadHeader(_)), "{e}");
        assert!(e.to_string().contains("unit.mat"));
        let e = open(header(0x0300, b"MATLAB")).err().unwrap();
        assert!(e.to_string().contains("0x0300"), "{e}");
        assert!(matches!(open(vec![1, 2, 3]).err().unwrap().kind, ErrorKind::Truncated { .. }));
        // A header alone is a valid file without variables.
        assert!(open(file(&[])).unwrap().variables().unwrap().is_empty());
    }

    #[test]
    fn a_device_is_refused_without_being_read() {
        // /dev/zero (a symlink to it in a dataset): its length reads as 0, so the header is
        // missing; nothing past the header is ever read.
        let e = MatReader::open("/dev/zero").err().expect("/dev/zero opened as a MAT file");
        assert!(matches!(e.kind, ErrorKind::Truncated { .. }), "{e}");
        assert!(e.to_string().contains("/dev/zero"), "{e}");
    }

    #[test]
    fn reads_matlab_narrowed_storage_and_utf16() {
        // MATLAB stores a double array of small integers as miINT16 (type 3).
        let vals: Vec<u8> = [-300i16, 2, 7].iter().flat_map(|v| v.to_le_bytes()).collect();
        let d = matrix("d", 6, &[1, 3], &el(3, &vals));
        let txt: Vec<u8> = "naïve".encode_utf16().flat_map(|u| u.to_le_bytes()).collect();
        let c = matrix("c", 4, &[1, 5], &el(17, &txt));
        let f = file(&[d, c]);
        let v = read_one(f.clone(), "d").unwrap();
        assert_eq!(v.as_numeric().unwrap().data, NumericData::F64(vec![-300.0, 2.0, 7.0]));
        assert_eq!(read_one(f.clone(), "c").unwrap().to_string_value().unwrap(), "naïve");
        // And converted straight to f32.
        let v = open(f).unwrap().read_with("d", &ReadOptions { doubles_as_f32: true }).unwrap();
        assert_eq!(v.as_numeric().unwrap().data, NumericData::F32(vec![-300.0, 2.0, 7.0]));
    }

    #[test]
    fn empty_cell_elements_and_fieldless_structs() {
        // MATLAB writes an empty cell element as a miMATRIX tag with 0 bytes.
        let mut body = 14u32.to_le_bytes().to_vec();
        body.extend_from_slice(&0u32.to_le_bytes());
        let c = matrix("c", 1, &[1, 1], &body);
        let v = read_one(file(&[c]), "c").unwrap();
        assert_eq!(v.cell(0).unwrap(), &Value::empty());
        // A struct with no fields and a huge element count must not loop for ever.
        let mut body = el(5, &1i32.to_le_bytes());
        body.extend(el(1, &[]));
        let s = matrix("s", 2, &[1 << 30, 1 << 30], &body);
        let v = read_one(file(&[s]), "s").unwrap();
        assert!(v.as_struct().unwrap().field_names.is_empty());
    }

    #[test]
    fn deep_nesting_is_refused() {
        let mut inner = matrix("", 6, &[0, 0], &el(9, &[]));
        for _ in 0..(MAX_DEPTH + 5) {
            inner = matrix("", 1, &[1, 1], &inner);
        }
        // Give the outermost a name (rebuild its header).
        let top = matrix("deep", 1, &[1, 1], &inner);
        let e = read_one(file(&[top]), "deep").unwrap_err();
        assert!(e.to_string().contains("nesting"), "{e}");
    }

    #[test]
    fn errors_name_the_problem() {
        let d = matrix("d", 6, &[2, 2], &el(9, &1.0f64.to_le_bytes()));
        let e = read_one(file(&[d]), "d").unwrap_err();
        assert!(e.to_string().contains("does not hold the 4 values"), "{e}");
        let sparse = matrix("sp", 5, &[3, 3], &[]);
        let e = read_one(file(std::slice::from_ref(&sparse)), "sp").unwrap_err();
        assert!(e.to_string().contains("unit.mat: variable `sp`: unsupported sparse"), "{e}");
        let e = read_one(file(&[sparse]), "other").unwrap_err();
        assert!(e.to_string().contains("`other` not found") && e.to_string().contains("`sp`"), "{e}");
    }

    #[test]
    fn casts_saturate() {
        assert_eq!(u8::from_i64(-5), 0);
        assert_eq!(u8::from_i64(300), 255);
        assert_eq!(i8::from_u64(u64::MAX), 127);
        assert_eq!(u8::from_f64(f64::NAN), 0);
        assert_eq!(i64::from_u64(u64::MAX), i64::MAX);
        assert!(bool::from_f64(0.5));
    }
}
