//! The typed value tree of a MAT file: numeric, logical, char, cell and struct arrays, with
//! dims and data in MATLAB's column-major order, plus accessors and constructors.

use crate::error::ValueError;
use crate::format::{Class, NumericClass};

/// Storage of a numeric array, one variant per MATLAB class (column-major order).
#[derive(Debug, Clone, PartialEq)]
pub enum NumericData {
    F64(Vec<f64>),
    F32(Vec<f32>),
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
    I64(Vec<i64>),
    U64(Vec<u64>),
}

/// Apply `$body` to the vector inside any `NumericData` variant.
macro_rules! with_numeric {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            NumericData::F64($v) => $body,
            NumericData::F32($v) => $body,
            NumericData::I8($v) => $body,
            NumericData::U8($v) => $body,
            NumericData::I16($v) => $body,
            NumericData::U16($v) => $body,
            NumericData::I32($v) => $body,
            NumericData::U32($v) => $body,
            NumericData::I64($v) => $body,
            NumericData::U64($v) => $body,
        }
    };
}

macro_rules! impl_from_vec {
    ($($t:ty => $var:ident),*) => {$(
        impl From<Vec<$t>> for NumericData {
            fn from(v: Vec<$t>) -> NumericData {
                NumericData::$var(v)
            }
        }
    )*};
}
impl_from_vec!(f64 => F64, f32 => F32, i8 => I8, u8 => U8, i16 => I16, u16 => U16, i32 => I32,
    u32 => U32, i64 => I64, u64 => U64);

impl NumericData {
    /// Number of values.
    pub fn len(&self) -> usize {
        with_numeric!(self, v => v.len())
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The MATLAB class this storage corresponds to.
    pub fn class(&self) -> NumericClass {
        match self {
            NumericData::F64(_) => NumericClass::Double,
            NumericData::F32(_) => NumericClass::Single,
            NumericData::I8(_) => NumericClass::Int8,
            NumericData::U8(_) => NumericClass::UInt8,
            NumericData::I16(_) => NumericClass::Int16,
            NumericData::U16(_) => NumericClass::UInt16,
            NumericData::I32(_) => NumericClass::Int32,
            NumericData::U32(_) => NumericClass::UInt32,
            NumericData::I64(_) => NumericClass::Int64,
            NumericData::U64(_) => NumericClass::UInt64,
        }
    }

    /// All values converted to f64 (64-bit integers beyond 2^53 lose precision).
    #[allow(clippy::unnecessary_cast)] // the macro casts every variant, f64 included
    pub fn to_f64_vec(&self) -> Vec<f64> {
        with_numeric!(self, v => v.iter().map(|&x| x as f64).collect())
    }

    /// All values converted to f32.
    #[allow(clippy::unnecessary_cast)] // the macro casts every variant, f64 included
    pub fn to_f32_vec(&self) -> Vec<f32> {
        with_numeric!(self, v => v.iter().map(|&x| x as f32).collect())
    }

    /// Values as f64, without a copy when already stored as f64.
    pub fn into_f64_vec(self) -> Vec<f64> {
        match self {
            NumericData::F64(v) => v,
            other => other.to_f64_vec(),
        }
    }

    /// Values as f32, without a copy when already stored as f32.
    pub fn into_f32_vec(self) -> Vec<f32> {
        match self {
            NumericData::F32(v) => v,
            other => other.to_f32_vec(),
        }
    }

    /// Value `i` converted to f64.
    #[allow(clippy::unnecessary_cast)] // the macro casts every variant, f64 included
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        with_numeric!(self, v => v.get(i).map(|&x| x as f64))
    }
}

/// A numeric array of any of the ten MATLAB numeric classes.
#[derive(Debug, Clone, PartialEq)]
pub struct NumericArray {
    /// Dimensions in MATLAB order (rows, columns, pages, ...); at least two.
    pub dims: Vec<usize>,
    /// Values in column-major order; `data.len() == dims.iter().product()`.
    pub data: NumericData,
}

/// A row-major image-like array: value `(row, col, channel)` is at
/// `data[(row * width + col) * channels + channel]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageHwc<T> {
    pub height: usize,
    pub width: usize,
    pub channels: usize,
    pub data: Vec<T>,
}

