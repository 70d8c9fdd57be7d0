//! Streaming `*.ptx.mat` scans: the `A` cell (x, y, z, intensity, r, g, b columns) decoded one
//! cell at a time straight into the scan's xyz/rgb grids, and written the same way, so that a
//! 20 M-point scan never exists as seven f64 (or f32) columns in memory.
//!
//! rp-mat lists the variables (header checks, v7.3 refusal, offsets); this module then parses
//! the one MATLAB Level-5 `miMATRIX` element itself, inflating v7 data on the fly.

use crate::error::{InlocError, Result, io_err};
use crate::layout::{GridShape, PointOrder};
use flate2::Compression;
use flate2::write::ZlibEncoder;
use rp_core::Grid;
use rp_mat::{Class, Endian};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

/// Number of columns of InLoc's `A` cell: x, y, z, intensity, r, g, b.
pub const PTX_COLUMNS: usize = 7;
/// Bytes decoded per chunk.
const CHUNK_BYTES: usize = 1 << 16;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MX_CELL: u32 = 1;
const MX_DOUBLE: u32 = 6;
const MX_UINT8: u32 = 9;
const FLAG_COMPLEX: u32 = 0x0800;

/// The xyz and rgb grids of a scan read from a `*.ptx.mat`, with the grid it was given.
pub struct PtxScan {
    pub xyz: Grid<f32>,
    pub rgb: Grid<u8>,
}

struct Stream<'a> {
    r: &'a mut dyn Read,
    endian: Endian,
    pos: u64,
    path: &'a Path,
}

impl Stream<'_> {
    fn err(&self, message: impl std::fmt::Display) -> InlocError {
        InlocError::Ptx { path: self.path.to_path_buf(), message: format!("{message}") }
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<()> {
        self.r.read_exact(buf).map_err(|e| {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                self.err(format!(
                    "truncated file: needed {} more bytes at byte {} of the variable",
                    buf.len(),
                    self.pos
                ))
            } else {
                self.err(format!("read error at byte {} of the variable: {e}", self.pos))
            }
        })?;
        self.pos += buf.len() as u64;
        Ok(())
    }

    fn u32(&mut self) -> Result<u32> {
        let mut b = [0u8; 4];
        self.read_exact(&mut b)?;
        Ok(match self.endian {
            Endian::Little => u32::from_le_bytes(b),
            Endian::Big => u32::from_be_bytes(b),
        })
    }

    fn skip(&mut self, n: u64) -> Result<()> {
        let mut left = n;
        let mut buf = [0u8; 512];
        while left > 0 {
            let k = left.min(buf.len() as u64) as usize;
            self.read_exact(&mut buf[..k])?;
            left -= k as u64;
        }
        Ok(())
    }

    /// A data element tag: `(type, bytes, small)`; a small element's data fills the next 4 bytes,
    /// so one claiming more than 4 is an error (as rp-mat has it).
    fn tag(&mut self) -> Result<(u32, u32, bool)> {
        let at = self.pos;
        let first = self.u32()?;
        if first >> 16 == 0 {
            return Ok((first, self.u32()?, false));
        }
        let n = first >> 16;
        if n > 4 {
            return Err(
                self.err(format!("small data element at byte {at} of the variable claims {n} bytes (at most 4 fit)"))
            );
        }
        Ok((first & 0xffff, n, true))
    }

    /// Skips what is left of an element ending at `end` (padding: fewer than 8 bytes); more
    /// left over, or an element that ran past its end, is an error (the counts disagree).
    fn end_element(&mut self, end: u64, what: &str) -> Result<()> {
        if self.pos > end {
            return Err(self.err(format!("{what} runs {} bytes past the end its tag gives", self.pos - end)));
        }
        let left = end - self.pos;
        if left >= 8 {
            return Err(self.err(format!("{left} bytes left over at the end of {what}")));
        }
        self.skip(left)
    }

    /// A small metadata element (flags, dims, name) as raw bytes in file order.
    fn small_element(&mut self, what: &str) -> Result<(u32, Vec<u8>)> {
        let (ty, n, small) = self.tag()?;
        if small {
            let mut b = [0u8; 4];
            self.read_exact(&mut b)?;
            return Ok((ty, b[..n as usize].to_vec()));
        }
        if n > 1 << 16 {
            return Err(self.err(format!("{what} element claims {n} bytes")));
        }
        let mut b = vec![0u8; n as usize];
        self.read_exact(&mut b)?;
        self.skip(pad8(n as u64) - n as u64)?;
        Ok((ty, b))
    }

    fn u32s(&self, b: &[u8]) -> Vec<u32> {
        b.chunks_exact(4)
            .map(|c| {
                let a = [c[0], c[1], c[2], c[3]];
                match self.endian {
                    Endian::Little => u32::from_le_bytes(a),
                    Endian::Big => u32::from_be_bytes(a),
                }
            })
            .collect()
    }

    /// Array flags, dims and name of a `miMATRIX` element whose tag was just read.
    fn array_header(&mut self) -> Result<(u32, u32, Vec<usize>)> {
        let (ty, flags) = self.small_element("array flags")?;
        if ty != MI_UINT32 || flags.len() < 8 {
            return Err(self.err("malformed array flags"));
        }
        let f = self.u32s(&flags)[0];
        let (ty, dims) = self.small_element("dimensions")?;
        if ty != MI_INT32 || dims.len() < 8 || dims.len() % 4 != 0 {
            return Err(self.err("malformed dimensions"));
        }
        let dims: Vec<usize> = self.u32s(&dims).into_iter().map(|d| d as i32).map(|d| d.max(0) as usize).collect();
        let (_, _name) = self.small_element("array name")?;
        Ok((f & 0xff, f, dims))
    }
}

