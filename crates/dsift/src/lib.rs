//! Dense SIFT / RootSIFT on a regular grid, matching VLFeat 0.9.21 `vl_phow` as InLoc's
//! DensePV calls it from MATLAB: `vl_phow(single(I), 'sizes', 8, 'step', 4)` then RootSIFT.
//!
//! The pipeline, with every number a field of [`DsiftConfig`] (defaults = InLoc's values):
//!
//! 1. Gaussian smoothing with `sigma = bin_size / magnif` (the MEX `vl_imsmooth`, or the C
//!    API's `vl_imsmooth_f`, see [`DsiftReference`]);
//! 2. gradients split into 8 orientation bins (`vl_dsift_process`);
//! 3. spatial binning into 4 x 4 bins of `bin_size` pixels, with the 'Fast' flat window
//!    (triangular kernels by running sums, each bin reweighted by the mean of a Gaussian
//!    window of `window_size` bins) or the exact Gaussian window;
//! 4. VLFeat's normalisation (L2, clamp at 0.2, L2) and frame contrast (the descriptor mass
//!    VLFeat reports as the frame "norm");
//! 5. `vl_phow`'s uint8 conversion `min(255, 512 x)` and the zeroing of descriptors whose
//!    contrast is below `contrast_threshold`;
//! 6. RootSIFT: `sqrt(x / (sum |x| + eps))`.
//!
//! Steps 1-5 reproduce VLFeat's float arithmetic operation by operation. MATLAB stores images
//! column by column, so under `vl_phow` VLFeat's C code runs on the *transposed* image, which
//! fixes which axis each filter pass runs along and so every rounding; the default
//! ([`DsiftReference::VlPhow`]) therefore transposes the image, runs VLFeat's steps on it
//! (MEX smoothing kernel), and maps frames and bins back as the `vl_dsift` MEX does. Checked
//! bit for bit against fixtures written by `vl_phow` itself under Octave
//! (`tests/phow_golden.rs`, `tools/make_golden_phow.sh`); [`DsiftReference::CApi`] against
//! data written by VLFeat's C API (`tests/golden.rs`, `tools/make_golden.sh`).
//!
//! Descriptors use the image's axes (x right, y down), which are also `vl_phow`'s output
//! layout: index `(biny * 4 + binx) * 8 + orientation`, orientation `t` covering angle
//! `t * 45` degrees of `atan2(gy, gx)`; entry `b` of our descriptor `k` is row `b + 1` of
//! `vl_phow`'s descriptor column for the same frame. The core is single-threaded; callers
//! parallelise across images.

mod descriptor;
mod flat;
mod gauss;
mod gradient;
mod smooth;
mod vlmath;
mod zscore;

pub use descriptor::{block_distances_and_dots, descriptor_distance, descriptor_dot, root_sift};
pub use zscore::zscore_masked;

use serde::{Deserialize, Serialize};

/// Number of orientation bins of a SIFT descriptor (VLFeat's `numBinT`).
pub const NUM_ORIENTATIONS: usize = 8;
/// Number of spatial bins along x and along y (VLFeat's `numBinX`, `numBinY`).
pub const NUM_BINS_XY: usize = 4;
/// Length of one descriptor.
pub const DESCRIPTOR_LEN: usize = NUM_BINS_XY * NUM_BINS_XY * NUM_ORIENTATIONS;

/// Frames per block of a [`BlockedDescriptors`] layout.
pub const BLOCK_LANES: usize = descriptor::LANES;

/// Upper bound on `bin_size` and `step`, so no size arithmetic can overflow.
const MAX_PIXELS_PARAM: usize = 1 << 16;

