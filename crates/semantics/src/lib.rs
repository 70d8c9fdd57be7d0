//! Semantic superclasses (paper §3.3 and appendix C): the 150 ADE20K classes mapped to *people*,
//! *transient*, *stable*, *fixed* and *outdoor*, and the verification masks that leave out query
//! pixels where appearance and geometry are not expected to match the scans.

mod transfer;

pub use transfer::{LabelledView, transfer_labels_to_scan};

use std::path::Path;

use rp_core::Grid;
use rp_core::ade20k::{NUM_CLASSES, UNLABELLED};
use serde::{Deserialize, Serialize};

/// The mapping shipped with the project (`data/ade20k_superclasses.csv`).
pub const BUILTIN_CSV: &str = include_str!("../../../data/ade20k_superclasses.csv");

/// One of the paper's five superclasses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Superclass {
    People,
    Transient,
    Stable,
    Fixed,
    Outdoor,
}

impl Superclass {
    pub const ALL: [Superclass; 5] =
        [Superclass::People, Superclass::Transient, Superclass::Stable, Superclass::Fixed, Superclass::Outdoor];

    /// Code used in superclass maps: 1..=5, 0 = unlabelled.
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    pub fn from_code(code: u8) -> Option<Superclass> {
        Superclass::ALL.get((code as usize).checked_sub(1)?).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Superclass::People => "people",
            Superclass::Transient => "transient",
            Superclass::Stable => "stable",
            Superclass::Fixed => "fixed",
            Superclass::Outdoor => "outdoor",
        }
    }

    pub fn parse(s: &str) -> Option<Superclass> {
        Superclass::ALL.into_iter().find(|c| c.name() == s)
    }
}

/// The appendix's mask variants: which query pixels verification may look at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MaskVariant {
    /// Keep only *stable* and *fixed* pixels.
    A,
    /// Drop *people* pixels, keep everything else.
    B,
    /// Drop *people* and *transient* pixels, keep everything else (the paper's choice).
    C,
}

impl MaskVariant {
    /// Whether a pixel of this superclass is informative. Unlabelled pixels (class 0) are kept by
    /// B and C, which only name what to drop, and dropped by A, which names what to keep.
    pub fn keeps(self, class: Option<Superclass>) -> bool {
        match (self, class) {
            (MaskVariant::A, Some(c)) => matches!(c, Superclass::Stable | Superclass::Fixed),
            (MaskVariant::A, None) => false,
            (MaskVariant::B, c) => c != Some(Superclass::People),
            (MaskVariant::C, c) => !matches!(c, Some(Superclass::People | Superclass::Transient)),
        }
    }
}

/// Problems with a mapping file or a label map.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SemanticsError {
    #[error("{source_name}:{line}: {what}")]
    Csv { source_name: String, line: usize, what: String },
    #[error("{source_name}: classes {missing:?} have no superclass")]
    Incomplete { source_name: String, missing: Vec<u16> },
    #[error("{source_name}: cannot read: {why}")]
    Read { source_name: String, why: String },
    #[error("label {label} at pixel ({x}, {y}) is outside 0..={NUM_CLASSES}")]
    LabelOutOfRange { label: u16, x: usize, y: usize },
}

/// ADE20K class id → superclass.
#[derive(Clone, Debug, PartialEq)]
pub struct SuperclassTable {
    by_class: [Option<Superclass>; NUM_CLASSES as usize + 1],
    names: Vec<String>,
}

impl SuperclassTable {
    /// The mapping shipped with the project.
    pub fn builtin() -> SuperclassTable {
        Self::parse(BUILTIN_CSV, "data/ade20k_superclasses.csv").expect("the shipped mapping parses")
    }

