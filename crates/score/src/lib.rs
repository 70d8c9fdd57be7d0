//! Verification scores of one candidate render against its query photo (paper §3, eqs. 1–6):
//! DensePV (appearance), DenseNV (surface normals), DensePNV (appearance weighted by normal
//! agreement), their +S variants (query pixels of ignored superclasses left out) and PSC
//! (projective semantic consistency). Plain functions on arrays: no files, no database.

mod median;

use rp_core::Grid;
use rp_dsift::{BlockedDescriptors, DsiftConfig, block_distances_and_dots, zscore_masked};
use rp_semantics::{PscLevel, SuperclassTable, labels_agree};
use serde::{Deserialize, Serialize};

pub use median::{median, median_f32};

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
    /// InLoc's way: the photo is z-scored over each render's valid pixels, so its descriptors
    /// are recomputed for every candidate.
    PerCandidate,
    /// Faster: the photo is z-scored over all its pixels once per query.
    PerQuery,
}

/// What a hole (pixel no point projects to) looks like in the render before features.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoleFill {
    /// Black, as InLoc's renderer leaves them.
    Black,
    /// The mean of the valid render pixels (zero after z-scoring).
    Mean,
}

/// The `[score]` section of `pipeline.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScoreConfig {
    pub query_descriptors: QueryDescriptors,
    pub hole_fill: HoleFill,
    /// Fewer valid descriptors (or pixels, for DenseNV) than this gives no score.
    pub min_valid: usize,
    /// Descriptor distances are clamped below at this value so identical descriptors give a
    /// finite similarity `1/d`.
    pub min_descriptor_distance: f64,
    /// Weight used by DensePNV where no normal comparison is possible at a descriptor centre
    /// (0.5 = the weight of orthogonal normals, `w = (1 + 0) / 2`).
    pub pnv_weight_without_normals: f64,
    /// Keep the per-pixel similarity maps (for inspection).
    pub keep_maps: bool,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        ScoreConfig {
            query_descriptors: QueryDescriptors::PerCandidate,
            hole_fill: HoleFill::Black,
            min_valid: 16,
            min_descriptor_distance: 1e-6,
            pnv_weight_without_normals: 0.5,
            keep_maps: false,
        }
    }
}

/// Grey value of MATLAB's `rgb2gray` followed by `im2single`: `round(0.2989 R + 0.5870 G +
/// 0.1140 B) / 255`.
pub fn rgb_to_gray(rgb: &Grid<u8>) -> Vec<f32> {
    // The same f64 products and sum as `0.2989 * R + 0.5870 * G + 0.1140 * B` evaluated
    // pixel by pixel, looked up; the rounded sum is an integer 0..=255 whose `/ 255` is
    // looked up too.
    let table = |c: f64| -> [f64; 256] { std::array::from_fn(|v| c * v as f64) };
    let (tr, tg, tb) = (table(0.2989), table(0.5870), table(0.1140));
    let out: [f32; 256] = std::array::from_fn(|k| (k as f64 / 255.0) as f32);
    rgb.data
        .chunks_exact(3)
        .map(|p| {
            let s = tr[p[0] as usize] + tg[p[1] as usize] + tb[p[2] as usize];
            // `s.round()` for 0 <= s < 256 without a library call: the fraction `s - trunc(s)`
            // is exact, and halves round up (away from zero).
            // SAFETY: 0 <= s < 256 (non-negative weights summing to 0.9999, u8 channels), so
            // the truncation fits a u32.
            let t: u32 = unsafe { s.to_int_unchecked() };
            let k = t + u32::from(s - t as f64 >= 0.5);
            out[(k as usize).min(255)]
        })
        .collect()
}

/// The query side of a comparison.
#[derive(Clone, Copy, Debug)]
pub struct QueryView<'a> {
    pub width: usize,
    pub height: usize,
    /// Grey values in 0..1, `width × height`.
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
    /// Grey values in 0..1 (holes arbitrary), same size as the query.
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
    /// `None` where too few valid pixels remained.
    pub value: Option<f64>,
    pub valid_fraction: f64,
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
}