/// Convert a column-major H×W×C (or H×W, taken as C = 1) array into a row-major one.
pub fn column_major_hwc_to_row_major<T: Copy>(dims: &[usize], data: &[T]) -> Result<ImageHwc<T>, ValueError> {
    let (h, w, c) = match *dims {
        [h, w] => (h, w, 1),
        [h, w, c] => (h, w, c),
        _ => {
            return Err(ValueError::DimsMismatch { expected: "H×W or H×W×C".into(), found: dims.to_vec() });
        }
    };
    let n = h.checked_mul(w).and_then(|hw| hw.checked_mul(c));
    if n != Some(data.len()) {
        return Err(ValueError::Invalid(format!("{} values for dims {dims:?}", data.len())));
    }
    let mut out = Vec::with_capacity(data.len());
    for row in 0..h {
        for col in 0..w {
            for ch in 0..c {
                out.push(data[row + h * col + h * w * ch]);
            }
        }
    }
    Ok(ImageHwc { height: h, width: w, channels: c, data: out })
}

fn check_len(dims: &[usize], len: usize) -> Result<(), ValueError> {
    if dims.len() < 2 {
        return Err(ValueError::DimsMismatch { expected: "at least two dimensions".into(), found: dims.to_vec() });
    }
    let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if n != Some(len) {
        return Err(ValueError::DimsMismatch {
            expected: format!("dims whose product is {len} (the number of elements)"),
            found: dims.to_vec(),
        });
    }
    Ok(())
}

impl NumericArray {
    /// A numeric array; fails when the dims do not match the number of values.
    pub fn new(dims: Vec<usize>, data: impl Into<NumericData>) -> Result<NumericArray, ValueError> {
        let data = data.into();
        check_len(&dims, data.len())?;
        Ok(NumericArray { dims, data })
    }

    /// The MATLAB class of the stored values.
    pub fn class(&self) -> NumericClass {
        self.data.class()
    }

    /// Convert an H×W×C (or H×W) array into a row-major f64 image.
    pub fn to_hwc_f64(&self) -> Result<ImageHwc<f64>, ValueError> {
        match &self.data {
            NumericData::F64(v) => column_major_hwc_to_row_major(&self.dims, v),
            other => column_major_hwc_to_row_major(&self.dims, &other.to_f64_vec()),
        }
    }

    /// Convert an H×W×C (or H×W) array into a row-major f32 image.
    pub fn to_hwc_f32(&self) -> Result<ImageHwc<f32>, ValueError> {
        match &self.data {
            NumericData::F32(v) => column_major_hwc_to_row_major(&self.dims, v),
            other => column_major_hwc_to_row_major(&self.dims, &other.to_f32_vec()),
        }
    }

    /// Convert a uint8 H×W×C (or H×W) array into a row-major u8 image; other classes are an
    /// error (no silent rescaling).
    pub fn to_hwc_u8(&self) -> Result<ImageHwc<u8>, ValueError> {
        match &self.data {
            NumericData::U8(v) => column_major_hwc_to_row_major(&self.dims, v),
            other => {
                Err(ValueError::UnexpectedClass { expected: "uint8".into(), found: Class::Numeric(other.class()) })
            }
        }
    }
}

/// A logical array.
#[derive(Debug, Clone, PartialEq)]
pub struct LogicalArray {
    pub dims: Vec<usize>,
    pub data: Vec<bool>,
}

/// A char array: UTF-16 code units in column-major order, as MATLAB holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct CharArray {
    pub dims: Vec<usize>,
    pub data: Vec<u16>,
}

impl CharArray {
    /// A 1×N char row from a string.
    pub fn row(s: &str) -> CharArray {
        let data: Vec<u16> = s.encode_utf16().collect();
        CharArray { dims: vec![if data.is_empty() { 0 } else { 1 }, data.len()], data }
    }

