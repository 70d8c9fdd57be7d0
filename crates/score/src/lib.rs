//! Verification scores of one candidate render against its query photo (paper §3, eqs. 1–6):
//! DensePV (appearance), DenseNV (surface normals), DensePNV (appearance weighted by normal
//! agreement), their +S variants (query pixels of ignored superclasses left out) and PSC
//! (projective semantic consistency). Plain functions on arrays: no files, no database.

mod median;

use rp_core::Grid;
use rp_dsift::{BlockedDescriptors, DsiftConfig, block_distances_and_dots};
use rp_semantics::{PscLevel, SuperclassTable, labels_agree};
use serde::{Deserialize, Serialize};

pub use median::{better_half_mean, median, median_f32};

/// A named verification method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Method {
    DensePV,
    DensePVS,
    DenseNV,
    DenseNVS,
    DensePNV,
    DensePNVS,
    PSC,
}

impl Method {
    pub const ALL: [Method; 7] = [
        Method::DensePV,
        Method::DensePVS,
        Method::DenseNV,
        Method::DenseNVS,
        Method::DensePNV,
        Method::DensePNVS,
        Method::PSC,
    ];

    /// Name as in the paper's Table 1.
    pub fn name(self) -> &'static str {
        match self {
            Method::DensePV => "DensePV",
            Method::DensePVS => "DensePV+S",
            Method::DenseNV => "DenseNV",
            Method::DenseNVS => "DenseNV+S",
            Method::DensePNV => "DensePNV",
            Method::DensePNVS => "DensePNV+S",
            Method::PSC => "PSC",
        }
    }

    pub fn parse(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }

    /// Whether the method ignores query pixels of the masked superclasses.
    pub fn semantic(self) -> bool {
        matches!(self, Method::DensePVS | Method::DenseNVS | Method::DensePNVS)
    }
}

/// How the query's descriptors are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryDescriptors {
    /// InLoc's way (exact, the default): the photo is normalised with each render's valid
    /// mask (pixels outside it set to 0), so its descriptors are recomputed for every candidate.
    PerCandidate,
    /// A faster approximation: the photo is normalised over all its pixels once per query and
    /// its descriptors are shared by every candidate. Not InLoc's DensePV; its agreement with
    /// the exact path is printed by `cargo run --release -p rp-pipeline --example per_query_agreement`.
    PerQuery,
}

/// A secondary statistic that orders candidates whose score is exactly equal (DensePV saturates
/// at 1.0 when the median distance lands on frames where one descriptor is zero, below the
/// contrast threshold, and the other a unit vector).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TieBreak {
    /// None (InLoc): equal scores are ordered by the localiser's rank alone.
    None,
    /// Each median score (DensePV, DenseNV, DensePNV and their +S variants) also gets the mean
    /// of the better half of the values its median is taken over ([`better_half_mean`]; for
    /// DensePV 1 / the mean of the smaller half of the distances), which orders equal scores
    /// before the localiser's rank does. The score itself is unchanged.
    BetterHalfMean,
}

/// The `[score]` section of `pipeline.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScoreConfig {
    pub query_descriptors: QueryDescriptors,
    /// Fewer evaluated descriptors (or pixels, for DenseNV and PSC) than this gives no score.
    /// InLoc has no minimum: 0 or 1 score any candidate with at least one evaluated frame.
    pub min_valid: usize,
    /// Descriptor distances are clamped below at this value so identical descriptors give a
    /// finite similarity `1/d` (InLoc's `1/median` is infinite there).
    pub min_descriptor_distance: f64,
    /// Weight used by DensePNV where no normal comparison is possible at a descriptor centre
    /// (0.5 = the weight of orthogonal normals, `w = (1 + 0) / 2`).
    pub pnv_weight_without_normals: f64,
    /// Keep the per-pixel similarity maps (for inspection).
    pub keep_maps: bool,
    /// Secondary statistic for exactly equal scores (off by default: InLoc has none).
    pub tie_break: TieBreak,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        ScoreConfig {
            query_descriptors: QueryDescriptors::PerCandidate,
            min_valid: 1,
            min_descriptor_distance: 1e-6,
            pnv_weight_without_normals: 0.5,
            keep_maps: false,
            tie_break: TieBreak::None,
        }
    }
}