/// Which VLFeat 0.9.21 computation [`dense_sift`] reproduces bit for bit. The two differ in
/// the smoothing kernel and in the float summation order (which axis each pass runs along),
/// so their uint8 descriptors differ in about 1 to 3% of the entries: almost all by one, and
/// whole descriptors where a contrast near the threshold falls on the other side of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DsiftReference {
    /// `vl_phow` as MATLAB/Octave run it (InLoc's DensePV): the MEX `vl_imsmooth` (Gaussian
    /// of half-width `ceil(4 sigma)`) and the `vl_dsift` MEX, both on MATLAB's column-major
    /// buffer, i.e. VLFeat's C code run on the transposed image, its descriptors transposed
    /// back. Checked against fixtures written by `vl_phow` itself (`tests/phow_golden.rs`).
    #[default]
    VlPhow,
    /// VLFeat's C API on the row-major image: `vl_imsmooth_f` (half-width `ceil(3 sigma)`)
    /// then `vl_dsift_process`, with `vl_phow`'s settings and uint8 conversion. Checked against
    /// data written by a C program linking VLFeat (`tests/golden.rs`).
    CApi,
}

/// Dense SIFT parameters. `Default` gives InLoc's DensePV settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DsiftConfig {
    /// The VLFeat computation reproduced: `vl_phow` as MATLAB calls it (InLoc) or the C API.
    pub reference: DsiftReference,
    /// Spatial bin size in pixels (`vl_phow` 'sizes'; InLoc: 8).
    pub bin_size: usize,
    /// Grid step in pixels (InLoc: 4).
    pub step: usize,
    /// Smoothing sigma is `bin_size / magnif` (`vl_phow` 'Magnif', 6).
    pub magnif: f64,
    /// Smooth the image before computing gradients (`vl_phow` always does).
    pub smoothing: bool,
    /// Gaussian window size in bins (`vl_phow` 'WindowSize', 1.5).
    pub window_size: f64,
    /// Flat-window approximation of the Gaussian spatial weighting (`vl_phow` 'Fast', true).
    pub fast: bool,
    /// Descriptors whose contrast is below this are zeroed (`vl_phow` 'ContrastThreshold',
    /// 0.005; 0 disables). Compared in double precision, as MATLAB does.
    pub contrast_threshold: f64,
    /// `true`: `vl_phow`'s default uint8 descriptors, `trunc(min(255, 512 x))`;
    /// `false`: its 'FloatDescriptors' output `min(255, 512 x)` without truncation.
    pub quantize_u8: bool,
    /// Replace each descriptor by its RootSIFT, `sqrt(x / (sum |x| + root_sift_eps))`.
    pub root_sift: bool,
    /// The L1 regulariser of RootSIFT (InLoc's `relja_rootsift`: 1e-12).
    pub root_sift_eps: f32,
}

impl Default for DsiftConfig {
    fn default() -> Self {
        Self {
            reference: DsiftReference::VlPhow,
            bin_size: 8,
            step: 4,
            magnif: 6.0,
            smoothing: true,
            window_size: 1.5,
            fast: true,
            contrast_threshold: 0.005,
            quantize_u8: true,
            root_sift: true,
            root_sift_eps: 1e-12,
        }
    }
}

impl DsiftConfig {
    /// The configuration VLFeat's `vl_phow(im, 'sizes', 8, 'step', 4)` uses, without RootSIFT.
    pub fn vl_phow() -> Self {
        Self { root_sift: false, ..Self::default() }
    }

    /// [`DsiftConfig::vl_phow`]'s settings computed as VLFeat's C API does
    /// ([`DsiftReference::CApi`]).
    pub fn c_api() -> Self {
        Self { reference: DsiftReference::CApi, ..Self::vl_phow() }
    }

    /// Checks that the parameters describe a computable descriptor.
    pub fn validate(&self) -> Result<(), DsiftError> {
        let bad = |what: &str| Err(DsiftError::InvalidConfig(what.to_string()));
        if self.bin_size == 0 || self.bin_size > MAX_PIXELS_PARAM {
            return bad("bin_size must be in 1..=65536");
        }
        if self.step == 0 || self.step > MAX_PIXELS_PARAM {
            return bad("step must be in 1..=65536");
        }
        if self.smoothing && !(self.magnif.is_finite() && self.magnif > 0.0) {
            return bad("magnif must be finite and positive");
        }
        if !(self.window_size.is_finite() && self.window_size > 0.0) {
            return bad("window_size must be finite and positive");
        }
        if !self.contrast_threshold.is_finite() {
            return bad("contrast_threshold must be finite");
        }
        if !(self.root_sift_eps.is_finite() && self.root_sift_eps >= 0.0) {
            return bad("root_sift_eps must be finite and non-negative");
        }
        Ok(())
    }