    /// A multi-row char array (MATLAB `char('ab', 'cde')`): rows padded with spaces.
    pub fn from_rows(rows: &[&str]) -> CharArray {
        let rows: Vec<Vec<u16>> = rows.iter().map(|r| r.encode_utf16().collect()).collect();
        let width = rows.iter().map(Vec::len).max().unwrap_or(0);
        let height = rows.len();
        let mut data = vec![u16::from(b' '); width * height];
        for (r, row) in rows.iter().enumerate() {
            for (c, &u) in row.iter().enumerate() {
                data[r + height * c] = u;
            }
        }
        CharArray { dims: vec![height, width], data }
    }

    /// Number of rows of a 2-D char array.
    pub fn rows_len(&self) -> usize {
        self.dims.first().copied().unwrap_or(0)
    }

    /// The rows as strings, exactly as stored (MATLAB pads short rows with spaces).
    pub fn rows(&self) -> Result<Vec<String>, ValueError> {
        if self.dims.len() != 2 {
            return Err(ValueError::DimsMismatch { expected: "a 2-D char array".into(), found: self.dims.clone() });
        }
        let (h, w) = (self.dims[0], self.dims[1]);
        Ok((0..h)
            .map(|r| {
                let units: Vec<u16> = (0..w).filter_map(|c| self.data.get(r + h * c)).copied().collect();
                String::from_utf16_lossy(&units)
            })
            .collect())
    }

    /// The text of a char row vector (1×N, or empty).
    pub fn to_string_value(&self) -> Result<String, ValueError> {
        if self.data.is_empty() {
            return Ok(String::new());
        }
        let is_row = self.dims.len() == 2 && self.dims[0] == 1;
        if !is_row {
            return Err(ValueError::DimsMismatch {
                expected: "a 1×N char row vector".into(),
                found: self.dims.clone(),
            });
        }
        Ok(String::from_utf16_lossy(&self.data))
    }
}

impl From<&str> for CharArray {
    fn from(s: &str) -> CharArray {
        CharArray::row(s)
    }
}

/// A cell array.
#[derive(Debug, Clone, PartialEq)]
pub struct CellArray {
    pub dims: Vec<usize>,
    /// Elements in column-major order.
    pub data: Vec<Value>,
}

impl CellArray {
    /// A cell array; fails when the dims do not match the number of elements.
    pub fn new(dims: Vec<usize>, data: Vec<Value>) -> Result<CellArray, ValueError> {
        check_len(&dims, data.len())?;
        Ok(CellArray { dims, data })
    }

    /// Element `i` (column-major linear index, 0-based).
    pub fn get(&self, i: usize) -> Result<&Value, ValueError> {
        self.data.get(i).ok_or(ValueError::IndexOutOfRange { index: i, len: self.data.len() })
    }
}

/// A struct array: `values[element * field_names.len() + field]`, elements in column-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct StructArray {
    pub dims: Vec<usize>,
    pub field_names: Vec<String>,
    pub values: Vec<Value>,
}

impl StructArray {
    /// A struct array from its values, element-major (all fields of element 0, then element 1…).
    pub fn new(dims: Vec<usize>, field_names: Vec<String>, values: Vec<Value>) -> Result<StructArray, ValueError> {
        let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        let expected = n.and_then(|n| n.checked_mul(field_names.len()));
        if dims.len() < 2 || expected != Some(values.len()) {
            return Err(ValueError::DimsMismatch {
                expected: format!("dims whose product times {} fields is {} values", field_names.len(), values.len()),
                found: dims,
            });
        }
        Ok(StructArray { dims, field_names, values })
    }