/// MATLAB's `rgb2gray` weights (the exact constants behind its documented 0.2989, 0.5870,
/// 0.1140).
pub const RGB2GRAY_WEIGHTS: [f64; 3] = [0.298936021293775, 0.587043074451121, 0.114020904255103];

/// `double(rgb2gray(I))` of MATLAB on a uint8 image: `round(wr R + wg G + wb B)` with
/// [`RGB2GRAY_WEIGHTS`] evaluated in double precision, halves rounded away from zero; grey
/// values 0..=255 (exact in `f32`).
pub fn rgb_to_gray(rgb: &Grid<u8>) -> Vec<f32> {
    // The same f64 products and sum as `wr * R + wg * G + wb * B` evaluated pixel by pixel,
    // looked up.
    let table = |c: f64| -> [f64; 256] { std::array::from_fn(|v| c * v as f64) };
    let [wr, wg, wb] = RGB2GRAY_WEIGHTS;
    let (tr, tg, tb) = (table(wr), table(wg), table(wb));
    rgb.data
        .chunks_exact(3)
        .map(|p| {
            let s = tr[p[0] as usize] + tg[p[1] as usize] + tb[p[2] as usize];
            // `s.round()` for 0 <= s < 256 without a library call: the fraction `s - trunc(s)`
            // is exact, and halves round up (away from zero).
            // SAFETY: 0 <= s < 256 (non-negative weights summing to 1 up to rounding, u8
            // channels), so the truncation fits a u32.
            let t: u32 = unsafe { s.to_int_unchecked() };
            let k = t + u32::from(s - t as f64 >= 0.5);
            k.min(255) as f32
        })
        .collect()
}

/// The query side of a comparison.
#[derive(Clone, Copy, Debug)]
pub struct QueryView<'a> {
    pub width: usize,
    pub height: usize,
    /// Grey values as [`rgb_to_gray`] gives them (0..=255), `width × height`.
    pub gray: &'a [f32],
    /// Predicted camera-frame unit normals; a zero or non-finite vector = no prediction.
    pub normals: Option<&'a Grid<f32>>,
    /// Predicted ADE20K labels.
    pub labels: Option<&'a Grid<u16>>,
    /// Semantic verification mask (true = informative), for the +S methods.
    pub keep: Option<&'a [bool]>,
}

/// The render side of a comparison.
#[derive(Clone, Copy, Debug)]
pub struct RenderView<'a> {
    /// Grey values as [`rgb_to_gray`] gives them (holes arbitrary), same size as the query.
    pub gray: &'a [f32],
    pub valid: &'a [bool],
    /// Camera-frame normals of the rendered points; NaN = none.
    pub normals: &'a Grid<f32>,
    /// ADE20K labels of the rendered points; 0 = unlabelled.
    pub labels: &'a Grid<u16>,
}

/// A score, with the fraction of the image it was computed from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    pub method: Method,
    /// `None` where no score is defined (too few evaluated frames or pixels, a constant image,
    /// a missing input): such a candidate ranks last.
    pub value: Option<f64>,
    pub valid_fraction: f64,
    /// The [`TieBreak`] statistic (higher is better) where it is on and `value` is defined.
    pub tie_break: Option<f64>,
}

/// Per-pixel maps behind the scores, for inspection and TrainPV.
#[derive(Clone, Debug, PartialEq)]
pub struct SimilarityMaps {
    /// `S_D = 1/‖d_q − d_r‖` on the descriptor grid (`num_y × num_x`), NaN where invalid.
    pub descriptor: Grid<f32>,
    /// Cosine of RootSIFT descriptors on the descriptor grid, 0 where invalid (TrainPV's input
    /// with the default feature extractor).
    pub cosine: Grid<f32>,
    /// `S_N` per pixel, NaN where invalid.
    pub normal: Grid<f32>,
    /// Where the descriptor grid's frames are centred in the image ([`rp_dsift::DescriptorGrid::centre`]),
    /// to read per-pixel maps (normals, semantic masks) at the frames of `descriptor` and `cosine`.
    pub grid: rp_dsift::DescriptorGrid,
}