    /// Side of the square a descriptor's bins span, in pixels: `3 bin_size + 1` (VLFeat's
    /// frame size); images smaller than this along either axis have no descriptor.
    pub fn frame_size(&self) -> usize {
        self.bin_size * (NUM_BINS_XY - 1) + 1
    }
}

/// Errors of [`try_dense_sift`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DsiftError {
    /// The pixel buffer does not hold `width * height` values.
    #[error("image buffer holds {len} values, expected {width} x {height}")]
    BufferSize {
        /// Buffer length.
        len: usize,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// The image is smaller than one descriptor frame.
    #[error("image {width} x {height} is smaller than one descriptor frame of {frame} x {frame}")]
    TooSmall {
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Frame side, `3 bin_size + 1`.
        frame: usize,
    },
    /// A configuration field is out of range.
    #[error("invalid dense SIFT configuration: {0}")]
    InvalidConfig(String),
}

/// Dense descriptors on a regular grid.
///
/// Descriptor `k = j * num_x + i` (row-major over the grid) is centred on pixel
/// `(x0 + i * step, y0 + j * step)` (0-based). VLFeat's exact centre is `1.5 bin_size` from
/// the frame origin; for an odd `bin_size` that is half a pixel right of / below `(x0, y0)`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DenseDescriptors {
    /// Grid columns.
    pub num_x: usize,
    /// Grid rows.
    pub num_y: usize,
    /// Centre x of the first column, 0-based pixels.
    pub x0: usize,
    /// Centre y of the first row, 0-based pixels.
    pub y0: usize,
    /// Grid step in pixels.
    pub step: usize,
    /// Per-descriptor contrast: the mass VLFeat reports as the frame norm.
    pub contrast: Vec<f32>,
    /// `num_x * num_y` descriptors of [`DESCRIPTOR_LEN`] values each.
    pub descriptors: Vec<f32>,
}

impl DenseDescriptors {
    /// Number of descriptors.
    pub fn len(&self) -> usize {
        self.num_x * self.num_y
    }

    /// True when the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Descriptor `k` (`None` past the end).
    pub fn descriptor(&self, k: usize) -> Option<&[f32]> {
        self.descriptors.get(k * DESCRIPTOR_LEN..(k + 1) * DESCRIPTOR_LEN)
    }

    /// 0-based centre pixel `(x, y)` of descriptor `k`.
    pub fn centre(&self, k: usize) -> (usize, usize) {
        let (i, j) = (k % self.num_x.max(1), k / self.num_x.max(1));
        (self.x0 + i * self.step, self.y0 + j * self.step)
    }

    fn empty(step: usize) -> Self {
        Self { step, ..Self::default() }
    }
}

/// Dense descriptors in the layout the computation produces them in: blocks of
/// [`BLOCK_LANES`] consecutive frames, bin-major inside a block, so that comparing two sets
/// block by block vectorises across frames ([`block_distances_and_dots`]).
///
/// Value `bin` of descriptor `k` is `blocks[(k / BLOCK_LANES) * DESCRIPTOR_LEN * BLOCK_LANES
/// + bin * BLOCK_LANES + k % BLOCK_LANES]`; the lanes of the last block past [`len`](Self::len)
/// are padding with unspecified values. Same grid as [`DenseDescriptors`], same values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BlockedDescriptors {
    /// Grid columns.
    pub num_x: usize,
    /// Grid rows.
    pub num_y: usize,
    /// Centre x of the first column, 0-based pixels.
    pub x0: usize,
    /// Centre y of the first row, 0-based pixels.
    pub y0: usize,
    /// Grid step in pixels.
    pub step: usize,
    /// Per-descriptor contrast: the mass VLFeat reports as the frame norm.
    pub contrast: Vec<f32>,
    /// `len().div_ceil(BLOCK_LANES)` blocks of `DESCRIPTOR_LEN * BLOCK_LANES` values.
    pub blocks: Vec<f32>,
}

impl BlockedDescriptors {
    /// Number of descriptors.
    pub fn len(&self) -> usize {
        self.num_x * self.num_y
    }

