//! Level-5 MAT-file constants: data types (`mi*`), array classes (`mx*`), flags and endianness.

use std::fmt;

/// Size of the file header (descriptive text, subsystem offset, version, endian indicator).
pub const HEADER_LEN: usize = 128;
/// Length of the descriptive text at the start of the header.
pub const HEADER_TEXT_LEN: usize = 116;
/// Version field of a Level-5 file (v6 and v7 alike).
pub const VERSION_5: u16 = 0x0100;
/// Version field MATLAB writes into the 128-byte preamble of a v7.3 (HDF5) file.
pub const VERSION_73: u16 = 0x0200;
/// HDF5 superblock signature; v7.3 files carry it at byte 512 (after a user block).
pub const HDF5_SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

/// Array-flags bit: the array has an imaginary part.
pub const FLAG_COMPLEX: u32 = 0x0800;
/// Array-flags bit: the array is global (ignored when reading).
pub const FLAG_GLOBAL: u32 = 0x0400;
/// Array-flags bit: the array is logical.
pub const FLAG_LOGICAL: u32 = 0x0200;

/// Byte order of a MAT file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Endian {
    /// Little-endian (endian indicator reads "IM").
    #[default]
    Little,
    /// Big-endian (endian indicator reads "MI").
    Big,
}

impl Endian {
    pub(crate) fn u16(self, b: [u8; 2]) -> u16 {
        match self {
            Endian::Little => u16::from_le_bytes(b),
            Endian::Big => u16::from_be_bytes(b),
        }
    }
    pub(crate) fn u32(self, b: [u8; 4]) -> u32 {
        match self {
            Endian::Little => u32::from_le_bytes(b),
            Endian::Big => u32::from_be_bytes(b),
        }
    }
    pub(crate) fn u32_bytes(self, v: u32) -> [u8; 4] {
        match self {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        }
    }
    pub(crate) fn u16_bytes(self, v: u16) -> [u8; 2] {
        match self {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        }
    }
}

/// Data type of a data element (the `mi*` constants of the format).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MiType {
    Int8 = 1,
    UInt8 = 2,
    Int16 = 3,
    UInt16 = 4,
    Int32 = 5,
    UInt32 = 6,
    Single = 7,
    Double = 9,
    Int64 = 12,
    UInt64 = 13,
    Matrix = 14,
    Compressed = 15,
    Utf8 = 16,
    Utf16 = 17,
    Utf32 = 18,
}

impl MiType {
    pub(crate) fn from_u32(v: u32) -> Option<MiType> {
        Some(match v {
            1 => MiType::Int8,
            2 => MiType::UInt8,
            3 => MiType::Int16,
            4 => MiType::UInt16,
            5 => MiType::Int32,
            6 => MiType::UInt32,
            7 => MiType::Single,
            9 => MiType::Double,
            12 => MiType::Int64,
            13 => MiType::UInt64,
            14 => MiType::Matrix,
            15 => MiType::Compressed,
            16 => MiType::Utf8,
            17 => MiType::Utf16,
            18 => MiType::Utf32,
            _ => return None,
        })
    }

    /// Bytes per value; 0 for the container types.
    pub(crate) fn size(self) -> usize {
        match self {
            MiType::Int8 | MiType::UInt8 | MiType::Utf8 => 1,
            MiType::Int16 | MiType::UInt16 | MiType::Utf16 => 2,
            MiType::Int32 | MiType::UInt32 | MiType::Single | MiType::Utf32 => 4,
            MiType::Double | MiType::Int64 | MiType::UInt64 => 8,
            MiType::Matrix | MiType::Compressed => 0,
        }
    }
}

impl fmt::Display for MiType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            MiType::Int8 => "miINT8",
            MiType::UInt8 => "miUINT8",
            MiType::Int16 => "miINT16",
            MiType::UInt16 => "miUINT16",
            MiType::Int32 => "miINT32",
            MiType::UInt32 => "miUINT32",
            MiType::Single => "miSINGLE",
            MiType::Double => "miDOUBLE",
            MiType::Int64 => "miINT64",
            MiType::UInt64 => "miUINT64",
            MiType::Matrix => "miMATRIX",
            MiType::Compressed => "miCOMPRESSED",
            MiType::Utf8 => "miUTF8",
            MiType::Utf16 => "miUTF16",
            MiType::Utf32 => "miUTF32",
        };
        f.write_str(s)
    }
}

/// The ten MATLAB numeric classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NumericClass {
    Double,
    Single,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
}