fn pad8(n: u64) -> u64 {
    n.div_ceil(8) * 8
}

fn type_size(ty: u32) -> Option<usize> {
    Some(match ty {
        MI_INT8 | MI_UINT8 => 1,
        MI_INT16 | MI_UINT16 => 2,
        MI_INT32 | MI_UINT32 | MI_SINGLE => 4,
        MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
        _ => return None,
    })
}

#[inline]
fn decode(ty: u32, b: &[u8], big: bool) -> f64 {
    macro_rules! get {
        ($t:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(b);
            (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
        }};
    }
    match ty {
        MI_INT8 => b[0] as i8 as f64,
        MI_UINT8 => b[0] as f64,
        MI_INT16 => get!(i16, 2),
        MI_UINT16 => get!(u16, 2),
        MI_INT32 => get!(i32, 4),
        MI_UINT32 => get!(u32, 4),
        MI_SINGLE => get!(f32, 4),
        MI_INT64 => get!(i64, 8),
        MI_UINT64 => get!(u64, 8),
        _ => get!(f64, 8),
    }
}

/// Scanner columns transposed at a time (a tile of `TILE_COLS × rows` values stays in cache).
const TILE_COLS: usize = 32;

/// Stores the values of one cell (column `k` of `A`) into the xyz or rgb grid.
struct ColumnSink<'a> {
    grid: GridShape,
    k: usize,
    xyz: &'a mut [f32],
    rgb: &'a mut [u8],
    /// File index of the next value.
    next: usize,
    /// Column-major only: values of whole scanner columns not yet written.
    tile: Vec<f32>,
    /// Values per full tile; 0 = not tiled.
    tile_len: usize,
    tile_first_col: usize,
}

impl<'a> ColumnSink<'a> {
    fn new(grid: GridShape, k: usize, xyz: &'a mut [f32], rgb: &'a mut [u8]) -> Self {
        let tiled = grid.order == PointOrder::ColumnMajor && grid.rows > 1 && grid.cols > 1 && k != 3;
        let tile_len = if tiled { TILE_COLS * grid.rows } else { 0 };
        ColumnSink { grid, k, xyz, rgb, next: 0, tile: Vec::with_capacity(tile_len), tile_len, tile_first_col: 0 }
    }

    #[inline]
    fn value(k: usize, v: f64) -> f32 {
        if k < 3 {
            v as f32
        } else if v.is_nan() {
            0.0
        } else {
            v.round().clamp(0.0, 255.0) as f32
        }
    }