    /// True when the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of blocks.
    pub fn num_blocks(&self) -> usize {
        self.len().div_ceil(BLOCK_LANES)
    }

    /// Block `b`: descriptors `b * BLOCK_LANES ..`, `block[bin * BLOCK_LANES + lane]`
    /// (`None` past the end).
    pub fn block(&self, b: usize) -> Option<&[f32]> {
        const B: usize = DESCRIPTOR_LEN * BLOCK_LANES;
        self.blocks.get(b * B..(b + 1) * B)
    }

    /// 0-based centre pixel `(x, y)` of descriptor `k`.
    pub fn centre(&self, k: usize) -> (usize, usize) {
        let (i, j) = (k % self.num_x.max(1), k / self.num_x.max(1));
        (self.x0 + i * self.step, self.y0 + j * self.step)
    }

    /// The same descriptors one after the other.
    pub fn to_dense(&self) -> DenseDescriptors {
        let n = self.len();
        let mut descriptors = Vec::with_capacity(n * DESCRIPTOR_LEN);
        let mut one_by_one = [0.0f32; DESCRIPTOR_LEN * BLOCK_LANES];
        for (b, blk) in self.blocks.chunks_exact(DESCRIPTOR_LEN * BLOCK_LANES).enumerate() {
            descriptor::transpose_block(blk, &mut one_by_one);
            let lanes = BLOCK_LANES.min(n - b * BLOCK_LANES);
            descriptors.extend_from_slice(&one_by_one[..lanes * DESCRIPTOR_LEN]);
        }
        DenseDescriptors {
            num_x: self.num_x,
            num_y: self.num_y,
            x0: self.x0,
            y0: self.y0,
            step: self.step,
            contrast: self.contrast.clone(),
            descriptors,
        }
    }
}

/// Offset of spatial bin `bin_index` from the descriptor centre, in bins:
/// VLFeat's `binIndex - 0.5 (numBins - 1)` in single precision.
pub(crate) fn bin_offset(bin_index: usize) -> f32 {
    bin_index as f32 - 0.5f32 * (NUM_BINS_XY - 1) as f32
}

/// Number of frames along an axis of `len` pixels (VLFeat, bounds = whole image).
fn frames_along(len: usize, cfg: &DsiftConfig) -> usize {
    let span = cfg.bin_size * (NUM_BINS_XY - 1);
    if len == 0 || len - 1 < span { 0 } else { (len - 1 - span) / cfg.step + 1 }
}

/// Dense SIFT of a grayscale `width x height` row-major image, as configured by `cfg`.
///
/// Never panics: for an image smaller than one descriptor frame ([`DsiftConfig::frame_size`]),
/// a buffer whose length is not `width * height`, or an invalid `cfg`, the result is empty
/// (`num_x = num_y = 0`); [`try_dense_sift`] says which.
pub fn dense_sift(img: &[f32], width: usize, height: usize, cfg: &DsiftConfig) -> DenseDescriptors {
    try_dense_sift(img, width, height, cfg).unwrap_or_else(|_| DenseDescriptors::empty(cfg.step))
}

/// Like [`dense_sift`], but reports why no descriptor can be computed.
pub fn try_dense_sift(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
) -> Result<DenseDescriptors, DsiftError> {
    let (num_x, num_y) = check_input(img, width, height, cfg)?;
    Ok(compute_dispatch(img, width, height, cfg, num_x, num_y, false, true).into_dense())
}

/// Like [`try_dense_sift`], in the [`BlockedDescriptors`] layout (the same values, without the
/// final rearrangement).
pub fn try_dense_sift_blocked(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
) -> Result<BlockedDescriptors, DsiftError> {
    let (num_x, num_y) = check_input(img, width, height, cfg)?;
    Ok(compute_dispatch(img, width, height, cfg, num_x, num_y, true, true).into_blocked())
}

/// Validates the input and returns the grid size.
fn check_input(img: &[f32], width: usize, height: usize, cfg: &DsiftConfig) -> Result<(usize, usize), DsiftError> {
    cfg.validate()?;
    if width.checked_mul(height) != Some(img.len()) {
        return Err(DsiftError::BufferSize { len: img.len(), width, height });
    }
    let (num_x, num_y) = (frames_along(width, cfg), frames_along(height, cfg));
    if num_x == 0 || num_y == 0 {
        return Err(DsiftError::TooSmall { width, height, frame: cfg.frame_size() });
    }
    Ok((num_x, num_y))
}