impl NumericClass {
    /// MATLAB's name for the class (`class(x)`).
    pub fn name(self) -> &'static str {
        match self {
            NumericClass::Double => "double",
            NumericClass::Single => "single",
            NumericClass::Int8 => "int8",
            NumericClass::UInt8 => "uint8",
            NumericClass::Int16 => "int16",
            NumericClass::UInt16 => "uint16",
            NumericClass::Int32 => "int32",
            NumericClass::UInt32 => "uint32",
            NumericClass::Int64 => "int64",
            NumericClass::UInt64 => "uint64",
        }
    }

    pub(crate) fn mx_code(self) -> u8 {
        match self {
            NumericClass::Double => 6,
            NumericClass::Single => 7,
            NumericClass::Int8 => 8,
            NumericClass::UInt8 => 9,
            NumericClass::Int16 => 10,
            NumericClass::UInt16 => 11,
            NumericClass::Int32 => 12,
            NumericClass::UInt32 => 13,
            NumericClass::Int64 => 14,
            NumericClass::UInt64 => 15,
        }
    }

    /// The data type MATLAB uses to store this class without narrowing.
    pub(crate) fn mi_type(self) -> MiType {
        match self {
            NumericClass::Double => MiType::Double,
            NumericClass::Single => MiType::Single,
            NumericClass::Int8 => MiType::Int8,
            NumericClass::UInt8 => MiType::UInt8,
            NumericClass::Int16 => MiType::Int16,
            NumericClass::UInt16 => MiType::UInt16,
            NumericClass::Int32 => MiType::Int32,
            NumericClass::UInt32 => MiType::UInt32,
            NumericClass::Int64 => MiType::Int64,
            NumericClass::UInt64 => MiType::UInt64,
        }
    }
}

impl fmt::Display for NumericClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Array class as stored in the array flags (the `mx*` constants), including the ones this
/// crate recognises but does not read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Class {
    Cell,
    Struct,
    Object,
    Char,
    Sparse,
    Numeric(NumericClass),
    /// A numeric class with the logical flag set (MATLAB stores logicals as uint8).
    Logical,
    Function,
    Opaque,
}

impl Class {
    pub(crate) fn from_code(code: u8) -> Option<Class> {
        Some(match code {
            1 => Class::Cell,
            2 => Class::Struct,
            3 => Class::Object,
            4 => Class::Char,
            5 => Class::Sparse,
            6 => Class::Numeric(NumericClass::Double),
            7 => Class::Numeric(NumericClass::Single),
            8 => Class::Numeric(NumericClass::Int8),
            9 => Class::Numeric(NumericClass::UInt8),
            10 => Class::Numeric(NumericClass::Int16),
            11 => Class::Numeric(NumericClass::UInt16),
            12 => Class::Numeric(NumericClass::Int32),
            13 => Class::Numeric(NumericClass::UInt32),
            14 => Class::Numeric(NumericClass::Int64),
            15 => Class::Numeric(NumericClass::UInt64),
            16 => Class::Function,
            17 => Class::Opaque,
            _ => return None,
        })
    }

    /// MATLAB's name for the class.
    pub fn name(self) -> &'static str {
        match self {
            Class::Cell => "cell",
            Class::Struct => "struct",
            Class::Object => "object",
            Class::Char => "char",
            Class::Sparse => "sparse",
            Class::Numeric(c) => c.name(),
            Class::Logical => "logical",
            Class::Function => "function_handle",
            Class::Opaque => "opaque",
        }
    }
}

impl fmt::Display for Class {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Round `n` up to the next multiple of 8 (data elements are padded to 64-bit boundaries).
pub(crate) fn pad8(n: u64) -> u64 {
    n.div_ceil(8) * 8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mi_type_codes_round_trip() {
        for code in 0..32u32 {
            if let Some(t) = MiType::from_u32(code) {
                assert_eq!(t as u32, code);
            }
        }
        assert_eq!(MiType::from_u32(8), None);
        assert_eq!(MiType::from_u32(10), None);
    }

    #[test]
    fn class_codes_round_trip() {
        for code in 0..=255u8 {
            if let Some(Class::Numeric(c)) = Class::from_code(code) {
                assert_eq!(c.mx_code(), code);
            }
        }
        assert_eq!(Class::from_code(0), None);
        assert_eq!(Class::from_code(18), None);
    }

    #[test]
    fn pad8_rounds_up() {
        assert_eq!(pad8(0), 0);
        assert_eq!(pad8(1), 8);
        assert_eq!(pad8(8), 8);
        assert_eq!(pad8(9), 16);
    }
}
