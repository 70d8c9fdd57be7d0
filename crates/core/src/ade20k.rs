//! ADE20K class ids (1-based, the index order of `object150_info.csv`; 0 = unlabelled) that the
//! built-in building uses, so that generator, tests and stages agree on them.

/// Number of ADE20K classes; valid labels are `0..=NUM_CLASSES`.
pub const NUM_CLASSES: u16 = 150;
/// No label.
pub const UNLABELLED: u16 = 0;

pub const WALL: u16 = 1;
pub const FLOOR: u16 = 4;
pub const CEILING: u16 = 6;
pub const WINDOW: u16 = 9;
pub const CABINET: u16 = 11;
pub const PERSON: u16 = 13;
pub const DOOR: u16 = 15;
pub const TABLE: u16 = 16;
pub const PLANT: u16 = 18;
pub const CHAIR: u16 = 20;
pub const PAINTING: u16 = 23;
pub const SHELF: u16 = 25;
pub const RUG: u16 = 29;
pub const COLUMN: u16 = 43;
pub const BOX: u16 = 42;
pub const BOOK: u16 = 68;
pub const POSTER: u16 = 101;
pub const MONITOR: u16 = 144;
pub const BULLETIN_BOARD: u16 = 145;