/// Problems with the inputs of a comparison.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScoreError {
    #[error("{what} has {found} values, the query image needs {expected}")]
    SizeMismatch { what: &'static str, found: usize, expected: usize },
    #[error("dense SIFT: {0}")]
    Dsift(String),
    #[error("the photo was prepared without normalisation and no query descriptors were given")]
    NoQueryDescriptors,
}

impl From<rp_dsift::DsiftError> for ScoreError {
    fn from(e: rp_dsift::DsiftError) -> Self {
        ScoreError::Dsift(e.to_string())
    }
}

fn check_len(what: &'static str, found: usize, expected: usize) -> Result<(), ScoreError> {
    if found != expected { Err(ScoreError::SizeMismatch { what, found, expected }) } else { Ok(()) }
}

/// Checks that every array of a comparison has the query's size.
fn check_inputs(q: &QueryView<'_>, r: &RenderView<'_>) -> Result<(), ScoreError> {
    let n = q.width * q.height;
    check_len("query grey image", q.gray.len(), n)?;
    check_len("render grey image", r.gray.len(), n)?;
    check_len("render valid mask", r.valid.len(), n)?;
    check_len("render normals", r.normals.data.len(), n * 3)?;
    check_len("render labels", r.labels.data.len(), n)?;
    if let Some(k) = q.keep {
        check_len("query semantic mask", k.len(), n)?;
    }
    if let Some(qn) = q.normals {
        check_len("query normals", qn.data.len(), n * 3)?;
    }
    if let Some(ql) = q.labels {
        check_len("query labels", ql.data.len(), n)?;
    }
    Ok(())
}

/// InLoc's `image_normalization(I, mask)`: centred on the mean of the mask's pixels, every
/// pixel outside the mask set to 0, divided by the standard deviation (N − 1) of the centred
/// mask pixels; the result in single precision, as `im2single` makes it. `None` where it is
/// undefined (fewer than two mask pixels, a constant or non-finite image over the mask), where
/// InLoc's code would divide by zero and feed NaN to dense SIFT.
pub fn image_normalization(img: &[f32], mask: &[bool]) -> Option<Vec<f32>> {
    let stats = MaskStats::of(img, mask)?;
    Some(stats.apply(img, mask))
}

/// Mean and N − 1 standard deviation of an image over a mask, in double precision.
#[derive(Clone, Copy, Debug)]
struct MaskStats {
    mean: f64,
    std: f64,
}

impl MaskStats {
    /// The statistics, or `None` where the normalisation is undefined.
    fn of(img: &[f32], mask: &[bool]) -> Option<MaskStats> {
        if img.len() != mask.len() {
            return None;
        }
        // Adding +0.0 for a pixel outside the mask leaves a sum unchanged (a sum that starts at
        // +0.0 never becomes -0.0), so the sums need no branch.
        let count = mask.iter().filter(|&&m| m).count();
        if count < 2 {
            return None;
        }
        let sum = img.iter().zip(mask).fold(0.0f64, |s, (&v, &m)| s + if m { v as f64 } else { 0.0 });
        let mean = sum / count as f64;
        let ss = img.iter().zip(mask).fold(0.0f64, |s, (&v, &m)| s + masked_square(v, mean, m));
        MaskStats::finish(count, mean, ss)
    }