    #[inline]
    fn store(&mut self, p: usize, v: f32) {
        // Indices are in range: the grid holds exactly n points and n values are pushed.
        match self.k {
            0..=2 => {
                if let Some(d) = self.xyz.get_mut(p * 3 + self.k) {
                    *d = v;
                }
            }
            3 => {}
            _ => {
                if let Some(d) = self.rgb.get_mut(p * 3 + self.k - 4) {
                    *d = v as u8;
                }
            }
        }
    }

    #[inline]
    fn push(&mut self, v: f64) {
        if self.k == 3 {
            return;
        }
        let v = Self::value(self.k, v);
        if self.tile_len == 0 {
            let (rows, cols) = (self.grid.rows, self.grid.cols);
            let p = match self.grid.order {
                PointOrder::RowMajor => self.next,
                PointOrder::ColumnMajor => (self.next % rows) * cols + self.next / rows,
            };
            self.store(p, v);
        } else {
            self.tile.push(v);
            if self.tile.len() == self.tile_len {
                self.flush();
            }
        }
        self.next += 1;
    }

    fn flush(&mut self) {
        let (rows, cols) = (self.grid.rows, self.grid.cols);
        let ncols = self.tile.len() / rows;
        let tile = std::mem::take(&mut self.tile);
        for r in 0..rows {
            for b in 0..ncols {
                self.store(r * cols + self.tile_first_col + b, tile[b * rows + r]);
            }
        }
        self.tile_first_col += ncols;
        self.tile = tile;
        self.tile.clear();
    }

    fn finish(mut self) {
        if !self.tile.is_empty() {
            self.flush();
        }
    }
}

/// Reads variable `variable` (InLoc: `A`) of a `*.ptx.mat` into xyz/rgb grids of `shape`
/// (`None`: one row of N points). NaN or (0, 0, 0) coordinates become NaN (no return).
pub fn read_ptx(path: &Path, variable: &str, shape: Option<GridShape>) -> Result<PtxScan> {
    let mut mr = rp_mat::MatReader::open(path)?;
    let endian = mr.endian();
    let vars = mr.variables()?;
    drop(mr);
    let info = vars.iter().find(|v| v.name == variable).ok_or_else(|| {
        InlocError::Mat(
            rp_mat::ErrorKind::VariableNotFound {
                name: variable.to_string(),
                available: vars.iter().map(|v| v.name.clone()).collect(),
            }
            .in_file(path),
        )
    })?;
    let var_err =
        |message: String| InlocError::Variable { path: path.to_path_buf(), variable: variable.into(), message };
    if info.class != Class::Cell {
        return Err(var_err(format!("expected a cell array of {PTX_COLUMNS} column vectors, found {}", info.class)));
    }
    let ncells: usize = info.dims.iter().product();
    if ncells != PTX_COLUMNS || info.dims.len() != 2 {
        return Err(var_err(format!(
            "expected a 1x{PTX_COLUMNS} or {PTX_COLUMNS}x1 cell (x, y, z, intensity, r, g, b), found dims {:?}",
            info.dims
        )));
    }
    let mut file = File::open(path).map_err(|e| io_err(path, e))?;
    file.seek(SeekFrom::Start(info.offset)).map_err(|e| io_err(path, e))?;
    let mut file = BufReader::with_capacity(1 << 20, file);
    let (ty, nbytes, _) = Stream { r: &mut file, endian, pos: 0, path }.tag()?;
    let (xyz, rgb, grid) = if ty == MI_COMPRESSED {
        // Inflated as it is parsed, then checked to the stream's end by rp-mat as its own reader
        // checks a variable: ends exactly at the element's end, Adler-32 equal to the trailer.
        let mut z = rp_mat::CompressedElement::new(&mut file, info.offset, u64::from(nbytes));
        let mut s = Stream { r: &mut z, endian, pos: 0, path };
        let (ty, mbytes, _) = s.tag()?;
        if ty != MI_MATRIX {
            return Err(s.err(format!("compressed element holds data type {ty}, not miMATRIX")));
        }
        // zlib cannot expand more than about 1032:1 (bounds allocations on damaged input).
        if u64::from(mbytes) > u64::from(nbytes) * 1032 + (1 << 20) {
            return Err(s.err(format!("array claims {mbytes} bytes, more than {nbytes} compressed bytes can hold")));
        }
        let out = read_cell(&mut s, u64::from(mbytes), variable, shape, &var_err)?;
        z.finish().map_err(|k| InlocError::Mat(k.in_file(path)))?;
        out
    } else if ty == MI_MATRIX {
        let mut s = Stream { r: &mut file, endian, pos: 8, path };
        read_cell(&mut s, u64::from(nbytes), variable, shape, &var_err)?
    } else {
        return Err(InlocError::Ptx {
            path: path.to_path_buf(),
            message: format!("variable element has data type {ty}, not miMATRIX"),
        });
    };
    finish_scan(xyz, rgb, grid)
}