    /// A 1×N struct array from N elements, each a list of values in `field_names` order.
    pub fn row(field_names: &[&str], elements: Vec<Vec<Value>>) -> Result<StructArray, ValueError> {
        let n = elements.len();
        let nf = field_names.len();
        let mut values = Vec::with_capacity(n * nf);
        for (i, e) in elements.into_iter().enumerate() {
            if e.len() != nf {
                return Err(ValueError::Invalid(format!("struct element {i} has {} values for {nf} fields", e.len())));
            }
            values.extend(e);
        }
        StructArray::new(vec![1, n], field_names.iter().map(|s| s.to_string()).collect(), values)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// True for a struct array with no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Position of a field.
    pub fn field_index(&self, name: &str) -> Result<usize, ValueError> {
        self.field_names
            .iter()
            .position(|f| f == name)
            .ok_or_else(|| ValueError::FieldNotFound { field: name.to_string(), available: self.field_names.clone() })
    }

    /// Field `name` of element `elem` (column-major linear index, 0-based).
    pub fn get(&self, elem: usize, name: &str) -> Result<&Value, ValueError> {
        let f = self.field_index(name)?;
        let len = self.len();
        if elem >= len {
            return Err(ValueError::IndexOutOfRange { index: elem, len });
        }
        self.values.get(elem * self.field_names.len() + f).ok_or(ValueError::IndexOutOfRange { index: elem, len })
    }

    /// Field `name` of a 1×1 struct.
    pub fn field(&self, name: &str) -> Result<&Value, ValueError> {
        if self.len() != 1 {
            return Err(ValueError::DimsMismatch {
                expected: "a 1×1 struct (use get(elem, field) for struct arrays)".into(),
                found: self.dims.clone(),
            });
        }
        self.get(0, name)
    }

    /// Field `name` of every element, in element order.
    pub fn field_values(&self, name: &str) -> Result<Vec<&Value>, ValueError> {
        let f = self.field_index(name)?;
        let nf = self.field_names.len();
        Ok((0..self.len()).filter_map(|e| self.values.get(e * nf + f)).collect())
    }
}

/// One MATLAB value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Numeric(NumericArray),
    Logical(LogicalArray),
    Char(CharArray),
    Cell(CellArray),
    Struct(StructArray),
}

impl From<NumericArray> for Value {
    fn from(a: NumericArray) -> Value {
        Value::Numeric(a)
    }
}
impl From<LogicalArray> for Value {
    fn from(a: LogicalArray) -> Value {
        Value::Logical(a)
    }
}
impl From<CharArray> for Value {
    fn from(a: CharArray) -> Value {
        Value::Char(a)
    }
}
impl From<CellArray> for Value {
    fn from(a: CellArray) -> Value {
        Value::Cell(a)
    }
}
impl From<StructArray> for Value {
    fn from(a: StructArray) -> Value {
        Value::Struct(a)
    }
}

impl Value {
    // ----- constructors -----

    /// A numeric array with the given dims (MATLAB order) and column-major data.
    pub fn numeric(dims: Vec<usize>, data: impl Into<NumericData>) -> Result<Value, ValueError> {
        NumericArray::new(dims, data).map(Value::Numeric)
    }

    /// A 1×1 double.
    pub fn scalar(x: f64) -> Value {
        Value::Numeric(NumericArray { dims: vec![1, 1], data: NumericData::F64(vec![x]) })
    }

    /// A 1×N row vector.
    pub fn row(data: impl Into<NumericData>) -> Value {
        let data = data.into();
        Value::Numeric(NumericArray { dims: vec![1, data.len()], data })
    }

    /// An N×1 column vector.
    pub fn column(data: impl Into<NumericData>) -> Value {
        let data = data.into();
        Value::Numeric(NumericArray { dims: vec![data.len(), 1], data })
    }

    /// The empty 0×0 double (`[]`).
    pub fn empty() -> Value {
        Value::Numeric(NumericArray { dims: vec![0, 0], data: NumericData::F64(Vec::new()) })
    }

    /// A 1×N char row.
    pub fn string(s: &str) -> Value {
        Value::Char(CharArray::row(s))
    }

    /// A 1×N cell array.
    pub fn cell_row(items: Vec<Value>) -> Value {
        Value::Cell(CellArray { dims: vec![1, items.len()], data: items })
    }

    /// An N×1 cell array.
    pub fn cell_column(items: Vec<Value>) -> Value {
        Value::Cell(CellArray { dims: vec![items.len(), 1], data: items })
    }

    // ----- inspection -----

    /// The MATLAB class.
    pub fn class(&self) -> Class {
        match self {
            Value::Numeric(a) => Class::Numeric(a.class()),
            Value::Logical(_) => Class::Logical,
            Value::Char(_) => Class::Char,
            Value::Cell(_) => Class::Cell,
            Value::Struct(_) => Class::Struct,
        }
    }

    /// Dimensions in MATLAB order.
    pub fn dims(&self) -> &[usize] {
        match self {
            Value::Numeric(a) => &a.dims,
            Value::Logical(a) => &a.dims,
            Value::Char(a) => &a.dims,
            Value::Cell(a) => &a.dims,
            Value::Struct(a) => &a.dims,
        }
    }