    /// [`MaskStats::of`] of two images over one mask, each sum running over the pixels in the
    /// same order with the same operations, so the results are the same bits; the two images'
    /// sums are interleaved in one pass, which overlaps the latency of their additions (each
    /// sum is a chain of dependent additions).
    fn of_pair(a: &[f32], b: &[f32], mask: &[bool]) -> (Option<MaskStats>, Option<MaskStats>) {
        if a.len() != mask.len() || b.len() != mask.len() {
            return (MaskStats::of(a, mask), MaskStats::of(b, mask));
        }
        let count = mask.iter().filter(|&&m| m).count();
        if count < 2 {
            return (None, None);
        }
        let add = |s: f64, v: f32, m: bool| s + if m { v as f64 } else { 0.0 };
        let pixels = || a.iter().zip(b).zip(mask).map(|((&x, &y), &m)| (x, y, m));
        let (sa, sb) = pixels().fold((0.0f64, 0.0f64), |(sa, sb), (x, y, m)| (add(sa, x, m), add(sb, y, m)));
        let (ma, mb) = (sa / count as f64, sb / count as f64);
        let (qa, qb) = pixels()
            .fold((0.0f64, 0.0f64), |(qa, qb), (x, y, m)| (qa + masked_square(x, ma, m), qb + masked_square(y, mb, m)));
        (MaskStats::finish(count, ma, qa), MaskStats::finish(count, mb, qb))
    }

    /// The standard deviation from the sum of squares, and the check that both are usable.
    fn finish(count: usize, mean: f64, ss: f64) -> Option<MaskStats> {
        let std = (ss / (count - 1) as f64).sqrt();
        (mean.is_finite() && std.is_finite() && std > 0.0).then_some(MaskStats { mean, std })
    }

    /// The normalised image: `(v − mean) / std` on the mask, 0 elsewhere.
    fn apply(&self, img: &[f32], mask: &[bool]) -> Vec<f32> {
        let MaskStats { mean, std } = *self;
        img.iter().zip(mask).map(|(&v, &m)| if m { ((v as f64 - mean) / std) as f32 } else { 0.0 }).collect()
    }
}

/// `(v − mean)²` for a pixel of the mask, +0.0 outside it (a term that leaves a sum unchanged).
#[inline(always)]
fn masked_square(v: f32, mean: f64, m: bool) -> f64 {
    let d = v as f64 - mean;
    if m { d * d } else { 0.0 }
}

/// Descriptors of the query computed once (for [`QueryDescriptors::PerQuery`]): the photo
/// normalised over all its pixels. `Ok(None)` for a constant photo (no score can be defined).
pub fn query_descriptors_once(
    q: &QueryView<'_>,
    dsift: &DsiftConfig,
) -> Result<Option<BlockedDescriptors>, ScoreError> {
    let all = vec![true; q.width * q.height];
    let Some(z) = image_normalization(q.gray, &all) else { return Ok(None) };
    Ok(Some(rp_dsift::try_dense_sift_blocked(&z, q.width, q.height, dsift)?))
}

/// Scores one render against its query with every method, in four steps: [`prepare`] the
/// images as InLoc's DensePV does, [`describe`] both with dense RootSIFT and compare the
/// descriptors frame by frame as they are made, compare the normals and labels, and
/// [`aggregate`] the per-frame and per-pixel values into the scores.
pub fn score_candidate(
    q: &QueryView<'_>,
    r: &RenderView<'_>,
    query_once: Option<&BlockedDescriptors>,
    dsift: &DsiftConfig,
    cfg: &ScoreConfig,
    table: &SuperclassTable,
    psc_level: PscLevel,
) -> Result<(Vec<Score>, Option<SimilarityMaps>), ScoreError> {
    check_inputs(q, r)?;
    let query_once = match cfg.query_descriptors {
        QueryDescriptors::PerQuery => query_once,
        QueryDescriptors::PerCandidate => None,
    };
    let frames = match prepare(q, r, query_once.is_some()) {
        Some(p) => describe(&p, query_once, q.width, q.height, dsift)?,
        None => Frames::none(q.width, q.height, dsift)?,
    };
    let normals = q.normals.map(|qn| normal_agreement(&qn.data, &r.normals.data, r.valid));
    let psc = q.labels.map(|ql| label_agreement(&ql.data, &r.labels.data, r.valid, table, psc_level));
    Ok(aggregate(q, r, &frames, normals.as_ref(), psc, cfg))
}