/// Parses the `miMATRIX` element whose tag was just read (`nbytes` of content follow): the cell
/// of seven columns, each checked to end where its tag says, the cell likewise.
fn read_cell(
    s: &mut Stream<'_>,
    nbytes: u64,
    variable: &str,
    shape: Option<GridShape>,
    var_err: &dyn Fn(String) -> InlocError,
) -> Result<(Vec<f32>, Vec<u8>, GridShape)> {
    let end = s.pos + nbytes;
    let endian = s.endian;
    let (class, _, _) = s.array_header()?;
    if class != MX_CELL {
        return Err(s.err(format!("variable `{variable}` is not a cell array (class {class})")));
    }
    let mut xyz: Vec<f32> = Vec::new();
    let mut rgb: Vec<u8> = Vec::new();
    let mut n_points = 0usize;
    let mut grid = GridShape { rows: 1, cols: 0, order: PointOrder::RowMajor };
    let big = endian == Endian::Big;
    let mut buf = vec![0u8; CHUNK_BYTES];
    for k in 0..PTX_COLUMNS {
        let (ty, cbytes, small) = s.tag()?;
        if ty != MI_MATRIX || small {
            return Err(s.err(format!("{variable}{{{}}} is not an array element (type {ty})", k + 1)));
        }
        let cell_end = s.pos + u64::from(cbytes);
        if cell_end > end {
            return Err(
                s.err(format!("{variable}{{{}}} claims {cbytes} bytes, more than the cell's element has left", k + 1))
            );
        }
        let (class, flags, dims) = s.array_header()?;
        if !(MX_DOUBLE..=15).contains(&class) {
            return Err(var_err(format!("{variable}{{{}}} is not numeric (class {class})", k + 1)));
        }
        if flags & FLAG_COMPLEX != 0 {
            return Err(var_err(format!("{variable}{{{}}} is complex", k + 1)));
        }
        let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).unwrap_or(usize::MAX);
        if dims.len() != 2 || (dims[0] != 1 && dims[1] != 1 && n != 0) {
            return Err(var_err(format!("{variable}{{{}}} has dims {dims:?}, expected a vector", k + 1)));
        }
        if k > 0 && n != n_points {
            return Err(var_err(format!("{variable}{{{}}} has {n} values, {variable}{{1}} has {n_points}", k + 1)));
        }
        let (dty, dbytes, small) = s.tag()?;
        let size =
            type_size(dty).ok_or_else(|| s.err(format!("{variable}{{{}}}: unsupported data type {dty}", k + 1)))?;
        if n.checked_mul(size) != Some(dbytes as usize) {
            return Err(s.err(format!(
                "{variable}{{{}}}: data element holds {dbytes} bytes for {n} values of {size} bytes",
                k + 1
            )));
        }
        if !small && s.pos + u64::from(dbytes) > cell_end {
            return Err(s.err(format!(
                "{variable}{{{}}}: data element claims {dbytes} bytes, more than its array's element has left",
                k + 1
            )));
        }
        if k == 0 {
            n_points = n;
            grid = match shape {
                Some(g) => {
                    if g.rows.checked_mul(g.cols) != Some(n) {
                        return Err(var_err(format!("{n} points do not fill the given {}x{} grid", g.rows, g.cols)));
                    }
                    g
                }
                None => GridShape { rows: 1, cols: n, order: PointOrder::RowMajor },
            };
            let total = n.checked_mul(3).ok_or_else(|| var_err("too many points".into()))?;
            xyz = vec![f32::NAN; total];
            rgb = vec![0u8; total];
        }
        // Values arrive in file order; column-major files are transposed through a tile of
        // whole scanner columns so that the writes into the row-major grid stay sequential.
        let mut sink = ColumnSink::new(grid, k, &mut xyz, &mut rgb);
        if small {
            let mut b = [0u8; 4];
            s.read_exact(&mut b)?;
            for c in b[..dbytes as usize].chunks_exact(size) {
                sink.push(decode(dty, c, big));
            }
        } else {
            let per_chunk = CHUNK_BYTES / size;
            let mut i = 0usize;
            while i < n {
                let m = per_chunk.min(n - i);
                let bytes = &mut buf[..m * size];
                s.read_exact(bytes)?;
                if k == 3 {
                    // intensity: not part of a Scan record
                } else if dty == MI_DOUBLE && !big {
                    for c in bytes.chunks_exact(8) {
                        sink.push(f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]));
                    }
                } else {
                    for c in bytes.chunks_exact(size) {
                        sink.push(decode(dty, c, big));
                    }
                }
                i += m;
            }
        }
        sink.finish();
        // The data's padding, if counted (MATLAB may omit a last element's padding).
        s.end_element(cell_end, &format!("{variable}{{{}}}", k + 1))?;
    }
    s.end_element(end, &format!("variable `{variable}`"))?;
    Ok((xyz, rgb, grid))
}