    /// Number of elements (product of dims).
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    fn unexpected(&self, expected: &str) -> ValueError {
        ValueError::UnexpectedClass { expected: expected.to_string(), found: self.class() }
    }

    pub fn as_numeric(&self) -> Result<&NumericArray, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a),
            _ => Err(self.unexpected("a numeric array")),
        }
    }
    pub fn into_numeric(self) -> Result<NumericArray, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a),
            _ => Err(self.unexpected("a numeric array")),
        }
    }
    pub fn as_logical(&self) -> Result<&LogicalArray, ValueError> {
        match self {
            Value::Logical(a) => Ok(a),
            _ => Err(self.unexpected("a logical array")),
        }
    }
    pub fn as_char(&self) -> Result<&CharArray, ValueError> {
        match self {
            Value::Char(a) => Ok(a),
            _ => Err(self.unexpected("a char array")),
        }
    }
    pub fn as_cell(&self) -> Result<&CellArray, ValueError> {
        match self {
            Value::Cell(a) => Ok(a),
            _ => Err(self.unexpected("a cell array")),
        }
    }
    pub fn into_cell(self) -> Result<CellArray, ValueError> {
        match self {
            Value::Cell(a) => Ok(a),
            _ => Err(self.unexpected("a cell array")),
        }
    }
    pub fn as_struct(&self) -> Result<&StructArray, ValueError> {
        match self {
            Value::Struct(a) => Ok(a),
            _ => Err(self.unexpected("a struct array")),
        }
    }

    // ----- conversions -----

    /// Numeric or logical values converted to f64, column-major.
    pub fn to_f64_vec(&self) -> Result<Vec<f64>, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a.data.to_f64_vec()),
            Value::Logical(a) => Ok(a.data.iter().map(|&b| f64::from(u8::from(b))).collect()),
            _ => Err(self.unexpected("a numeric array")),
        }
    }

    /// Numeric or logical values converted to f32, column-major.
    pub fn to_f32_vec(&self) -> Result<Vec<f32>, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a.data.to_f32_vec()),
            Value::Logical(a) => Ok(a.data.iter().map(|&b| f32::from(u8::from(b))).collect()),
            _ => Err(self.unexpected("a numeric array")),
        }
    }

    /// Like [`Value::to_f64_vec`], without a copy when stored as f64.
    pub fn into_f64_vec(self) -> Result<Vec<f64>, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a.data.into_f64_vec()),
            other => other.to_f64_vec(),
        }
    }

    /// Like [`Value::to_f32_vec`], without a copy when stored as f32.
    pub fn into_f32_vec(self) -> Result<Vec<f32>, ValueError> {
        match self {
            Value::Numeric(a) => Ok(a.data.into_f32_vec()),
            other => other.to_f32_vec(),
        }
    }

    /// The single value of a 1×1 numeric or logical array, as f64.
    pub fn to_scalar_f64(&self) -> Result<f64, ValueError> {
        let v = self.to_f64_vec()?;
        match v.as_slice() {
            [x] => Ok(*x),
            _ => Err(ValueError::DimsMismatch { expected: "a scalar (1×1)".into(), found: self.dims().to_vec() }),
        }
    }

    /// Numeric values as f64 after checking the dims exactly (e.g. `&[3, 4]` for a pose).
    pub fn to_f64_with_dims(&self, dims: &[usize]) -> Result<Vec<f64>, ValueError> {
        let v = self.to_f64_vec()?;
        if self.dims() != dims {
            return Err(ValueError::DimsMismatch { expected: format!("{dims:?}"), found: self.dims().to_vec() });
        }
        Ok(v)
    }

    /// The text of a char row vector.
    pub fn to_string_value(&self) -> Result<String, ValueError> {
        self.as_char()?.to_string_value()
    }

    /// The texts of a cell array of char row vectors, in column-major order.
    pub fn to_string_vec(&self) -> Result<Vec<String>, ValueError> {
        self.as_cell()?.data.iter().map(Value::to_string_value).collect()
    }

    /// Field `name` of a 1×1 struct.
    pub fn field(&self, name: &str) -> Result<&Value, ValueError> {
        self.as_struct()?.field(name)
    }

    /// Element `i` (0-based, column-major) of a cell array.
    pub fn cell(&self, i: usize) -> Result<&Value, ValueError> {
        self.as_cell()?.get(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hwc_conversion_matches_column_major_indexing() {
        // 2×3×2, value = 100*r + 10*c + k, stored column-major.
        let (h, w, c) = (2usize, 3usize, 2usize);
        let mut data = vec![0.0; h * w * c];
        for k in 0..c {
            for col in 0..w {
                for r in 0..h {
                    data[r + h * col + h * w * k] = (100 * r + 10 * col + k) as f64;
                }
            }
        }
        let a = NumericArray::new(vec![h, w, c], data).unwrap();
        let img = a.to_hwc_f64().unwrap();
        assert_eq!((img.height, img.width, img.channels), (2, 3, 2));
        for r in 0..h {
            for col in 0..w {
                for k in 0..c {
                    assert_eq!(img.data[(r * w + col) * c + k], (100 * r + 10 * col + k) as f64);
                }
            }
        }
        assert!(a.to_hwc_u8().is_err());
        let two_d = NumericArray::new(vec![2, 2], vec![1u8, 2, 3, 4]).unwrap();
        assert_eq!(two_d.to_hwc_u8().unwrap().data, vec![1, 3, 2, 4]);
    }

    #[test]
    fn dims_are_checked() {
        assert!(NumericArray::new(vec![2, 2], vec![1.0f64; 3]).is_err());
        assert!(NumericArray::new(vec![4], vec![1.0f64; 4]).is_err());
        assert!(CellArray::new(vec![1, 2], vec![Value::empty()]).is_err());
        assert!(StructArray::new(vec![1, 2], vec!["a".into()], vec![Value::empty()]).is_err());
    }

    #[test]
    fn char_rows_and_strings() {
        let c = CharArray::from_rows(&["ab", "cde"]);
        assert_eq!(c.dims, vec![2, 3]);
        assert_eq!(c.rows().unwrap(), vec!["ab ", "cde"]);
        assert!(c.to_string_value().is_err());
        assert_eq!(Value::string("héllo").to_string_value().unwrap(), "héllo");
        assert_eq!(Value::string("").dims(), &[0, 0]);
    }

    #[test]
    fn struct_access() {
        let s = StructArray::row(
            &["name", "score"],
            vec![vec![Value::string("a"), Value::scalar(1.0)], vec![Value::string("b"), Value::scalar(2.0)]],
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s.get(1, "name").unwrap().to_string_value().unwrap(), "b");
        assert!(matches!(s.get(0, "nope"), Err(ValueError::FieldNotFound { .. })));
        assert!(matches!(s.get(2, "name"), Err(ValueError::IndexOutOfRange { .. })));
        assert!(s.field("name").is_err());
        let scores: Vec<f64> = s.field_values("score").unwrap().iter().map(|v| v.to_scalar_f64().unwrap()).collect();
        assert_eq!(scores, vec![1.0, 2.0]);
        let v = Value::from(s);
        assert!(v.as_cell().is_err());
        assert!(v.to_f64_vec().is_err());
    }

    #[test]
    fn conversions() {
        let v = Value::column(vec![1u8, 2, 255]);
        assert_eq!(v.to_f64_vec().unwrap(), vec![1.0, 2.0, 255.0]);
        assert_eq!(v.dims(), &[3, 1]);
        let f = Value::row(vec![0.5f32, 1.5]);
        assert_eq!(f.clone().into_f32_vec().unwrap(), vec![0.5, 1.5]);
        assert_eq!(f.to_f64_vec().unwrap(), vec![0.5, 1.5]);
        assert!(Value::row(vec![1.0f64, 2.0]).to_scalar_f64().is_err());
        assert_eq!(Value::scalar(3.0).to_scalar_f64().unwrap(), 3.0);
        let cells = Value::cell_row(vec![Value::string("x"), Value::string("yz")]);
        assert_eq!(cells.to_string_vec().unwrap(), vec!["x", "yz"]);
        assert!(cells.cell(2).is_err());
    }
}
