//! A dense row-major `height × width × channels` array: images, depth, normal, xyz and label maps.

use serde::{Deserialize, Serialize};

/// Row-major `height × width × channels` array. Pixel `(x, y)` channel `c` lives at
/// `(y * width + x) * channels + c`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid<T> {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<T>,
}

/// The data length does not match the stated shape.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("grid data has {len} elements, shape {height}x{width}x{channels} needs {expected}")]
pub struct ShapeError {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub len: usize,
    pub expected: usize,
}

impl<T: Clone> Grid<T> {
    /// A grid filled with `value`.
    pub fn filled(width: usize, height: usize, channels: usize, value: T) -> Self {
        Grid { width, height, channels, data: vec![value; width * height * channels] }
    }
}

impl<T> Grid<T> {
    /// Wraps `data`, checking that its length matches the shape.
    pub fn from_vec(width: usize, height: usize, channels: usize, data: Vec<T>) -> Result<Self, ShapeError> {
        let expected = width * height * channels;
        if data.len() != expected {
            return Err(ShapeError { width, height, channels, len: data.len(), expected });
        }
        Ok(Grid { width, height, channels, data })
    }

    /// Number of pixels (`width * height`).
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// The channels of pixel `(x, y)`.
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> &[T] {
        let i = (y * self.width + x) * self.channels;
        &self.data[i..i + self.channels]
    }

    /// The channels of pixel `(x, y)`, mutable.
    #[inline]
    pub fn pixel_mut(&mut self, x: usize, y: usize) -> &mut [T] {
        let i = (y * self.width + x) * self.channels;
        &mut self.data[i..i + self.channels]
    }

    /// `[height, width, channels]`, the shape a blob of this grid carries.
    pub fn shape(&self) -> [usize; 3] {
        [self.height, self.width, self.channels]
    }

    /// Same shape (ignoring element type) as `other`.
    pub fn same_size<U>(&self, other: &Grid<U>) -> bool {
        self.width == other.width && self.height == other.height
    }
}

impl<T: Copy> Grid<T> {
    /// Channel `c` of pixel `(x, y)`.
    #[inline]
    pub fn at(&self, x: usize, y: usize, c: usize) -> T {
        self.data[(y * self.width + x) * self.channels + c]
    }

    /// Every `step`-th pixel of every `step`-th row, from `(0, 0)`: a `ceil(width / step) ×
    /// ceil(height / step)` grid (`step` 1 is a copy). Panics if `step` is 0.
    pub fn subsampled(&self, step: usize) -> Grid<T> {
        assert!(step > 0, "subsampled: step 0");
        let (w, h) = (self.width.div_ceil(step), self.height.div_ceil(step));
        let mut data = Vec::with_capacity(w * h * self.channels);
        for y in (0..self.height).step_by(step) {
            for x in (0..self.width).step_by(step) {
                data.extend_from_slice(self.pixel(x, y));
            }
        }
        Grid { width: w, height: h, channels: self.channels, data }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsampled_keeps_every_step_th_pixel() {
        let g = Grid::from_vec(5, 3, 1, (0..15).collect::<Vec<i32>>()).unwrap();
        let s = g.subsampled(2);
        assert_eq!((s.width, s.height, s.data), (3, 2, vec![0, 2, 4, 10, 12, 14]));
        assert_eq!(g.subsampled(1), g);
        let rgb = Grid::from_vec(2, 2, 3, (0..12).collect::<Vec<i32>>()).unwrap();
        assert_eq!(rgb.subsampled(2).data, vec![0, 1, 2]);
    }

    #[test]
    fn indexing_is_row_major() {
        let g = Grid::from_vec(3, 2, 2, (0..12).collect::<Vec<i32>>()).unwrap();
        assert_eq!(g.pixel(0, 0), &[0, 1]);
        assert_eq!(g.pixel(2, 0), &[4, 5]);
        assert_eq!(g.pixel(0, 1), &[6, 7]);
        assert_eq!(g.at(2, 1, 1), 11);
        assert_eq!(g.shape(), [2, 3, 2]);
    }

    #[test]
    fn wrong_length_is_rejected() {
        let e = Grid::from_vec(3, 2, 2, vec![0u8; 11]).unwrap_err();
        assert_eq!(e.expected, 12);
        assert_eq!(e.len, 11);
    }
}