fn finish_scan(mut xyz: Vec<f32>, rgb: Vec<u8>, grid: GridShape) -> Result<PtxScan> {
    for p in xyz.chunks_exact_mut(3) {
        if p.iter().any(|v| !v.is_finite()) || p.iter().all(|&v| v == 0.0) {
            p.fill(f32::NAN);
        }
    }
    Ok(PtxScan {
        xyz: Grid { width: grid.cols, height: grid.rows, channels: 3, data: xyz },
        rgb: Grid { width: grid.cols, height: grid.rows, channels: 3, data: rgb },
    })
}

/// How [`write_ptx`] writes a scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PtxWriteOptions {
    /// zlib-compress the variable (v7); `None` writes it uncompressed (v6).
    pub compression_level: Option<u32>,
    /// Point order in the file (PTX order is column-major).
    pub order: PointOrder,
}

impl Default for PtxWriteOptions {
    fn default() -> Self {
        PtxWriteOptions { compression_level: Some(1), order: PointOrder::ColumnMajor }
    }
}

struct Enc<W: Write> {
    w: W,
}

impl<W: Write> Enc<W> {
    fn u32s(&mut self, v: &[u32]) -> std::io::Result<()> {
        for x in v {
            self.w.write_all(&x.to_le_bytes())?;
        }
        Ok(())
    }
    /// Flags, dims (2-D) and name of a miMATRIX element, tag included.
    fn matrix_header(&mut self, content_bytes: u64, class: u32, dims: [usize; 2], name: &str) -> std::io::Result<()> {
        self.u32s(&[MI_MATRIX, content_bytes as u32])?;
        self.u32s(&[MI_UINT32, 8, class, 0])?;
        self.u32s(&[MI_INT32, 8, dims[0] as u32, dims[1] as u32])?;
        if name.is_empty() {
            self.u32s(&[MI_INT8, 0])
        } else if name.len() <= 4 {
            self.u32s(&[((name.len() as u32) << 16) | MI_INT8])?;
            let mut b = [0u8; 4];
            b[..name.len()].copy_from_slice(name.as_bytes());
            self.w.write_all(&b)
        } else {
            self.u32s(&[MI_INT8, name.len() as u32])?;
            self.w.write_all(name.as_bytes())?;
            self.w.write_all(&vec![0u8; (pad8(name.len() as u64) - name.len() as u64) as usize])
        }
    }
}