/// Runs [`compute`] with the widest SIMD the CPU has (the arithmetic, hence the result, is
/// the same: every operation is an IEEE single-precision operation done lane by lane).
#[allow(clippy::too_many_arguments)]
fn compute_dispatch(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    blocked: bool,
    allow_simd: bool,
) -> Computed {
    #[cfg(target_arch = "x86_64")]
    if allow_simd && std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { compute_avx2(img, width, height, cfg, num_x, num_y, blocked) };
    }
    let _ = allow_simd;
    compute(img, width, height, cfg, num_x, num_y, blocked)
}

/// Descriptors as [`compute`] produces them, in the requested layout.
struct Computed {
    num_x: usize,
    num_y: usize,
    x0: usize,
    y0: usize,
    step: usize,
    contrast: Vec<f32>,
    values: Vec<f32>,
}

impl Computed {
    fn into_dense(self) -> DenseDescriptors {
        let Computed { num_x, num_y, x0, y0, step, contrast, values } = self;
        DenseDescriptors { num_x, num_y, x0, y0, step, contrast, descriptors: values }
    }

    fn into_blocked(self) -> BlockedDescriptors {
        let Computed { num_x, num_y, x0, y0, step, contrast, values } = self;
        BlockedDescriptors { num_x, num_y, x0, y0, step, contrast, blocks: values }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn compute_avx2(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    blocked: bool,
) -> Computed {
    compute(img, width, height, cfg, num_x, num_y, blocked)
}

/// The whole pipeline on validated input (at least one frame each way).
#[inline(always)]
fn compute(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    blocked: bool,
) -> Computed {
    let binned = Binned::new(img, width, height, cfg, num_x, num_y);
    let (contrast, values) =
        descriptor::finish(num_x * num_y, cfg, blocked, |f0, lanes, blk| binned.fill(f0, lanes, blk));
    let g = binned.grid;
    Computed { num_x, num_y, x0: g.x0, y0: g.y0, step: g.step, contrast, values }
}

/// Steps 1-3 of one image (smoothing, oriented gradients, spatial binning): what the
/// descriptor blocks are cut from.
struct Binned {
    grid: DescriptorGrid,
    bin_size: usize,
    /// VLFeat worked on the transposed image ([`DsiftReference::VlPhow`]): its bins are
    /// ordered with image x before image y, and its frames with y fastest.
    transposed: bool,
    kind: BinnedKind,
}

enum BinnedKind {
    /// Flat window: the filtered orientation planes at the sampled rows and columns (image
    /// rows and columns, whichever image VLFeat worked on; the planes are in VLFeat's
    /// orientation order).
    Flat { sampled: flat::Sampled, row_of: Vec<usize>, col_of: Vec<usize>, weights: [f32; 16] },
    /// Gaussian window: the raw descriptors, one after the other, in VLFeat's frame and bin
    /// order.
    Gauss { raw: Vec<f32> },
}

impl Binned {
    #[inline(always)]
    fn new(img: &[f32], width: usize, height: usize, cfg: &DsiftConfig, num_x: usize, num_y: usize) -> Binned {
        // VLFeat's C code sees a `vw x vh` row-major buffer: the image itself (C API) or, for
        // vl_phow, MATLAB's column-major array, which is the transposed image.
        let transposed = cfg.reference == DsiftReference::VlPhow;
        let transposed_img;
        let (src, vw, vh, vnum_x, vnum_y) = if transposed {
            transposed_img = transpose(img, width, height);
            (&transposed_img[..], height, width, num_y, num_x)
        } else {
            (img, width, height, num_x, num_y)
        };
        let sigma = cfg.bin_size as f64 / cfg.magnif;
        let taps = match cfg.reference {
            DsiftReference::VlPhow if sigma < smooth::MEX_MIN_SIGMA => None,
            DsiftReference::VlPhow => Some(smooth::mex_taps(sigma)),
            DsiftReference::CApi => Some(smooth::c_api_taps(sigma)),
        };
        let smoothed;
        let image = match taps {
            Some(taps) if cfg.smoothing => {
                smoothed = smooth::smooth(src, vw, vh, &taps);
                &smoothed[..]
            }
            _ => src,
        };
        let grads = gradient::oriented_gradients(image, vw, vh);
        let bs = cfg.bin_size;
        let step = cfg.step;
        let kind = if cfg.fast {
            let rows = sample_positions(vnum_y, cfg);
            let cols = sample_positions(vnum_x, cfg);
            // Written in the image's rows and columns, so neighbouring frames of a grid row
            // read neighbouring values.
            let sampled = flat::flat_binning(&grads, vw, vh, bs, &rows, &cols, transposed);
            let row_of = index_of(&sample_positions(num_y, cfg), height);
            let col_of = index_of(&sample_positions(num_x, cfg), width);
            let weights = descriptor::flat_window_weights(bs, cfg.window_size);
            BinnedKind::Flat { sampled, row_of, col_of, weights }
        } else {
            let raw = gauss::gaussian_binning(&grads, vw, vh, bs, step, vnum_x, vnum_y, cfg.window_size);
            BinnedKind::Gauss { raw }
        };
        let c = bs * (NUM_BINS_XY - 1) / 2;
        Binned { grid: DescriptorGrid { num_x, num_y, x0: c, y0: c, step }, bin_size: bs, transposed, kind }
    }

    /// Writes the raw values of frames `f0 .. f0 + lanes` (our row-major frame order) as
    /// `blk[bin * LANES + lane]`, `bin` in our order `(biny * 4 + binx) * 8 + t`. For the
    /// transposed image VLFeat's bin of ours is [`descriptor::TRANSPOSED_BIN_TARGETS`]: its
    /// spatial bins swapped (which only picks the window weight) and its orientation plane
    /// `(2 - t) mod 8`.
    #[inline(always)]
    fn fill(&self, f0: usize, lanes: usize, blk: &mut [f32]) {
        const L: usize = descriptor::LANES;
        const NT: usize = NUM_ORIENTATIONS;
        let (num_x, num_y, step, bs) = (self.grid.num_x, self.grid.num_y, self.grid.step, self.bin_size);
        let transposed = self.transposed;
        // VLFeat's spatial bin and orientation plane for ours.
        let vl_bin =
            |biny: usize, binx: usize| if transposed { binx * NUM_BINS_XY + biny } else { biny * NUM_BINS_XY + binx };
        let vl_plane = |t: usize| if transposed { (NT / 4 + NT - t) % NT } else { t };
        match &self.kind {
            BinnedKind::Flat { sampled, row_of, col_of, weights } => {
                let (nr, nc) = (sampled.n_rows, sampled.n_cols);
                let values = &sampled.values;
                let (i0, j0) = (f0 % num_x, f0 / num_x);
                // Common case: the block's frames are consecutive along one grid row and
                // sample consecutive columns, so each (bin, orientation) row of the block is
                // one slice.
                let contiguous = lanes == L
                    && i0 + L <= num_x
                    && (0..NUM_BINS_XY).all(|bx| {
                        let c0 = col_of[i0 * step + bx * bs];
                        (0..L).all(|l| col_of[(i0 + l) * step + bx * bs] == c0 + l)
                    });
                for biny in 0..NUM_BINS_XY {
                    for binx in 0..NUM_BINS_XY {
                        let sb = biny * NUM_BINS_XY + binx;
                        let w = weights[vl_bin(biny, binx)];
                        if contiguous {
                            let ri = row_of[j0 * step + biny * bs];
                            let ci = col_of[i0 * step + binx * bs];
                            for t in 0..NUM_ORIENTATIONS {
                                let src = &values[(vl_plane(t) * nr + ri) * nc + ci..][..L];
                                let dst = &mut blk[(sb * NUM_ORIENTATIONS + t) * L..][..L];
                                for (d, &v) in dst.iter_mut().zip(src) {
                                    *d = w * v;
                                }
                            }
                        } else {
                            for l in 0..lanes {
                                let (i, j) = ((f0 + l) % num_x, (f0 + l) / num_x);
                                let ri = row_of[j * step + biny * bs];
                                let ci = col_of[i * step + binx * bs];
                                for t in 0..NUM_ORIENTATIONS {
                                    blk[(sb * NUM_ORIENTATIONS + t) * L + l] =
                                        w * values[(vl_plane(t) * nr + ri) * nc + ci];
                                }
                            }
                        }
                    }
                }
            }
            BinnedKind::Gauss { raw } => {
                for l in 0..lanes {
                    let (i, j) = ((f0 + l) % num_x, (f0 + l) / num_x);
                    let k = if transposed { i * num_y + j } else { j * num_x + i };
                    let src = &raw[k * DESCRIPTOR_LEN..(k + 1) * DESCRIPTOR_LEN];
                    if transposed {
                        for (b, &v) in src.iter().enumerate() {
                            blk[descriptor::TRANSPOSED_BIN_TARGETS[b] as usize * L + l] = v;
                        }
                    } else {
                        for (b, &v) in src.iter().enumerate() {
                            blk[b * L + l] = v;
                        }
                    }
                }
            }
        }
    }
}

/// The descriptor grid of an image: where descriptor `k` is centred (as in
/// [`DenseDescriptors`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DescriptorGrid {
    /// Grid columns.
    pub num_x: usize,
    /// Grid rows.
    pub num_y: usize,
    /// Centre x of the first column, 0-based pixels.
    pub x0: usize,
    /// Centre y of the first row, 0-based pixels.
    pub y0: usize,
    /// Grid step in pixels.
    pub step: usize,
}

impl DescriptorGrid {
    /// Number of descriptors.
    pub fn len(&self) -> usize {
        self.num_x * self.num_y
    }

