//! Range images on an equirectangular scanner grid: 16-bit millimetre ranges along the grid's cell
//! directions. The one expression every range-image point comes from, shared by the dataset's
//! reader (which turns a stored range image into points) and by prepared scans (which keep the
//! ranges instead of the points and compute the same `f32` points where a pass needs them).

/// `(cos, sin)` of the elevation of every grid row and of the azimuth of every grid column, cell
/// centres: rows from straight up to straight down, columns a full turn counter-clockwise about
/// `z` starting at `+x`.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeGrid {
    el: Vec<(f64, f64)>,
    az: Vec<(f64, f64)>,
    /// `mm / 1000` for every `mm` ([`metres_table`]).
    metres: &'static [f64],
}

impl RangeGrid {
    /// The grid of `rows × cols` cells.
    pub fn new(rows: usize, cols: usize) -> RangeGrid {
        let el = (0..rows)
            .map(|r| {
                let e = std::f64::consts::FRAC_PI_2 - (r as f64 + 0.5) / rows as f64 * std::f64::consts::PI;
                (e.cos(), e.sin())
            })
            .collect();
        let az = (0..cols)
            .map(|c| {
                let a = (c as f64 + 0.5) / cols as f64 * std::f64::consts::TAU;
                (a.cos(), a.sin())
            })
            .collect();
        RangeGrid { el, az, metres: metres_table() }
    }

    /// `(rows, cols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.el.len(), self.az.len())
    }

    /// The scan-frame point of cell `(row, col)` at `mm` millimetres (not 0): the cell's direction
    /// times `mm / 1000`, computed in `f64` and stored as `f32`.
    #[inline(always)]
    pub fn point(&self, row: usize, col: usize, mm: u16) -> [f32; 3] {
        let ((ce, se), (ca, sa)) = (self.el[row], self.az[col]);
        let t = self.metres[mm as usize];
        [(ce * ca * t) as f32, (ce * sa * t) as f32, (se * t) as f32]
    }

    /// The range (mm) whose point in cell `(row, col)` is exactly `p`, if there is one: the
    /// rounded length of `p` in millimetres (or one either side), accepted only when
    /// [`RangeGrid::point`] gives back the same bits.
    #[inline]
    pub fn exact_range(&self, row: usize, col: usize, p: [f32; 3]) -> Option<u16> {
        let [x, y, z] = p.map(f64::from);
        let mm = ((x * x + y * y + z * z).sqrt() * 1000.0).round();
        if !(1.0..=u16::MAX as f64).contains(&mm) {
            return None;
        }
        // The rounding, or a millimetre either side of it where the length sits on a half.
        let mm = mm as u16;
        [mm, mm.saturating_sub(1), mm.saturating_add(1)]
            .into_iter()
            .filter(|&m| m > 0)
            .find(|&m| self.point(row, col, m).map(f32::to_bits) == p.map(f32::to_bits))
    }
}

/// `mm / 1000` in `f64` (the division's own rounding) for every `mm`: a load instead of a
/// division in the loops that compute a scan's points again for every render.
fn metres_table() -> &'static [f64] {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| (0..=u16::MAX).map(|m| m as f64 / 1000.0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_the_division() {
        for m in 0..=u16::MAX {
            assert_eq!(metres_table()[m as usize].to_bits(), (m as f64 / 1000.0).to_bits());
        }
    }

    #[test]
    fn points_lie_on_their_cell_directions_and_come_back_exactly() {
        let g = RangeGrid::new(8, 16);
        assert_eq!(g.shape(), (8, 16));
        for (r, c, mm) in [(0, 0, 1u16), (3, 7, 4321), (7, 15, u16::MAX), (4, 0, 1000)] {
            let p = g.point(r, c, mm);
            let len = (p[0] as f64).hypot(p[1] as f64).hypot(p[2] as f64);
            assert!((len - mm as f64 / 1000.0).abs() < 1e-6 * (1.0 + len), "{r} {c} {mm}: {len}");
            assert_eq!(g.exact_range(r, c, p), Some(mm));
        }
        // Row 0 looks up (z > 0), the last row down; column 0 near +x.
        assert!(g.point(0, 0, 1000)[2] > 0.9 && g.point(7, 0, 1000)[2] < -0.9);
        let p = g.point(4, 0, 1000);
        assert!(p[0] > 0.9 && p[1] > 0.0);
        // Off the grid, or not the exact rounding: no range.
        let mut q = g.point(3, 7, 4321);
        q[0] = f32::from_bits(q[0].to_bits() + 1);
        assert_eq!(g.exact_range(3, 7, q), None);
        assert_eq!(g.exact_range(3, 8, g.point(3, 7, 4321)), None);
        assert_eq!(g.exact_range(3, 7, [0.0; 3]), None);
        assert_eq!(g.exact_range(0, 0, [100.0, 0.0, 0.0]), None);
    }
}