fn name_bytes(name: &str) -> u64 {
    if name.len() <= 4 { 8 } else { 8 + pad8(name.len() as u64) }
}

/// Writes xyz/rgb grids as an InLoc `*.ptx.mat` (variable `A`: x, y, z, intensity as double
/// N×1 columns, r, g, b as uint8 N×1 columns; NaN coordinates kept as NaN, intensity 0).
/// Streams: memory use is independent of the scan size.
pub fn write_ptx(path: &Path, variable: &str, xyz: &Grid<f32>, rgb: &Grid<u8>, opts: &PtxWriteOptions) -> Result<()> {
    let err = |message: String| InlocError::Ptx { path: path.to_path_buf(), message };
    if xyz.channels != 3 || rgb.channels != 3 || !xyz.same_size(rgb) || xyz.data.len() != xyz.pixels() * 3 {
        return Err(err("xyz and rgb grids must both be rows x cols x 3".into()));
    }
    if variable.is_empty() || variable.len() > 63 {
        return Err(err(format!("bad variable name {variable:?}")));
    }
    let (rows, cols) = (xyz.height, xyz.width);
    let n = rows * cols;
    let col_bytes = |size: u64| 8 + 16 + 16 + 8 + 8 + pad8(n as u64 * size);
    let cell_content = 16 + 16 + name_bytes(variable) + 4 * col_bytes(8) + 3 * col_bytes(1);
    if cell_content + 8 > u64::from(u32::MAX) {
        return Err(err(format!("{n} points exceed the 4 GiB limit of a Level-5 MAT element")));
    }
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::with_capacity(1 << 20, file);
    let io = |e: std::io::Error| io_err(path, e);
    let mut header = [b' '; 128];
    let text = b"MATLAB 5.0 MAT-file, written by rightplace rp-inloc (InLoc ptx.mat layout)";
    header[..text.len()].copy_from_slice(text);
    header[116..124].fill(0);
    header[124..126].copy_from_slice(&0x0100u16.to_le_bytes());
    header[126..128].copy_from_slice(b"IM");
    w.write_all(&header).map_err(io)?;
    let order_index = |i: usize| match opts.order {
        PointOrder::RowMajor => i,
        PointOrder::ColumnMajor => (i % rows) * cols + i / rows,
    };
    let body = |enc: &mut Enc<&mut dyn Write>| -> std::io::Result<()> {
        enc.matrix_header(cell_content, MX_CELL, [1, PTX_COLUMNS], variable)?;
        let mut chunk: Vec<u8> = Vec::with_capacity(CHUNK_BYTES);
        for k in 0..PTX_COLUMNS {
            let size = if k < 4 { 8 } else { 1 };
            enc.matrix_header(col_bytes(size) - 8, if k < 4 { MX_DOUBLE } else { MX_UINT8 }, [n, 1], "")?;
            enc.u32s(&[if k < 4 { MI_DOUBLE } else { MI_UINT8 }, (n as u64 * size) as u32])?;
            for i in 0..n {
                let p = order_index(i);
                match k {
                    0..=2 => chunk.extend_from_slice(&f64::from(xyz.data[p * 3 + k]).to_le_bytes()),
                    3 => chunk.extend_from_slice(&0f64.to_le_bytes()),
                    _ => chunk.push(rgb.data[p * 3 + k - 4]),
                }
                if chunk.len() >= CHUNK_BYTES {
                    enc.w.write_all(&chunk)?;
                    chunk.clear();
                }
            }
            enc.w.write_all(&chunk)?;
            chunk.clear();
            let pad = pad8(n as u64 * size) - n as u64 * size;
            enc.w.write_all(&vec![0u8; pad as usize])?;
        }
        Ok(())
    };
    match opts.compression_level {
        None => {
            let mut sink: &mut dyn Write = &mut w;
            body(&mut Enc { w: &mut sink }).map_err(io)?;
        }
        Some(level) => {
            w.write_all(&MI_COMPRESSED.to_le_bytes()).map_err(io)?;
            w.write_all(&0u32.to_le_bytes()).map_err(io)?;
            let mut counter = CountingWriter { w: &mut w, n: 0 };
            {
                let mut z = ZlibEncoder::new(&mut counter, Compression::new(level.min(9)));
                let mut sink: &mut dyn Write = &mut z;
                body(&mut Enc { w: &mut sink }).map_err(io)?;
                z.finish().map_err(io)?;
            }
            let compressed = counter.n;
            if compressed > u64::from(u32::MAX) {
                return Err(err("compressed scan exceeds the 4 GiB limit of a Level-5 MAT element".into()));
            }
            w.seek(SeekFrom::Start(128 + 4)).map_err(io)?;
            w.write_all(&(compressed as u32).to_le_bytes()).map_err(io)?;
        }
    }
    let file = w.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)
}

