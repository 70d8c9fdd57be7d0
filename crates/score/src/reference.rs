//! The straightforward implementation the optimised [`score_candidate`](crate::score_candidate)
//! must agree with bit for bit: one descriptor, one pixel at a time, the descriptors in the
//! dense layout, full sorts-free medians of every list. Test-only.

use crate::*;
use rp_dsift::{DenseDescriptors, descriptor_distance};

/// MATLAB's median by sorting: the middle value, or the mean of the two middle values.
fn sorted_median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() || v.iter().any(|x| x.is_nan()) {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 { v[m] } else { (v[m - 1] + v[m]) / 2.0 })
}

/// InLoc's `image_normalization`, written out plainly: mean over the mask, centred, outside
/// pixels 0, divided by the N − 1 standard deviation of the mask's centred pixels.
fn normalise_plainly(img: &[f32], mask: &[bool]) -> Option<Vec<f32>> {
    let inside: Vec<f64> = img.iter().zip(mask).filter(|(_, m)| **m).map(|(v, _)| *v as f64).collect();
    if inside.len() < 2 {
        return None;
    }
    let mut sum = 0.0;
    for v in &inside {
        sum += v;
    }
    let mean = sum / inside.len() as f64;
    let mut ss = 0.0;
    for v in &inside {
        ss += (v - mean) * (v - mean);
    }
    let std = (ss / (inside.len() - 1) as f64).sqrt();
    if !(mean.is_finite() && std.is_finite() && std > 0.0) {
        return None;
    }
    Some(img.iter().zip(mask).map(|(&v, &m)| if m { ((v as f64 - mean) / std) as f32 } else { 0.0 }).collect())
}

/// Descriptors of the query computed once, in the dense layout (`None`: a constant photo).
pub fn query_descriptors_once_reference(
    q: &QueryView<'_>,
    dsift: &DsiftConfig,
) -> Result<Option<DenseDescriptors>, ScoreError> {
    let all = vec![true; q.width * q.height];
    let Some(z) = normalise_plainly(q.gray, &all) else { return Ok(None) };
    Ok(Some(rp_dsift::try_dense_sift(&z, q.width, q.height, dsift)?))
}

