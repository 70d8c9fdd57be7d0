//! What a stage's compute function hands back for one item: named arrays and typed records.

use rp_core::Grid;
use rp_store::{AnyRecord, Array, Element, RawArray};

/// The outputs of one computed item.
#[derive(Clone, Debug, Default)]
pub struct Output {
    pub arrays: Vec<(String, RawArray)>,
    pub records: Vec<AnyRecord>,
}

impl Output {
    pub fn new() -> Self {
        Output::default()
    }

    /// Adds a named array.
    pub fn array<T: Element>(mut self, name: &str, a: &Array<T>) -> Self {
        self.arrays.push((name.to_string(), RawArray::from_array(a)));
        self
    }

    /// Adds a grid as a `height × width × channels` array.
    pub fn grid<T: Element>(mut self, name: &str, g: &Grid<T>) -> Self {
        self.arrays.push((
            name.to_string(),
            RawArray { dtype: T::DTYPE, shape: g.shape().to_vec(), bytes: bytemuck::cast_slice(&g.data).to_vec() },
        ));
        self
    }

    /// Adds a record.
    pub fn record(mut self, r: impl Into<AnyRecord>) -> Self {
        self.records.push(r.into());
        self
    }

    /// Adds many records.
    pub fn records<R: Into<AnyRecord>>(mut self, rs: impl IntoIterator<Item = R>) -> Self {
        self.records.extend(rs.into_iter().map(Into::into));
        self
    }
}

/// Converts a stored `h × w × c` array back into a grid.
pub fn grid_from_array<T: Element>(a: Array<T>) -> anyhow::Result<Grid<T>> {
    match a.shape.as_slice() {
        [h, w, c] => Ok(Grid::from_vec(*w, *h, *c, a.data)?),
        [h, w] => Ok(Grid::from_vec(*w, *h, 1, a.data)?),
        s => anyhow::bail!("expected a 2- or 3-dimensional array, got shape {s:?}"),
    }
}

/// How an item ended.
#[derive(Clone, Debug)]
pub enum Outcome {
    Done(Output),
    /// Bad input for this item, recorded instead of failing the run.
    Skip(String),
}
