//! Similarity maps: per-pixel cosine similarity of two dense descriptor grids (paper eq. 8).

use crate::error::{Result, TrainPvError, shape_err};

/// A 1-channel similarity map `S_D` (row-major `height × width`) with an
/// optional validity mask (`true` = the render has a point there).
#[derive(Clone, Debug, PartialEq)]
pub struct SimilarityMap {
    pub height: usize,
    pub width: usize,
    pub values: Vec<f32>,
    pub valid: Option<Vec<bool>>,
}

impl SimilarityMap {
    /// Builds a map, checking lengths and finiteness.
    pub fn new(height: usize, width: usize, values: Vec<f32>, valid: Option<Vec<bool>>) -> Result<Self> {
        let map = Self { height, width, values, valid };
        map.check()?;
        Ok(map)
    }

    /// Checks lengths (`values` and `valid` = `height * width`, both > 0) and finiteness.
    pub fn check(&self) -> Result<()> {
        let n = self.height * self.width;
        if n == 0 {
            return Err(shape_err("similarity map", "height, width >= 1", format!("{}x{}", self.height, self.width)));
        }
        if self.values.len() != n {
            return Err(shape_err(
                "similarity map values",
                format!("{n} ({}x{})", self.height, self.width),
                self.values.len(),
            ));
        }
        if let Some(v) = &self.valid
            && v.len() != n
        {
            return Err(shape_err("similarity map valid mask", n, v.len()));
        }
        if let Some(i) = self.values.iter().position(|v| !v.is_finite()) {
            return Err(TrainPvError::Invalid(format!("similarity map value {i} is not finite ({})", self.values[i])));
        }
        Ok(())
    }

    /// Average-pooled by `factor` (≥ 1): output pixel `(Y, X)` covers input rows
    /// `Y·factor .. (Y+1)·factor` and columns likewise (clipped at the border, so the output is
    /// `⌈h/factor⌉ × ⌈w/factor⌉`); its value is the mean of [`SimilarityMap::masked_values`] over the
    /// pixels of the block (invalid pixels count as 0, as in the network's input), and it is valid
    /// when any pixel of the block is. `factor` 1 returns a copy.
    pub fn avg_pooled(&self, factor: usize) -> Result<Self> {
        self.check()?;
        if factor == 0 {
            return Err(TrainPvError::Invalid("pooling factor must be >= 1".into()));
        }
        if factor == 1 {
            return Ok(self.clone());
        }
        let (h, w) = (self.height, self.width);
        let (ph, pw) = (h.div_ceil(factor), w.div_ceil(factor));
        let v = self.masked_values();
        let mut values = vec![0f32; ph * pw];
        let mut valid = self.valid.as_ref().map(|_| vec![false; ph * pw]);
        for by in 0..ph {
            for bx in 0..pw {
                let (y0, y1) = (by * factor, ((by + 1) * factor).min(h));
                let (x0, x1) = (bx * factor, ((bx + 1) * factor).min(w));
                let mut s = 0f64;
                for y in y0..y1 {
                    s += v[y * w + x0..y * w + x1].iter().map(|&a| f64::from(a)).sum::<f64>();
                }
                values[by * pw + bx] = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
                if let (Some(out), Some(inp)) = (valid.as_mut(), self.valid.as_ref()) {
                    out[by * pw + bx] = (y0..y1).any(|y| inp[y * w + x0..y * w + x1].iter().any(|&b| b));
                }
            }
        }
        Self::new(ph, pw, values, valid)
    }

    /// The values with invalid pixels set to 0, i.e. what the network sees.
    pub fn masked_values(&self) -> Vec<f32> {
        match &self.valid {
            None => self.values.clone(),
            Some(valid) => self.values.iter().zip(valid).map(|(&v, &ok)| if ok { v } else { 0.0 }).collect(),
        }
    }
}

/// Per-pixel cosine similarity of two channel-first (`c × h × w`) descriptor grids.
///
/// Each pixel's descriptor is L2-normalised and the two are dotted, giving a
/// value in [-1, 1] (RootSIFT descriptors are non-negative, so [0, 1]). A pixel
/// where either descriptor is all-zero (VLFeat zeroes low-contrast descriptors)
/// gets 0. Accumulates in f64.
pub fn cosine_similarity_map(
    photo_desc: &[f32],
    render_desc: &[f32],
    c: usize,
    h: usize,
    w: usize,
) -> Result<Vec<f32>> {
    let n = c * h * w;
    if c == 0 || h == 0 || w == 0 {
        return Err(shape_err("descriptor grid", "c, h, w >= 1", format!("{c}x{h}x{w}")));
    }
    if photo_desc.len() != n {
        return Err(shape_err("photo descriptors", format!("{n} ({c}x{h}x{w})"), photo_desc.len()));
    }
    if render_desc.len() != n {
        return Err(shape_err("render descriptors", format!("{n} ({c}x{h}x{w})"), render_desc.len()));
    }
    let hw = h * w;
    let mut dot = vec![0f64; hw];
    let mut np = vec![0f64; hw];
    let mut nr = vec![0f64; hw];
    // Channel-outer loop keeps memory access sequential on channel-first grids.
    for ch in 0..c {
        let p = &photo_desc[ch * hw..(ch + 1) * hw];
        let r = &render_desc[ch * hw..(ch + 1) * hw];
        for i in 0..hw {
            let (a, b) = (f64::from(p[i]), f64::from(r[i]));
            dot[i] += a * b;
            np[i] += a * a;
            nr[i] += b * b;
        }
    }
    let mut out = Vec::with_capacity(hw);
    for i in 0..hw {
        let denom = (np[i] * nr[i]).sqrt();
        let v = if denom > 0.0 && denom.is_finite() { dot[i] / denom } else { 0.0 };
        if !v.is_finite() {
            return Err(TrainPvError::Invalid(format!("descriptor at pixel {i} is not finite")));
        }
        out.push(v as f32);
    }
    Ok(out)
}

#[cfg(test)]
mod pool_tests {
    use super::*;

    #[test]
    fn avg_pooled_uses_masked_values_and_clips_partial_blocks() {
        // 3×3, factor 2 → 2×2 blocks of 4, 2, 2 and 1 pixels.
        let v = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];
        let valid = vec![true, false, true, true, true, false, false, false, false];
        let m = SimilarityMap::new(3, 3, v.clone(), Some(valid)).unwrap();
        let p = m.avg_pooled(2).unwrap();
        assert_eq!((p.height, p.width), (2, 2));
        // Block (0,0): 1, 0 (invalid), 4, 5 → 2.5; (0,1): 3, 0 → 1.5; (1,0): 0, 0 → 0; (1,1): 0.
        assert_eq!(p.values, vec![2.5, 1.5, 0.0, 0.0]);
        assert_eq!(p.valid, Some(vec![true, true, false, false]));
        let plain = SimilarityMap::new(3, 3, v, None).unwrap();
        assert_eq!(plain.avg_pooled(2).unwrap().values, vec![3.0, 4.5, 7.5, 9.0]);
        assert_eq!(plain.avg_pooled(1).unwrap(), plain);
        assert!(plain.avg_pooled(0).is_err());
        let one = plain.avg_pooled(5).unwrap();
        assert_eq!((one.height, one.width, one.values[0]), (1, 1, 5.0));
    }
}