    /// Reads a mapping file (`idx,name,superclass`, header line first, all 150 classes).
    pub fn from_file(path: &Path) -> Result<SuperclassTable, SemanticsError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SemanticsError::Read { source_name: name.clone(), why: e.to_string() })?;
        Self::parse(&text, &name)
    }

    /// Parses a mapping; `source_name` is used in error messages.
    pub fn parse(text: &str, source_name: &str) -> Result<SuperclassTable, SemanticsError> {
        let err = |line: usize, what: String| SemanticsError::Csv { source_name: source_name.to_string(), line, what };
        let mut by_class = [None; NUM_CLASSES as usize + 1];
        let mut names = vec![String::new(); NUM_CLASSES as usize + 1];
        for (i, line) in text.lines().enumerate().skip(1) {
            let line_no = i + 1;
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').collect();
            if fields.len() != 3 {
                return Err(err(line_no, format!("expected 3 fields idx,name,superclass, found {}", fields.len())));
            }
            let idx: u16 =
                fields[0].trim().parse().map_err(|_| err(line_no, format!("bad class index '{}'", fields[0])))?;
            if idx == 0 || idx > NUM_CLASSES {
                return Err(err(line_no, format!("class index {idx} outside 1..={NUM_CLASSES}")));
            }
            let sc = Superclass::parse(fields[2].trim())
                .ok_or_else(|| err(line_no, format!("unknown superclass '{}'", fields[2].trim())))?;
            if by_class[idx as usize].is_some() {
                return Err(err(line_no, format!("class {idx} listed twice")));
            }
            by_class[idx as usize] = Some(sc);
            names[idx as usize] = fields[1].trim().to_string();
        }
        let missing: Vec<u16> = (1..=NUM_CLASSES).filter(|&c| by_class[c as usize].is_none()).collect();
        if !missing.is_empty() {
            return Err(SemanticsError::Incomplete { source_name: source_name.to_string(), missing });
        }
        Ok(SuperclassTable { by_class, names })
    }

    /// Superclass of a class id; `None` for unlabelled (0) or ids out of range.
    #[inline]
    pub fn superclass(&self, label: u16) -> Option<Superclass> {
        self.by_class.get(label as usize).copied().flatten()
    }

    /// The class name (first synonym) of an id.
    pub fn class_name(&self, label: u16) -> &str {
        self.names.get(label as usize).map(|n| n.split(';').next().unwrap_or("")).unwrap_or("")
    }

    /// The classes belonging to a superclass.
    pub fn classes_of(&self, sc: Superclass) -> Vec<u16> {
        (1..=NUM_CLASSES).filter(|&c| self.superclass(c) == Some(sc)).collect()
    }
}

/// Checks that every label is within `0..=150`.
pub fn validate_labels(labels: &Grid<u16>) -> Result<(), SemanticsError> {
    match labels.data.iter().position(|&l| l > NUM_CLASSES) {
        None => Ok(()),
        Some(i) => {
            let p = i / labels.channels.max(1);
            Err(SemanticsError::LabelOutOfRange { label: labels.data[i], x: p % labels.width, y: p / labels.width })
        }
    }
}

/// Superclass codes (1..=5, 0 = unlabelled) of a label map.
pub fn superclass_map(labels: &Grid<u16>, table: &SuperclassTable) -> Result<Grid<u8>, SemanticsError> {
    validate_labels(labels)?;
    let data = labels.data.iter().map(|&l| table.superclass(l).map_or(0, Superclass::code)).collect();
    Ok(Grid { width: labels.width, height: labels.height, channels: labels.channels, data })
}

/// Verification mask of a label map: 1 where the pixel is informative under `variant`.
pub fn verification_mask(
    labels: &Grid<u16>,
    table: &SuperclassTable,
    variant: MaskVariant,
) -> Result<Grid<u8>, SemanticsError> {
    validate_labels(labels)?;
    let data = labels.data.iter().map(|&l| u8::from(variant.keeps(table.superclass(l)))).collect();
    Ok(Grid { width: labels.width, height: labels.height, channels: labels.channels, data })
}

/// Whether two labels agree at the chosen level (both must be labelled).
#[inline]
pub fn labels_agree(a: u16, b: u16, table: &SuperclassTable, level: PscLevel) -> bool {
    if a == UNLABELLED || b == UNLABELLED {
        return false;
    }
    match level {
        PscLevel::Class => a == b,
        PscLevel::Superclass => table.superclass(a) == table.superclass(b),
    }
}

