//! Similarity maps: per-pixel cosine similarity of two dense descriptor grids (paper eq. 8).

use crate::error::{Result, TrainPvError, shape_err};

/// A similarity map `S_D` (row-major `height × width`) with an optional validity mask (`true` =
/// the render has a point there) and optional extra input channels of the same size (TrainPNV+S:
/// normal agreement and semantic masks beside the cosine map). The mask applies to every
/// channel: the network sees 0 in each channel of an invalid pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct SimilarityMap {
    pub height: usize,
    pub width: usize,
    pub values: Vec<f32>,
    pub valid: Option<Vec<bool>>,
    /// Further input channels, each `height × width` (empty for TrainPV's 1-channel input).
    pub extra: Vec<Vec<f32>>,
}

impl SimilarityMap {
    /// Builds a 1-channel map, checking lengths and finiteness.
    pub fn new(height: usize, width: usize, values: Vec<f32>, valid: Option<Vec<bool>>) -> Result<Self> {
        let map = Self { height, width, values, valid, extra: Vec::new() };
        map.check()?;
        Ok(map)
    }

    /// This map with `extra` input channels after the similarity (checked as the map is).
    pub fn with_extra(mut self, extra: Vec<Vec<f32>>) -> Result<Self> {
        self.extra = extra;
        self.check()?;
        Ok(self)
    }

    /// Input channels: the similarity and the extra ones.
    pub fn channels(&self) -> usize {
        1 + self.extra.len()
    }

    /// Checks lengths (`values`, `valid` and every extra channel = `height * width`, > 0) and
    /// finiteness.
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
        for (c, e) in self.extra.iter().enumerate() {
            if e.len() != n {
                return Err(shape_err(&format!("similarity map extra channel {}", c + 1), n, e.len()));
            }
            if let Some(i) = e.iter().position(|v| !v.is_finite()) {
                return Err(TrainPvError::Invalid(format!(
                    "similarity map extra channel {} value {i} is not finite ({})",
                    c + 1,
                    e[i]
                )));
            }
        }
        Ok(())
    }

    /// Average-pooled by `factor` (≥ 1): output pixel `(Y, X)` covers input rows
    /// `Y·factor .. (Y+1)·factor` and columns likewise (clipped at the border, so the output is
    /// `⌈h/factor⌉ × ⌈w/factor⌉`); its value in each channel is the mean of that channel's masked
    /// values ([`SimilarityMap::masked_values`]) over the pixels of the block (invalid pixels count
    /// as 0, as in the network's input), and it is valid when any pixel of the block is. `factor`
    /// 1 returns a copy.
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
        let pool = |v: &[f32]| -> Vec<f32> {
            let mut values = vec![0f32; ph * pw];
            for by in 0..ph {
                for bx in 0..pw {
                    let (y0, y1) = (by * factor, ((by + 1) * factor).min(h));
                    let (x0, x1) = (bx * factor, ((bx + 1) * factor).min(w));
                    let mut s = 0f64;
                    for y in y0..y1 {
                        s += v[y * w + x0..y * w + x1].iter().map(|&a| f64::from(a)).sum::<f64>();
                    }
                    values[by * pw + bx] = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
                }
            }
            values
        };
        let valid = self.valid.as_ref().map(|inp| {
            let mut out = vec![false; ph * pw];
            for by in 0..ph {
                for bx in 0..pw {
                    let (y0, y1) = (by * factor, ((by + 1) * factor).min(h));
                    let (x0, x1) = (bx * factor, ((bx + 1) * factor).min(w));
                    out[by * pw + bx] = (y0..y1).any(|y| inp[y * w + x0..y * w + x1].iter().any(|&b| b));
                }
            }
            out
        });
        let extra = (0..self.extra.len()).map(|c| pool(&self.masked_channel(c + 1))).collect();
        Self::new(ph, pw, pool(&self.masked_values()), valid)?.with_extra(extra)
    }

    /// Channel `c` (0 = the similarity, 1.. = the extra channels) with invalid pixels set to 0.
    pub fn masked_channel(&self, c: usize) -> Vec<f32> {
        let values = if c == 0 { &self.values } else { &self.extra[c - 1] };
        match &self.valid {
            None => values.clone(),
            Some(valid) => values.iter().zip(valid).map(|(&v, &ok)| if ok { v } else { 0.0 }).collect(),
        }
    }

    /// Every channel with invalid pixels set to 0, channel after channel (`channels × h × w`):
    /// the network's input.
    pub fn masked_input(&self) -> Vec<f32> {
        (0..self.channels()).flat_map(|c| self.masked_channel(c)).collect()
    }

    /// The similarity with invalid pixels set to 0, i.e. what the network sees in its first
    /// channel.
    pub fn masked_values(&self) -> Vec<f32> {
        self.masked_channel(0)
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

    #[test]
    fn extra_channels_are_masked_and_pooled_like_the_similarity() {
        let valid = vec![true, false, true, true];
        let m = SimilarityMap::new(2, 2, vec![1.0, 2.0, 3.0, 4.0], Some(valid))
            .unwrap()
            .with_extra(vec![vec![10.0, 20.0, 30.0, 40.0], vec![-1.0, -1.0, -1.0, -1.0]])
            .unwrap();
        assert_eq!(m.channels(), 3);
        assert_eq!(m.masked_input(), vec![1.0, 0.0, 3.0, 4.0, 10.0, 0.0, 30.0, 40.0, -1.0, 0.0, -1.0, -1.0]);
        let p = m.avg_pooled(2).unwrap();
        assert_eq!(p.values, vec![2.0]);
        assert_eq!(p.extra, vec![vec![20.0], vec![-0.75]]);
        // A channel of the wrong size or with a NaN is refused, naming the channel.
        let e = m.clone().with_extra(vec![vec![0.0; 3]]).unwrap_err().to_string();
        assert!(e.contains("extra channel 1"), "{e}");
        let e = m.with_extra(vec![vec![0.0; 4], vec![0.0, f32::NAN, 0.0, 0.0]]).unwrap_err().to_string();
        assert!(e.contains("extra channel 2 value 1"), "{e}");
    }
}