/// The images dense SIFT sees.
pub struct Prepared {
    /// The photo normalised with the render's mask (`None`: descriptors computed once per query).
    pub query: Option<Vec<f32>>,
    /// The render normalised with its own mask (holes 0).
    pub render: Vec<f32>,
}

/// Step 1: the photo and the render normalised as InLoc's `parfor_densePV` does, both with the
/// render's valid mask ([`image_normalization`]); with `query_once` only the render. `None`
/// where the normalisation is undefined for either image (no or a single valid pixel, a
/// constant image over the mask): appearance then has no score.
pub fn prepare(q: &QueryView<'_>, r: &RenderView<'_>, query_once: bool) -> Option<Prepared> {
    if query_once {
        return Some(Prepared { query: None, render: image_normalization(r.gray, r.valid)? });
    }
    // Both images over the render's mask: their statistics in one pass (the same values as
    // two calls of `image_normalization`).
    let (rs, qs) = MaskStats::of_pair(r.gray, q.gray, r.valid);
    let render = rs?.apply(r.gray, r.valid);
    let query = qs?.apply(q.gray, r.valid);
    Some(Prepared { query: Some(query), render })
}

/// What the comparison of the two descriptor sets gives, frame by frame.
pub struct Frames {
    pub grid: rp_dsift::DescriptorGrid,
    /// Frames compared (the whole grid, or the shorter of two grids).
    pub compared: usize,
    /// L2 distance of the RootSIFT descriptors of each frame (single precision, as InLoc).
    pub distance: Vec<f32>,
    /// Their dot product (the cosine: RootSIFT descriptors have unit L2 norm or are 0).
    pub dot: Vec<f32>,
}

impl Frames {
    /// No frame compared (appearance undefined), on the grid the image size gives.
    fn none(w: usize, h: usize, dsift: &DsiftConfig) -> Result<Frames, ScoreError> {
        let zeros = vec![0.0f32; w * h];
        let grid = rp_dsift::try_dense_sift_blocks(&zeros, w, h, dsift, |_, _| {})?;
        Ok(Frames { grid, compared: 0, distance: Vec::new(), dot: Vec::new() })
    }
}

/// Steps 2 and 3: dense RootSIFT of both prepared images (or the render only, against the
/// query's descriptors computed once), compared block by block as dense SIFT produces them, so
/// that neither descriptor set is stored.
pub fn describe(
    p: &Prepared,
    query_once: Option<&BlockedDescriptors>,
    w: usize,
    h: usize,
    dsift: &DsiftConfig,
) -> Result<Frames, ScoreError> {
    let mut distance = Vec::new();
    let mut dot = Vec::new();
    let (grid, compared) = match (&p.query, query_once) {
        (Some(qz), _) => {
            let grid = rp_dsift::try_dense_sift_pair_blocks(qz, &p.render, w, h, dsift, |_, qb, rb| {
                let (d, c) = block_distances_and_dots(qb, rb);
                distance.extend_from_slice(&d);
                dot.extend_from_slice(&c);
            })?;
            (grid, grid.len())
        }
        (None, Some(qd)) => {
            let grid = rp_dsift::try_dense_sift_blocks(&p.render, w, h, dsift, |blk, rb| {
                // The query's grid matches the render's (same size, same settings); a shorter
                // one would only compare the descriptors both have.
                if let Some(qb) = qd.block(blk) {
                    let (d, c) = block_distances_and_dots(qb, rb);
                    distance.extend_from_slice(&d);
                    dot.extend_from_slice(&c);
                }
            })?;
            (grid, grid.len().min(qd.len()))
        }
        (None, None) => return Err(ScoreError::NoQueryDescriptors),
    };
    Ok(Frames { grid, compared, distance, dot })
}