/// Problems with the inputs of a comparison.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScoreError {
    #[error("{what} has {found} values, the query image needs {expected}")]
    SizeMismatch { what: &'static str, found: usize, expected: usize },
    #[error("dense SIFT: {0}")]
    Dsift(String),
}

fn check_len(what: &'static str, found: usize, expected: usize) -> Result<(), ScoreError> {
    if found != expected { Err(ScoreError::SizeMismatch { what, found, expected }) } else { Ok(()) }
}

/// Descriptors of the query computed once (for [`QueryDescriptors::PerQuery`]).
pub fn query_descriptors_once(q: &QueryView<'_>, dsift: &DsiftConfig) -> Result<BlockedDescriptors, ScoreError> {
    let all = vec![true; q.width * q.height];
    let z = zscore_masked(q.gray, &all);
    dense_rootsift(&z, q.width, q.height, dsift)
}

fn dense_rootsift(img: &[f32], w: usize, h: usize, dsift: &DsiftConfig) -> Result<BlockedDescriptors, ScoreError> {
    rp_dsift::try_dense_sift_blocked(img, w, h, dsift).map_err(|e| ScoreError::Dsift(e.to_string()))
}

/// Scores one render against its query with every method.
pub fn score_candidate(
    q: &QueryView<'_>,
    r: &RenderView<'_>,
    query_once: Option<&BlockedDescriptors>,
    dsift: &DsiftConfig,
    cfg: &ScoreConfig,
    table: &SuperclassTable,
    psc_level: PscLevel,
) -> Result<(Vec<Score>, Option<SimilarityMaps>), ScoreError> {
    let (w, h) = (q.width, q.height);
    let n = w * h;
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

    // Appearance: z-score both images over the render's valid pixels (holes of the render
    // filled first), dense RootSIFT on both.
    let need_query = !(cfg.query_descriptors == QueryDescriptors::PerQuery && query_once.is_some());
    let stats = MaskedStats::of(r.gray, need_query.then_some(q.gray), r.valid);
    let fill = match cfg.hole_fill {
        HoleFill::Black => 0.0,
        // The mean of the valid render pixels, as the z-score's own sum gives it.
        HoleFill::Mean => stats.render_mean_f32(),
    };
    let rz = stats.zscore_render(r.gray, r.valid, fill);
    // Distances and dot products of every descriptor pair, block by block as dense SIFT
    // produces them (neither descriptor set is stored).
    let mut dist = Vec::new();
    let mut dot = Vec::new();
    let dsift_err = |e: rp_dsift::DsiftError| ScoreError::Dsift(e.to_string());
    let (grid, compared) = match (cfg.query_descriptors, query_once) {
        (QueryDescriptors::PerQuery, Some(qd)) => {
            let grid = rp_dsift::try_dense_sift_blocks(&rz, w, h, dsift, |blk, rb| {
                // The query's grid matches the render's (same size, same settings); a shorter
                // one would only compare the descriptors both have.
                if let Some(qb) = qd.block(blk) {
                    let (d, c) = block_distances_and_dots(qb, rb);
                    dist.extend_from_slice(&d);
                    dot.extend_from_slice(&c);
                }
            })
            .map_err(dsift_err)?;
            (grid, grid.len().min(qd.len()))
        }
        _ => {
            let qz = stats.zscore_query(q.gray);
            let grid = rp_dsift::try_dense_sift_pair_blocks(&qz, &rz, w, h, dsift, |_, qb, rb| {
                let (d, c) = block_distances_and_dots(qb, rb);
                dist.extend_from_slice(&d);
                dot.extend_from_slice(&c);
            })
            .map_err(dsift_err)?;
            (grid, grid.len())
        }
    };
    drop(rz);

    // Normal agreement S_N per pixel (`normal_ok` false = no comparison possible).
    let mut sn_map = vec![f32::NAN; n];
    let mut normal_ok = vec![false; n];
    if let Some(qn) = q.normals {
        normal_agreement(&qn.data, &r.normals.data, r.valid, &mut sn_map, &mut normal_ok);
    }
    let keep = |i: usize| q.keep.is_none_or(|k| k[i]);

    // Descriptor grid: a descriptor counts only if its centre pixel is valid in the render.
    let (gx, gy) = (grid.num_x, grid.num_y);
    let mut sd = vec![f32::NAN; gx * gy];
    let mut cosine = vec![0.0f32; gx * gy];
    let mut pv = Vec::with_capacity(gx * gy);
    let mut pv_s = Vec::new();
    let mut pnv = Vec::with_capacity(gx * gy);
    let mut pnv_s = Vec::new();
    for k in 0..compared {
        let (cx, cy) = grid.centre(k);
        if cx >= w || cy >= h || !r.valid[cy * w + cx] {
            continue;
        }
        let i = cy * w + cx;
        let d = (dist[k] as f64).max(cfg.min_descriptor_distance);
        let s = 1.0 / d;
        sd[k] = s as f32;
        cosine[k] = dot[k];
        let wgt = if normal_ok[i] { (1.0 + (sn_map[i].max(0.0)) as f64) / 2.0 } else { cfg.pnv_weight_without_normals };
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
    if q.normals.is_some() {
        nv.reserve(n);
        for (i, (&s, &ok)) in sn_map.iter().zip(&normal_ok).enumerate() {
            if ok {
                nv.push(s);
                if keep(i) {
                    nv_s.push(s);
                }
            }
        }
    }

    // PSC: labelled points projected into the query whose label agrees with the query's.
    let psc = q.labels.map(|ql| {
        let mut labelled = 0usize;
        let mut agree = 0usize;
        for ((&rl, &qlab), &v) in r.labels.data.iter().zip(&ql.data).zip(r.valid) {
            if !v || rl == 0 || qlab == 0 {
                continue;
            }
            labelled += 1;
            // Equal labels agree at either level.
            if rl == qlab || labels_agree(rl, qlab, table, psc_level) {
                agree += 1;
            }
        }
        (agree, labelled)
    });

    let min = cfg.min_valid;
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
    let mut scores = vec![
        Score { method: Method::DensePV, valid_fraction: pv.len() as f64 / total_desc, value: pv_value },
        Score { method: Method::DensePVS, valid_fraction: pv_s.len() as f64 / total_desc, value: pv_s_value },
        Score { method: Method::DenseNV, valid_fraction: frac_px(nv.len()), value: nv_value },
        Score { method: Method::DenseNVS, valid_fraction: frac_px(nv_s.len()), value: nv_s_value },
        Score { method: Method::DensePNV, valid_fraction: pnv.len() as f64 / total_desc, value: pnv_value },
        Score { method: Method::DensePNVS, valid_fraction: pnv_s.len() as f64 / total_desc, value: pnv_s_value },
    ];
    if q.normals.is_none() {
        // Without predicted normals the normal methods have nothing to compare.
        for s in scores.iter_mut().filter(|s| matches!(s.method, Method::DenseNV | Method::DenseNVS)) {
            s.value = None;
        }
    }
    if q.keep.is_none() {
        for s in scores.iter_mut().filter(|s| s.method.semantic()) {
            s.value = None;
        }
    }
    let (psc_value, psc_frac) = match psc {
        Some((agree, labelled)) if labelled >= min => (Some(agree as f64 / labelled as f64), frac_px(labelled)),
        Some((_, labelled)) => (None, frac_px(labelled)),
        None => (None, 0.0),
    };
    scores.push(Score { method: Method::PSC, value: psc_value, valid_fraction: psc_frac });

    let maps = cfg.keep_maps.then_some(SimilarityMaps {
        descriptor: Grid { width: gx, height: gy, channels: 1, data: sd },
        cosine: Grid { width: gx, height: gy, channels: 1, data: cosine },
        normal: Grid { width: w, height: h, channels: 1, data: sn_map },
    });
    Ok((scores, maps))
}

/// Sums over the render's valid pixels of the render and (optionally) the query image, for
/// z-scores bit-identical to [`rp_dsift::zscore_masked`] (the same f64 sums in the same pixel
/// order), the two images in one pass and the render's hole filling folded in.
struct MaskedStats {
    count: usize,
    render: (f64, f64),
    query: Option<(f64, f64)>,
}

impl MaskedStats {
    fn of(render: &[f32], query: Option<&[f32]>, valid: &[bool]) -> MaskedStats {
        // Adding +0.0 for an invalid pixel leaves a sum unchanged (a sum that starts at +0.0
        // never becomes -0.0), so the sums need no branch. Both images go in the same pass,
        // each with its own sums in pixel order.
        let pick = |v: f32, m: bool| if m { v as f64 } else { 0.0 };
        let square = |v: f32, mean: f64, m: bool| {
            let d = v as f64 - mean;
            if m { d * d } else { 0.0 }
        };
        let count = valid.iter().filter(|&&v| v).count();
        if count == 0 {
            return MaskedStats { count, render: (0.0, 0.0), query: query.map(|_| (0.0, 0.0)) };
        }
        let c = count as f64;
        match query {
            None => {
                let sum = render.iter().zip(valid).fold(0.0f64, |s, (&v, &m)| s + pick(v, m));
                let mean = sum / c;
                let ss = render.iter().zip(valid).fold(0.0f64, |s, (&v, &m)| s + square(v, mean, m));
                MaskedStats { count, render: (mean, ss), query: None }
            }
            Some(query) => {
                let (mut sr, mut sq) = (0.0f64, 0.0f64);
                for ((&r, &q), &m) in render.iter().zip(query).zip(valid) {
                    sr += pick(r, m);
                    sq += pick(q, m);
                }
                let (mr, mq) = (sr / c, sq / c);
                let (mut ssr, mut ssq) = (0.0f64, 0.0f64);
                for ((&r, &q), &m) in render.iter().zip(query).zip(valid) {
                    ssr += square(r, mr, m);
                    ssq += square(q, mq, m);
                }
                MaskedStats { count, render: (mr, ssr), query: Some((mq, ssq)) }
            }
        }
    }

    /// `(mean, 1 / std)`, or `None` where `zscore_masked` returns the image unchanged.
    fn normaliser(&self, (mean, ss): (f64, f64)) -> Option<(f64, f64)> {
        if self.count == 0 {
            return None;
        }
        let std = (ss / self.count as f64).sqrt();
        if !mean.is_finite() || !std.is_finite() {
            return None;
        }
        Some((mean, if std > 0.0 { 1.0 / std } else { 1.0 }))
    }

    /// The mean of the valid render pixels in single precision (0 without any).
    fn render_mean_f32(&self) -> f32 {
        if self.count > 0 { self.render.0 as f32 } else { 0.0 }
    }

    /// `zscore_masked` of the render with its invalid pixels set to `fill`.
    fn zscore_render(&self, gray: &[f32], valid: &[bool], fill: f32) -> Vec<f32> {
        let filled = gray.iter().zip(valid).map(|(&g, &v)| if v { g } else { fill });
        match self.normaliser(self.render) {
            Some((mean, inv)) => filled.map(|g| ((g as f64 - mean) * inv) as f32).collect(),
            None => filled.collect(),
        }
    }

    /// `zscore_masked` of the query over the render's valid pixels.
    fn zscore_query(&self, gray: &[f32]) -> Vec<f32> {
        match self.query.and_then(|s| self.normaliser(s)) {
            Some((mean, inv)) => gray.iter().map(|&g| ((g as f64 - mean) * inv) as f32).collect(),
            None => gray.to_vec(),
        }
    }
}

/// Pixels whose normals are compared side by side.
const NORMAL_LANES: usize = 8;

/// `S_N` per pixel: the cosine of the query's and the render's normals (`a`, `b`: 3 values a
/// pixel), clamped to [-1, 1], where the render pixel is valid and both vectors are finite
/// and longer than 1e-6 (`ok`); NaN elsewhere. Pixels go `NORMAL_LANES` at a time with the
/// coordinates de-interleaved, so the arithmetic vectorises (each lane's operations are the
/// scalar ones, so the values are the same).
fn normal_agreement(a: &[f32], b: &[f32], valid: &[bool], sn: &mut [f32], ok: &mut [bool]) {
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
