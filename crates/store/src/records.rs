//! Typed tables for the small records the stages produce (poses, candidates, scan-graph edges,
//! scores, errors), one row type per table, so a user can answer questions with `sqlite3` alone.
//! Every row carries the fingerprint of the item that produced it; the `current_<table>` views
//! keep only rows of items that are the head of their stage.

use rusqlite::types::Value;

/// A row type of one typed table.
pub trait Record: Sized {
    /// Table name.
    const TABLE: &'static str;
    /// Column names, in order, without the leading `fingerprint` column.
    const COLUMNS: &'static [&'static str];
    /// SQL column declarations, in the order of `COLUMNS`.
    const DECLS: &'static [&'static str];
    /// Values in the order of `COLUMNS`.
    fn values(&self) -> Vec<Value>;
    /// Reads a row whose columns are `COLUMNS` in order.
    fn from_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<Self>;
}

/// SQL type of a Rust field type.
pub trait SqlType {
    const SQL: &'static str;
}
impl SqlType for String {
    const SQL: &'static str = "TEXT NOT NULL";
}
impl SqlType for i64 {
    const SQL: &'static str = "INTEGER NOT NULL";
}
impl SqlType for f64 {
    const SQL: &'static str = "REAL NOT NULL";
}
impl SqlType for Option<f64> {
    const SQL: &'static str = "REAL";
}
impl SqlType for Option<String> {
    const SQL: &'static str = "TEXT";
}
impl SqlType for Option<i64> {
    const SQL: &'static str = "INTEGER";
}

macro_rules! record {
    ($(#[$meta:meta])* $name:ident => $table:literal { $($(#[$fmeta:meta])* $field:ident : $ty:ty),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty),+
        }

        impl Record for $name {
            const TABLE: &'static str = $table;
            const COLUMNS: &'static [&'static str] = &[$(stringify!($field)),+];
            const DECLS: &'static [&'static str] = &[$(<$ty as SqlType>::SQL),+];
            fn values(&self) -> Vec<Value> {
                vec![$(Value::from(self.$field.clone())),+]
            }
            fn from_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
                let mut i = 0usize;
                Ok($name { $($field: { i += 1; row.get::<_, $ty>(i - 1)? }),+ })
            }
        }
    };
}

record! {
    /// An imported scan. Pose columns are `world_from_scan` (quaternion w,x,y,z; t).
    /// `projection` is `panoramic` or `perspective`; a perspective scan's depth camera is
    /// `fx, fy, cx, cy` at `cols × rows` (NULL for panoramas). Schema version 2 added these.
    ScanRow => "scans" {
        name: String, floor: String, rows: i64, cols: i64, valid_points: i64,
        qw: f64, qx: f64, qy: f64, qz: f64, tx: f64, ty: f64, tz: f64,
        projection: String, fx: Option<f64>, fy: Option<f64>, cx: Option<f64>, cy: Option<f64>,
    }
}

record! {
    /// An imported database image. Pose columns are `camera_from_world`.
    DbImageRow => "db_images" {
        name: String, scan: String, width: i64, height: i64, fx: f64, fy: f64, cx: f64, cy: f64,
        qw: f64, qx: f64, qy: f64, qz: f64, tx: f64, ty: f64, tz: f64, has_labels: i64,
    }
}

record! {
    /// An imported query. Pose columns are the reference `camera_from_world`, NULL when unknown.
    QueryRow => "queries" {
        name: String, split: String, width: i64, height: i64, fx: f64, fy: f64, cx: f64, cy: f64,
        qw: Option<f64>, qx: Option<f64>, qy: Option<f64>, qz: Option<f64>,
        tx: Option<f64>, ty: Option<f64>, tz: Option<f64>, has_labels: i64, has_normals: i64,
    }
}

record! {
    /// A localiser's candidate pose (`camera_from_world`; NULL where the localiser failed).
    CandidateRow => "candidates" {
        query: String, rank: i64, db_image: String,
        qw: Option<f64>, qx: Option<f64>, qy: Option<f64>, qz: Option<f64>,
        tx: Option<f64>, ty: Option<f64>, tz: Option<f64>, score: f64,
    }
}

record! {
    /// Overlap of a scan with a database image; `is_edge` where it passes the threshold.
    EdgeRow => "scangraph_edges" { db_image: String, scan: String, overlap: f64, is_edge: i64 }
}

record! {
    /// What a candidate render covers, per render mode (`single` or `graph`).
    RenderRow => "renders" {
        query: String, rank: i64, db_image: String, mode: String, scans: i64, valid_fraction: f64,
    }
}

record! {
    /// How many of a candidate render's pixels each of its scans gave (the own scan first, then
    /// the scans the graph links, in render order; `pixels` may be 0), per render mode.
    RenderSourceRow => "render_sources" {
        query: String, rank: i64, mode: String, scan: String, pixels: i64, fraction: f64,
    }
}

record! {
    /// One verification score of one candidate. `value` is NULL where the method had no valid
    /// pixel to look at (such a candidate ranks last).
    ScoreRow => "scores" {
        query: String, rank: i64, db_image: String, method: String, mode: String,
        value: Option<f64>, valid_fraction: f64,
    }
}

record! {
    /// The candidate a method picked for a query and its error against the reference pose.
    ChoiceRow => "eval_choices" {
        method: String, query: String, rank: Option<i64>, db_image: Option<String>,
        position_error_m: Option<f64>, orientation_error_deg: Option<f64>,
    }
}

record! {
    /// Percentage of queries a method localised within a threshold pair.
    SummaryRow => "eval_summary" {
        method: String, max_position_m: f64, max_orientation_deg: f64, percent: f64, queries: i64,
    }
}

record! {
    /// One TrainPV training epoch.
    EpochRow => "train_epochs" {
        variant: String, epoch: i64, train_loss: f64, val_loss: f64, val_top1: f64, best: i64,
    }
}

/// A record of any typed table, as a stage hands it to the store.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyRecord {
    Scan(ScanRow),
    DbImage(DbImageRow),
    Query(QueryRow),
    Candidate(CandidateRow),
    Edge(EdgeRow),
    Render(RenderRow),
    Score(ScoreRow),
    Choice(ChoiceRow),
    Summary(SummaryRow),
    Epoch(EpochRow),
    RenderSource(RenderSourceRow),
}

macro_rules! any_record {
    ($($variant:ident($ty:ty)),+) => {
        impl AnyRecord {
            pub(crate) fn table_columns_values(&self) -> (&'static str, &'static [&'static str], Vec<Value>) {
                match self {
                    $(AnyRecord::$variant(r) => (<$ty>::TABLE, <$ty>::COLUMNS, r.values())),+
                }
            }
        }
        $(impl From<$ty> for AnyRecord {
            fn from(r: $ty) -> Self {
                AnyRecord::$variant(r)
            }
        })+

        /// `(table, columns, declarations)` of every typed table, in schema order.
        pub(crate) fn all_tables() -> Vec<(&'static str, &'static [&'static str], &'static [&'static str])> {
            vec![$((<$ty>::TABLE, <$ty>::COLUMNS, <$ty>::DECLS)),+]
        }
    };
}

any_record!(
    Scan(ScanRow),
    DbImage(DbImageRow),
    Query(QueryRow),
    Candidate(CandidateRow),
    Edge(EdgeRow),
    Render(RenderRow),
    Score(ScoreRow),
    Choice(ChoiceRow),
    Summary(SummaryRow),
    Epoch(EpochRow),
    RenderSource(RenderSourceRow)
);