/// Step 4: the scores from the frame comparisons (DensePV, DensePNV and their +S variants:
/// the frames whose centre pixel is valid in the render, and kept by the semantic mask for
/// +S), the normal agreement (DenseNV, its +S variant) and the label agreement (PSC).
fn aggregate(
    q: &QueryView<'_>,
    r: &RenderView<'_>,
    frames: &Frames,
    normals: Option<&NormalAgreement>,
    psc: Option<(usize, usize)>,
    cfg: &ScoreConfig,
) -> (Vec<Score>, Option<SimilarityMaps>) {
    let (w, h) = (q.width, q.height);
    let n = w * h;
    let keep = |i: usize| q.keep.is_none_or(|k| k[i]);

    // Descriptor grid: a descriptor counts only if its centre pixel is valid in the render.
    let grid = frames.grid;
    let (gx, gy) = (grid.num_x, grid.num_y);
    let mut sd = vec![f32::NAN; gx * gy];
    let mut cosine = vec![0.0f32; gx * gy];
    let mut pv = Vec::with_capacity(gx * gy);
    let mut pv_s = Vec::new();
    let mut pnv = Vec::with_capacity(gx * gy);
    let mut pnv_s = Vec::new();
    for k in 0..frames.compared {
        let (cx, cy) = grid.centre(k);
        if cx >= w || cy >= h || !r.valid[cy * w + cx] {
            continue;
        }
        let i = cy * w + cx;
        let d = (frames.distance[k] as f64).max(cfg.min_descriptor_distance);
        let s = 1.0 / d;
        sd[k] = s as f32;
        cosine[k] = frames.dot[k];
        let wgt = match normals {
            Some(na) if na.ok[i] => (1.0 + (na.sn[i].max(0.0)) as f64) / 2.0,
            _ => cfg.pnv_weight_without_normals,
        };
        pv.push(d);
        pnv.push(wgt * s);
        if keep(i) {
            pv_s.push(d);
            pnv_s.push(wgt * s);
        }
    }
    let total_desc = grid.len().max(1) as f64;

    // Normals per pixel.
    let mut nv = Vec::new();
    let mut nv_s = Vec::new();
    if let Some(na) = normals {
        nv.reserve(n);
        for (i, (&s, &ok)) in na.sn.iter().zip(&na.ok).enumerate() {
            if ok {
                nv.push(s);
                if keep(i) {
                    nv_s.push(s);
                }
            }
        }
    }

    let min = cfg.min_valid.max(1);
    // A +S list holds a subset of its full list; with as many entries it holds the same
    // values, so its median is the full list's.
    let inv_median = |v: &mut Vec<f64>| if v.len() >= min { median(v).map(|m| 1.0 / m) } else { None };
    let med = |v: &mut Vec<f64>| if v.len() >= min { median(v) } else { None };
    let med32 = |v: &mut Vec<f32>| if v.len() >= min { median_f32(v) } else { None };
    let frac_px = |c: usize| c as f64 / n.max(1) as f64;
    let pv_value = inv_median(&mut pv);
    let pv_s_value = if pv_s.len() == pv.len() { pv_value } else { inv_median(&mut pv_s) };
    let nv_value = med32(&mut nv);
    let nv_s_value = if nv_s.len() == nv.len() { nv_value } else { med32(&mut nv_s) };
    let pnv_value = med(&mut pnv);
    let pnv_s_value = if pnv_s.len() == pnv.len() { pnv_value } else { med(&mut pnv_s) };
    // The tie-break statistic of each median (the lists were only reordered by the medians).
    let tb = cfg.tie_break == TieBreak::BetterHalfMean;
    let tb_dist =
        |v: &mut Vec<f64>| if tb && v.len() >= min { better_half_mean(v, false).map(|m| 1.0 / m) } else { None };
    let tb_sim = |v: &mut Vec<f64>| if tb && v.len() >= min { better_half_mean(v, true) } else { None };
    let mut nv64: Vec<f64> = if tb { nv.iter().map(|&x| x as f64).collect() } else { Vec::new() };
    let mut nv_s64: Vec<f64> = if tb { nv_s.iter().map(|&x| x as f64).collect() } else { Vec::new() };
    let tie = [
        tb_dist(&mut pv),
        tb_dist(&mut pv_s),
        tb_sim(&mut nv64),
        tb_sim(&mut nv_s64),
        tb_sim(&mut pnv),
        tb_sim(&mut pnv_s),
    ];
    let mut scores = vec![
        Score {
            method: Method::DensePV,
            valid_fraction: pv.len() as f64 / total_desc,
            value: pv_value,
            tie_break: tie[0],
        },
        Score {
            method: Method::DensePVS,
            valid_fraction: pv_s.len() as f64 / total_desc,
            value: pv_s_value,
            tie_break: tie[1],
        },
        Score { method: Method::DenseNV, valid_fraction: frac_px(nv.len()), value: nv_value, tie_break: tie[2] },
        Score { method: Method::DenseNVS, valid_fraction: frac_px(nv_s.len()), value: nv_s_value, tie_break: tie[3] },
        Score {
            method: Method::DensePNV,
            valid_fraction: pnv.len() as f64 / total_desc,
            value: pnv_value,
            tie_break: tie[4],
        },
        Score {
            method: Method::DensePNVS,
            valid_fraction: pnv_s.len() as f64 / total_desc,
            value: pnv_s_value,
            tie_break: tie[5],
        },
    ];
    no_score_without_inputs(q, &mut scores);
    let (psc_value, psc_frac) = match psc {
        Some((agree, labelled)) if labelled >= min => (Some(agree as f64 / labelled as f64), frac_px(labelled)),
        Some((_, labelled)) => (None, frac_px(labelled)),
        None => (None, 0.0),
    };
    scores.push(Score { method: Method::PSC, value: psc_value, valid_fraction: psc_frac, tie_break: None });

    let maps = cfg.keep_maps.then(|| SimilarityMaps {
        descriptor: Grid { width: gx, height: gy, channels: 1, data: sd },
        cosine: Grid { width: gx, height: gy, channels: 1, data: cosine },
        normal: Grid {
            width: w,
            height: h,
            channels: 1,
            data: normals.map_or_else(|| vec![f32::NAN; n], |na| na.sn.clone()),
        },
        grid,
    });
    (scores, maps)
}