    /// True when the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of [`BLOCK_LANES`]-frame blocks.
    pub fn num_blocks(&self) -> usize {
        self.len().div_ceil(BLOCK_LANES)
    }

    /// 0-based centre pixel `(x, y)` of descriptor `k`.
    pub fn centre(&self, k: usize) -> (usize, usize) {
        let (i, j) = (k % self.num_x.max(1), k / self.num_x.max(1));
        (self.x0 + i * self.step, self.y0 + j * self.step)
    }
}

/// Dense SIFT of two images of the same size at once, without storing the descriptors: each
/// block of [`BLOCK_LANES`] frames of both images is handed to `visit(block, a, b)` (the
/// [`BlockedDescriptors`] block layout, the same values as [`try_dense_sift_blocked`]; padding
/// lanes of the last block unspecified), blocks in increasing order. For comparing two images
/// descriptor by descriptor without writing and re-reading two descriptor sets.
pub fn try_dense_sift_pair_blocks(
    a: &[f32],
    b: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    visit: impl FnMut(usize, &[f32], &[f32]),
) -> Result<DescriptorGrid, DsiftError> {
    let (num_x, num_y) = check_input(a, width, height, cfg)?;
    check_input(b, width, height, cfg)?;
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return Ok(unsafe { pair_blocks_avx2(a, b, width, height, cfg, num_x, num_y, visit) });
    }
    Ok(pair_blocks(a, b, width, height, cfg, num_x, num_y, visit))
}