/// Scores one render against its query with every method.
pub fn score_candidate_reference(
    q: &QueryView<'_>,
    r: &RenderView<'_>,
    query_once: Option<&DenseDescriptors>,
    dsift: &DsiftConfig,
    cfg: &ScoreConfig,
    table: &SuperclassTable,
    psc_level: PscLevel,
) -> Result<(Vec<Score>, Option<SimilarityMaps>), ScoreError> {
    let (w, h) = (q.width, q.height);
    let n = w * h;
    check_inputs(q, r)?;

    // Appearance: both images normalised with the render's mask, dense RootSIFT on both; an
    // undefined normalisation leaves no frame to compare.
    let query_once = if cfg.query_descriptors == QueryDescriptors::PerQuery { query_once } else { None };
    let rz = normalise_plainly(r.gray, r.valid);
    let qz = if query_once.is_some() { None } else { normalise_plainly(q.gray, r.valid) };
    let appearance = rz.is_some() && (query_once.is_some() || qz.is_some());
    let zeros = vec![0.0f32; n];
    let rd = rp_dsift::try_dense_sift(rz.as_deref().unwrap_or(&zeros), w, h, dsift)?;
    let qd_own;
    let qd = match query_once {
        Some(d) => d,
        None => {
            qd_own = rp_dsift::try_dense_sift(qz.as_deref().unwrap_or(&zeros), w, h, dsift)?;
            &qd_own
        }
    };

    let normal_sim = |x: usize, y: usize| -> Option<f32> {
        let qn = q.normals?;
        let i = (y * w + x) * 3;
        if !r.valid[y * w + x] {
            return None;
        }
        let a = &qn.data[i..i + 3];
        let b = &r.normals.data[i..i + 3];
        let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        if !(na.is_finite() && nb.is_finite()) || na < 1e-6 || nb < 1e-6 {
            return None;
        }
        Some(((a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb)).clamp(-1.0, 1.0))
    };
    let keep = |x: usize, y: usize| q.keep.is_none_or(|k| k[y * w + x]);

    // Descriptor grid: a descriptor counts only if its centre pixel is valid in the render.
    let (gx, gy) = (rd.num_x, rd.num_y);
    let mut sd = vec![f32::NAN; gx * gy];
    let mut cosine = vec![0.0f32; gx * gy];
    let mut pv = Vec::with_capacity(gx * gy);
    let mut pv_s = Vec::new();
    let mut pnv = Vec::with_capacity(gx * gy);
    let mut pnv_s = Vec::new();
    for k in 0..if appearance { rd.len() } else { 0 } {
        let (cx, cy) = rd.centre(k);
        if cx >= w || cy >= h || !r.valid[cy * w + cx] {
            continue;
        }
        let (Some(a), Some(b)) = (qd.descriptor(k), rd.descriptor(k)) else { continue };
        let d = (descriptor_distance(a, b) as f64).max(cfg.min_descriptor_distance);
        let s = 1.0 / d;
        sd[k] = s as f32;
        cosine[k] = a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
        let wgt = normal_sim(cx, cy).map_or(cfg.pnv_weight_without_normals, |sn| (1.0 + (sn.max(0.0)) as f64) / 2.0);
        pv.push(d);
        pnv.push(wgt * s);
        if keep(cx, cy) {
            pv_s.push(d);
            pnv_s.push(wgt * s);
        }
    }
    let total_desc = rd.len().max(1) as f64;

    // Normals per pixel.
    let mut sn_map = vec![f32::NAN; n];
    let mut nv = Vec::new();
    let mut nv_s = Vec::new();
    if q.normals.is_some() {
        for y in 0..h {
            for x in 0..w {
                if let Some(sn) = normal_sim(x, y) {
                    sn_map[y * w + x] = sn;
                    nv.push(sn as f64);
                    if keep(x, y) {
                        nv_s.push(sn as f64);
                    }
                }
            }
        }
    }

    // PSC: labelled points projected into the query whose label agrees with the query's.
    let psc = q.labels.map(|ql| {
        let mut labelled = 0usize;
        let mut agree = 0usize;
        for i in 0..n {
            let rl = r.labels.data[i];
            if !r.valid[i] || rl == 0 || ql.data[i] == 0 {
                continue;
            }
            labelled += 1;
            if labels_agree(rl, ql.data[i], table, psc_level) {
                agree += 1;
            }
        }
        (agree, labelled)
    });

    let min = cfg.min_valid.max(1);
    let inv_median = |v: &mut Vec<f64>| if v.len() >= min { sorted_median(v).map(|m| 1.0 / m) } else { None };
    let med = |v: &mut Vec<f64>| if v.len() >= min { sorted_median(v) } else { None };
    let frac_px = |c: usize| c as f64 / n.max(1) as f64;
    // The tie-break: the mean of the sorted better half, summed from the smallest value up.
    let tb = cfg.tie_break == TieBreak::BetterHalfMean;
    let half_mean = |v: &[f64], larger: bool| -> Option<f64> {
        if !tb || v.len() < min || v.iter().any(|x| x.is_nan()) {
            return None;
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let k = s.len().div_ceil(2);
        let half = if larger { &s[s.len() - k..] } else { &s[..k] };
        Some(half.iter().sum::<f64>() / k as f64)
    };
    let tie = [
        half_mean(&pv, false).map(|m| 1.0 / m),
        half_mean(&pv_s, false).map(|m| 1.0 / m),
        half_mean(&nv, true),
        half_mean(&nv_s, true),
        half_mean(&pnv, true),
        half_mean(&pnv_s, true),
    ];
    let mut scores = vec![
        Score {
            method: Method::DensePV,
            valid_fraction: pv.len() as f64 / total_desc,
            value: inv_median(&mut pv),
            tie_break: tie[0],
        },
        Score {
            method: Method::DensePVS,
            valid_fraction: pv_s.len() as f64 / total_desc,
            value: inv_median(&mut pv_s),
            tie_break: tie[1],
        },
        Score { method: Method::DenseNV, valid_fraction: frac_px(nv.len()), value: med(&mut nv), tie_break: tie[2] },
        Score {
            method: Method::DenseNVS,
            valid_fraction: frac_px(nv_s.len()),
            value: med(&mut nv_s),
            tie_break: tie[3],
        },
        Score {
            method: Method::DensePNV,
            valid_fraction: pnv.len() as f64 / total_desc,
            value: med(&mut pnv),
            tie_break: tie[4],
        },
        Score {
            method: Method::DensePNVS,
            valid_fraction: pnv_s.len() as f64 / total_desc,
            value: med(&mut pnv_s),
            tie_break: tie[5],
        },
    ];
    // Without predicted normals the normal methods (DensePNV too) have nothing to compare;
    // without a semantic mask the +S variants.
    for s in scores.iter_mut() {
        let normal = matches!(s.method, Method::DenseNV | Method::DenseNVS | Method::DensePNV | Method::DensePNVS);
        if (normal && q.normals.is_none()) || (s.method.semantic() && q.keep.is_none()) {
            s.value = None;
            s.tie_break = None;
        }
    }
    let (psc_value, psc_frac) = match psc {
        Some((agree, labelled)) if labelled >= min => (Some(agree as f64 / labelled as f64), frac_px(labelled)),
        Some((_, labelled)) => (None, frac_px(labelled)),
        None => (None, 0.0),
    };
    scores.push(Score { method: Method::PSC, value: psc_value, valid_fraction: psc_frac, tie_break: None });

    let maps = cfg.keep_maps.then_some(SimilarityMaps {
        descriptor: Grid { width: gx, height: gy, channels: 1, data: sd },
        cosine: Grid { width: gx, height: gy, channels: 1, data: cosine },
        normal: Grid { width: w, height: h, channels: 1, data: sn_map },
        grid: rp_dsift::DescriptorGrid { num_x: rd.num_x, num_y: rd.num_y, x0: rd.x0, y0: rd.y0, step: rd.step },
    });
    Ok((scores, maps))
}