/// The methods an input the query lacks leaves without a score: without predicted normals
/// DenseNV and DensePNV (and their +S variants) — DensePNV would otherwise weigh every frame
/// with `pnv_weight_without_normals` and be DensePV's similarities scaled, shown as a geometric
/// method; without a semantic mask the +S variants.
fn no_score_without_inputs(q: &QueryView<'_>, scores: &mut [Score]) {
    for s in scores.iter_mut() {
        let normal = matches!(s.method, Method::DenseNV | Method::DenseNVS | Method::DensePNV | Method::DensePNVS);
        if (normal && q.normals.is_none()) || (s.method.semantic() && q.keep.is_none()) {
            s.value = None;
            s.tie_break = None;
        }
    }
}

/// PSC's counts: labelled points projected into the query whose label agrees with the
/// query's, and labelled points (both labels known).
fn label_agreement(
    query: &[u16],
    render: &[u16],
    valid: &[bool],
    table: &SuperclassTable,
    level: PscLevel,
) -> (usize, usize) {
    let mut labelled = 0usize;
    let mut agree = 0usize;
    for ((&rl, &qlab), &v) in render.iter().zip(query).zip(valid) {
        if !v {
            continue;
        }
        if let Some(ok) = pixel_labels_agree(qlab, rl, table, level) {
            labelled += 1;
            agree += usize::from(ok);
        }
    }
    (agree, labelled)
}