struct CountingWriter<'a, W: Write> {
    w: &'a mut W,
    n: u64,
}

impl<W: Write> Write for CountingWriter<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let k = self.w.write(buf)?;
        self.n += k as u64;
        Ok(k)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grids(rows: usize, cols: usize) -> (Grid<f32>, Grid<u8>) {
        let n = rows * cols;
        let mut xyz: Vec<f32> = (0..n * 3).map(|i| i as f32 * 0.25 - 3.0).collect();
        xyz[3..6].fill(f32::NAN);
        let rgb: Vec<u8> = (0..n * 3).map(|i| (i * 7 % 256) as u8).collect();
        (Grid::from_vec(cols, rows, 3, xyz).unwrap(), Grid::from_vec(cols, rows, 3, rgb).unwrap())
    }

    #[test]
    fn round_trip_orders_and_compression() {
        let dir = tempfile::tempdir().unwrap();
        for (rows, cols, level) in [(5, 7, None), (5, 7, Some(1)), (5, 7, Some(6)), (3, 70, None), (1, 9, None)] {
            let (xyz, rgb) = grids(rows, cols);
            for order in [PointOrder::ColumnMajor, PointOrder::RowMajor] {
                let p = dir.path().join("s.ptx.mat");
                write_ptx(&p, "A", &xyz, &rgb, &PtxWriteOptions { compression_level: level, order }).unwrap();
                let back = read_ptx(&p, "A", Some(GridShape { rows, cols, order })).unwrap();
                assert_eq!(back.rgb, rgb);
                assert_eq!(back.xyz.shape(), xyz.shape());
                for (a, b) in back.xyz.data.iter().zip(&xyz.data) {
                    assert!(a == b || (a.is_nan() && b.is_nan()));
                }
                // Read by rp-mat too: the file is a valid MAT file.
                let columns = rp_mat::read_cell_columns_as_f32(&p, "A").unwrap();
                assert_eq!(columns.len(), 7);
                let flat = read_ptx(&p, "A", None).unwrap();
                assert_eq!((flat.xyz.height, flat.xyz.width), (1, rows * cols));
            }
        }
    }

    #[test]
    fn damage_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let (xyz, rgb) = grids(4, 4);
        let p = dir.path().join("s.ptx.mat");
        write_ptx(&p, "A", &xyz, &rgb, &PtxWriteOptions { compression_level: None, ..Default::default() }).unwrap();
        let e = read_ptx(&p, "A", Some(GridShape { rows: 3, cols: 4, order: PointOrder::ColumnMajor })).err().unwrap();
        assert!(e.to_string().contains("grid") && e.to_string().contains("s.ptx.mat"), "{e}");
        assert!(read_ptx(&p, "B", None).err().unwrap().to_string().contains("`B`"));
        let bytes = std::fs::read(&p).unwrap();
        for cut in [bytes.len() / 2, bytes.len() - 20, 140] {
            let t = dir.path().join("t.ptx.mat");
            std::fs::write(&t, &bytes[..cut]).unwrap();
            let e = read_ptx(&t, "A", None).err().unwrap();
            assert!(e.to_string().contains("t.ptx.mat"), "{e}");
        }
    }

    #[test]
    fn reads_scipy_fixtures() {
        // rp-mat's fixtures: `A` written by scipy (double and single columns).
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../mat/tests/fixtures");
        #[allow(clippy::needless_range_loop)] // i indexes seven parallel columns
        for f in ["ptx_v6.mat", "ptx_v7.mat", "ptx_col_single_v6.mat", "ptx_col_single_v7.mat"] {
            let p = dir.join(f);
            let cols = rp_mat::read_cell_columns_as_f32(&p, "A").unwrap();
            let s = read_ptx(&p, "A", None).unwrap();
            assert_eq!(s.xyz.width, cols[0].len(), "{f}");
            for i in 0..cols[0].len() {
                let p3 = [cols[0][i], cols[1][i], cols[2][i]];
                let got = &s.xyz.data[i * 3..i * 3 + 3];
                if p3.iter().any(|v| !v.is_finite()) || p3 == [0.0; 3] {
                    assert!(got.iter().all(|v| v.is_nan()), "{f} {i}");
                } else {
                    assert_eq!(got, p3, "{f} {i}");
                }
                for c in 0..3 {
                    assert_eq!(s.rgb.data[i * 3 + c], cols[4 + c][i].round().clamp(0.0, 255.0) as u8, "{f}");
                }
            }
        }
    }

    /// Issue 14, defect 1: the zlib stream of a v7 scan was never checked to its end, so damage
    /// read as other values. In stored (level 0) blocks a value's bytes are plain in the file.
    #[test]
    fn damaged_v7_stream_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let (xyz, rgb) = grids(3, 4);
        let p = dir.path().join("s.ptx.mat");
        let opts = PtxWriteOptions { compression_level: Some(0), order: PointOrder::ColumnMajor };
        write_ptx(&p, "A", &xyz, &rgb, &opts).unwrap();
        let shape = Some(GridShape { rows: 3, cols: 4, order: PointOrder::ColumnMajor });
        read_ptx(&p, "A", shape).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let x0 = f64::from(xyz.data[0]).to_le_bytes();
        let at = bytes.windows(8).position(|w| w == x0).unwrap();
        let mut changed_value = bytes.clone();
        changed_value[at + 7] ^= 0x40;
        let mut bad_adler = bytes.clone();
        *bad_adler.last_mut().unwrap() ^= 1;
        // A longer element (its tag says so) with bytes after the stream.
        let mut trailing = bytes.clone();
        trailing.extend_from_slice(&[0u8; 8]);
        let n = u32::from_le_bytes(trailing[132..136].try_into().unwrap()) + 8;
        trailing[132..136].copy_from_slice(&n.to_le_bytes());
        for (what, b) in [("value", changed_value), ("adler", bad_adler), ("trailing", trailing)] {
            let q = dir.path().join("bad.ptx.mat");
            std::fs::write(&q, &b).unwrap();
            let e = read_ptx(&q, "A", shape).err().unwrap_or_else(|| panic!("{what}: damage not detected"));
            let msg = e.to_string();
            assert!(msg.contains("bad.ptx.mat") && !msg.contains('\n'), "{what}: {msg}");
        }
    }

    /// Issue 14, defect 2: a small data element claiming more than 4 bytes panicked.
    #[test]
    fn small_element_claiming_more_than_4_bytes_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let (xyz, rgb) = grids(1, 5);
        let p = dir.path().join("s.ptx.mat");
        write_ptx(&p, "A", &xyz, &rgb, &PtxWriteOptions { compression_level: None, ..Default::default() }).unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        // The r column's data tag (uint8, 5 bytes) made a small element claiming 5 bytes.
        let tag: Vec<u8> = [MI_UINT8, 5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let at = bytes.windows(8).position(|w| w == tag).unwrap();
        bytes[at..at + 4].copy_from_slice(&((5u32 << 16) | MI_UINT8).to_le_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let got = std::panic::catch_unwind(|| read_ptx(&p, "A", None));
        let msg = got.expect("panicked").err().expect("no error").to_string();
        assert!(msg.contains("s.ptx.mat") && msg.contains("small data element") && !msg.contains('\n'), "{msg}");
    }
}