/// Like [`try_dense_sift_pair_blocks`] for one image: each block goes to `visit(block, values)`.
pub fn try_dense_sift_blocks(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    mut visit: impl FnMut(usize, &[f32]),
) -> Result<DescriptorGrid, DsiftError> {
    let (num_x, num_y) = check_input(img, width, height, cfg)?;
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return Ok(unsafe { blocks_avx2(img, width, height, cfg, num_x, num_y, &mut visit) });
    }
    Ok(blocks(img, width, height, cfg, num_x, num_y, &mut visit))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_blocks_avx2(
    a: &[f32],
    b: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    visit: impl FnMut(usize, &[f32], &[f32]),
) -> DescriptorGrid {
    pair_blocks(a, b, width, height, cfg, num_x, num_y, visit)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_blocks(
    a: &[f32],
    b: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    mut visit: impl FnMut(usize, &[f32], &[f32]),
) -> DescriptorGrid {
    let ba = Binned::new(a, width, height, cfg, num_x, num_y);
    let bb = Binned::new(b, width, height, cfg, num_x, num_y);
    let (mut xa, mut xb) = (descriptor::Block::new(), descriptor::Block::new());
    let n = num_x * num_y;
    for (blk, f0) in (0..n).step_by(BLOCK_LANES).enumerate() {
        let lanes = BLOCK_LANES.min(n - f0);
        xa.compute(f0, lanes, cfg, &mut |f0, lanes, v| ba.fill(f0, lanes, v));
        xb.compute(f0, lanes, cfg, &mut |f0, lanes, v| bb.fill(f0, lanes, v));
        visit(blk, &xa.values, &xb.values);
    }
    ba.grid
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn blocks_avx2(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    visit: &mut impl FnMut(usize, &[f32]),
) -> DescriptorGrid {
    blocks(img, width, height, cfg, num_x, num_y, visit)
}

#[inline(always)]
fn blocks(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
    num_x: usize,
    num_y: usize,
    visit: &mut impl FnMut(usize, &[f32]),
) -> DescriptorGrid {
    let binned = Binned::new(img, width, height, cfg, num_x, num_y);
    let mut x = descriptor::Block::new();
    let n = num_x * num_y;
    for (blk, f0) in (0..n).step_by(BLOCK_LANES).enumerate() {
        let lanes = BLOCK_LANES.min(n - f0);
        x.compute(f0, lanes, cfg, &mut |f0, lanes, v| binned.fill(f0, lanes, v));
        visit(blk, &x.values);
    }
    binned.grid
}

/// Test hook: [`try_dense_sift`] restricted to the baseline instruction set, so tests can
/// check that the SIMD dispatch does not change a single bit.
#[doc(hidden)]
pub fn try_dense_sift_baseline(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
) -> Result<DenseDescriptors, DsiftError> {
    let (num_x, num_y) = check_input(img, width, height, cfg)?;
    Ok(compute_dispatch(img, width, height, cfg, num_x, num_y, false, false).into_dense())
}

/// Test hook: [`try_dense_sift_blocked`] restricted to the baseline instruction set.
#[doc(hidden)]
pub fn try_dense_sift_blocked_baseline(
    img: &[f32],
    width: usize,
    height: usize,
    cfg: &DsiftConfig,
) -> Result<BlockedDescriptors, DsiftError> {
    let (num_x, num_y) = check_input(img, width, height, cfg)?;
    Ok(compute_dispatch(img, width, height, cfg, num_x, num_y, true, false).into_blocked())
}

/// Sorted, unique pixel positions where some frame samples a spatial bin along an axis.
fn sample_positions(num_frames: usize, cfg: &DsiftConfig) -> Vec<usize> {
    let mut v: Vec<usize> =
        (0..num_frames).flat_map(|f| (0..NUM_BINS_XY).map(move |b| f * cfg.step + b * cfg.bin_size)).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The `height x width` row-major transpose of the `width x height` row-major image `img`.
#[inline(always)]
fn transpose(img: &[f32], width: usize, height: usize) -> Vec<f32> {
    // 8 x 8 tiles through a local array (register shuffles), then the ragged edges.
    const T: usize = 8;
    let mut out = vec![0.0f32; width * height];
    let (w8, h8) = (width / T * T, height / T * T);
    for y0 in (0..h8).step_by(T) {
        for x0 in (0..w8).step_by(T) {
            let mut tile = [[0.0f32; T]; T];
            for (r, row) in img[y0 * width..].chunks_exact(width).take(T).enumerate() {
                for (c, &v) in row[x0..x0 + T].iter().enumerate() {
                    tile[c][r] = v;
                }
            }
            for (c, col) in tile.iter().enumerate() {
                out[(x0 + c) * height + y0..][..T].copy_from_slice(col);
            }
        }
    }
    for y in 0..height {
        let from = if y < h8 { w8 } else { 0 };
        for x in from..width {
            out[x * height + y] = img[y * width + x];
        }
    }
    out
}

pub(crate) fn index_of(positions: &[usize], len: usize) -> Vec<usize> {
    let mut idx = vec![usize::MAX; len];
    for (i, &p) in positions.iter().enumerate() {
        idx[p] = i;
    }
    idx
}