/// PSC's test of one pixel: `None` where either label is unknown (0), else whether the query's
/// and the render's labels agree at `level` (equal labels agree at either level).
pub fn pixel_labels_agree(query: u16, render: u16, table: &SuperclassTable, level: PscLevel) -> Option<bool> {
    if query == 0 || render == 0 {
        return None;
    }
    Some(render == query || labels_agree(render, query, table, level))
}

/// Pixels whose normals are compared side by side.
const NORMAL_LANES: usize = 8;

/// `S_N` per pixel and whether it is defined there.
struct NormalAgreement {
    sn: Vec<f32>,
    ok: Vec<bool>,
}

fn normal_agreement(a: &[f32], b: &[f32], valid: &[bool]) -> NormalAgreement {
    let n = valid.len();
    let mut sn = vec![f32::NAN; n];
    let mut ok = vec![false; n];
    normal_agreement_into(a, b, valid, &mut sn, &mut ok);
    NormalAgreement { sn, ok }
}

/// `S_N` per pixel: the cosine of the query's and the render's normals (`a`, `b`: 3 values a
/// pixel), clamped to [-1, 1], where the render pixel is valid and both vectors are finite
/// and longer than 1e-6 (`ok`); NaN elsewhere. Pixels go `NORMAL_LANES` at a time with the
/// coordinates de-interleaved, so the arithmetic vectorises (each lane's operations are the
/// scalar ones, so the values are the same). With AVX2 where the CPU has it (the same IEEE
/// operations lane by lane, no fused multiply-adds: the same bits).
fn normal_agreement_into(a: &[f32], b: &[f32], valid: &[bool], sn: &mut [f32], ok: &mut [bool]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { normal_agreement_avx2(a, b, valid, sn, ok) };
    }
    normal_agreement_body(a, b, valid, sn, ok)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn normal_agreement_avx2(a: &[f32], b: &[f32], valid: &[bool], sn: &mut [f32], ok: &mut [bool]) {
    normal_agreement_body(a, b, valid, sn, ok)
}

#[inline(always)]
fn normal_agreement_body(a: &[f32], b: &[f32], valid: &[bool], sn: &mut [f32], ok: &mut [bool]) {
    const L: usize = NORMAL_LANES;
    let n = valid.len();
    let full = n / L * L;
    let blocks = a[..full * 3]
        .chunks_exact(3 * L)
        .zip(b[..full * 3].chunks_exact(3 * L))
        .zip(valid[..full].chunks_exact(L))
        .zip(sn[..full].chunks_exact_mut(L).zip(ok[..full].chunks_exact_mut(L)));
    for (((a, b), v), (sn, ok)) in blocks {
        let mut pa = [[0.0f32; L]; 3];
        let mut pb = [[0.0f32; L]; 3];
        for l in 0..L {
            for c in 0..3 {
                pa[c][l] = a[3 * l + c];
                pb[c][l] = b[3 * l + c];
            }
        }
        for l in 0..L {
            let (s, good) = normal_similarity([pa[0][l], pa[1][l], pa[2][l]], [pb[0][l], pb[1][l], pb[2][l]]);
            let good = good & v[l];
            sn[l] = if good { s } else { f32::NAN };
            ok[l] = good;
        }
    }
    for i in full..n {
        let (s, good) =
            normal_similarity([a[3 * i], a[3 * i + 1], a[3 * i + 2]], [b[3 * i], b[3 * i + 1], b[3 * i + 2]]);
        let good = good & valid[i];
        sn[i] = if good { s } else { f32::NAN };
        ok[i] = good;
    }
}

/// Cosine of two camera-frame normals, clamped to [-1, 1], and whether it is defined (both
/// vectors finite and longer than 1e-6); without branches.
#[inline(always)]
fn normal_similarity(a: [f32; 3], b: [f32; 3]) -> (f32, bool) {
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    let good = na.is_finite() & nb.is_finite() & (na >= 1e-6) & (nb >= 1e-6);
    let c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb);
    let c = if c < -1.0 { -1.0 } else { c };
    let c = if c > 1.0 { 1.0 } else { c };
    (c, good)
}

#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;