/// Level at which projective semantic consistency compares labels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PscLevel {
    Class,
    Superclass,
}

/// The `[semantics]` section of `pipeline.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemanticsConfig {
    /// Mapping file; a relative path is relative to the folder of the config file naming it.
    pub superclass_csv: String,
    /// Which pixels the +S methods keep (appendix C; the paper uses C).
    pub mask_variant: MaskVariant,
    /// PSC compares classes or superclasses.
    pub psc_level: PscLevel,
}

impl Default for SemanticsConfig {
    fn default() -> Self {
        SemanticsConfig {
            superclass_csv: "data/ade20k_superclasses.csv".into(),
            mask_variant: MaskVariant::C,
            psc_level: PscLevel::Superclass,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rp_core::ade20k::*;

    #[test]
    fn builtin_matches_the_appendix() {
        let t = SuperclassTable::builtin();
        assert_eq!(t.superclass(PERSON), Some(Superclass::People));
        assert_eq!(t.superclass(CHAIR), Some(Superclass::Transient));
        assert_eq!(t.superclass(BOOK), Some(Superclass::Transient));
        assert_eq!(t.superclass(TABLE), Some(Superclass::Stable));
        assert_eq!(t.superclass(POSTER), Some(Superclass::Stable));
        assert_eq!(t.superclass(WALL), Some(Superclass::Fixed));
        assert_eq!(t.superclass(BULLETIN_BOARD), Some(Superclass::Fixed));
        assert_eq!(t.superclass(2), Some(Superclass::Outdoor));
        assert_eq!(t.superclass(UNLABELLED), None);
        let counts: Vec<usize> = Superclass::ALL.iter().map(|&s| t.classes_of(s).len()).collect();
        assert_eq!(counts, vec![1, 48, 27, 21, 53]);
        assert_eq!(t.class_name(PERSON), "person");
    }

    #[test]
    fn mask_c_removes_exactly_people_and_transient() {
        let t = SuperclassTable::builtin();
        let labels = Grid::from_vec(6, 1, 1, vec![WALL, PERSON, CHAIR, TABLE, UNLABELLED, 3]).unwrap();
        let c = verification_mask(&labels, &t, MaskVariant::C).unwrap();
        assert_eq!(c.data, vec![1, 0, 0, 1, 1, 1]);
        let b = verification_mask(&labels, &t, MaskVariant::B).unwrap();
        assert_eq!(b.data, vec![1, 0, 1, 1, 1, 1]);
        let a = verification_mask(&labels, &t, MaskVariant::A).unwrap();
        assert_eq!(a.data, vec![1, 0, 0, 1, 0, 0]);
        let s = superclass_map(&labels, &t).unwrap();
        assert_eq!(s.data, vec![4, 1, 2, 3, 0, 5]);
    }

    #[test]
    fn bad_labels_and_files_are_named() {
        let t = SuperclassTable::builtin();
        let labels = Grid::from_vec(3, 2, 1, vec![1, 1, 1, 1, 151, 1]).unwrap();
        assert_eq!(
            verification_mask(&labels, &t, MaskVariant::C).unwrap_err(),
            SemanticsError::LabelOutOfRange { label: 151, x: 1, y: 1 }
        );
        let bad = "idx,name,superclass\n1,wall,fixed\n2,building,indoorsy\n";
        let e = SuperclassTable::parse(bad, "my.csv").unwrap_err();
        assert_eq!(e.to_string(), "my.csv:3: unknown superclass 'indoorsy'");
        let short = "idx,name,superclass\n1,wall,fixed\n";
        assert!(matches!(SuperclassTable::parse(short, "s.csv"), Err(SemanticsError::Incomplete { .. })));
    }

    #[test]
    fn psc_levels() {
        let t = SuperclassTable::builtin();
        assert!(labels_agree(WALL, WALL, &t, PscLevel::Class));
        assert!(!labels_agree(WALL, FLOOR, &t, PscLevel::Class));
        assert!(labels_agree(WALL, FLOOR, &t, PscLevel::Superclass));
        assert!(!labels_agree(UNLABELLED, UNLABELLED, &t, PscLevel::Superclass));
    }
}
