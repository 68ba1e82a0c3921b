//! The paper's input key-point patterns (Table "input key point patterns"), as the official
//! `init_mask` in `core/models/ff-raft/FF_RAFT_Core/ff_raft.py` builds them from a batch of
//! frames (`[B, 3, H, W]`, 0..255) and point masks (`[B, 1, H, W]`, 0/255):
//!
//! | `MASK_MODAL` | mask of frame 1                                                    | mask of frame 2 |
//! |--------------|--------------------------------------------------------------------|-----------------|
//! | `point`      | the point mask, repeated to `MASK_CHANNEL` channels                | all 255         |
//! | `neighborE`  | 255 where `conv2d(mask/255, ellipse(d), padding=d/2) > 0`, repeated | all 255         |
//! | `neighborG`  | `g = conv2d(mask, gauss(31, σ=5), padding=15)`, `255 g / max(g)`, repeated | all 255 |
//! | `context`    | frame 1 where the ellipse dilation is set, 0 elsewhere (3 channels) | frame 2         |
//! | `frame`      | frame 1                                                            | frame 2         |
//!
//! The ellipse is `cv.getStructuringElement(MORPH_ELLIPSE, (d, d))` with `d = MASK_DILATE = 31`;
//! the Gaussian is the official `get_kernel(31, 5)`: `linspace(-3σ, 3σ, size)` in both axes,
//! `exp(-(x² + y²) / 2σ²)` normalised to sum 1. `max(g)` is taken over the whole batch, as in the
//! official code; where the batch has no point at all the official code divides by zero (NaN) and
//! this one returns zeros. Both masks are then normalised to `[-1, 1]` like the frames
//! ([`normalize`]: `2 x / 255 - 1`).

use ndarray::{s, Array2, Array4, Axis};

/// `cfg.TRAIN.MASK_MODAL`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MaskModal {
    /// Binary key-point mask.
    Point,
    /// Binary ellipse dilation of the points.
    #[value(name = "neighbor-e")]
    NeighborE,
    /// Gaussian splat of the points, scaled to 255.
    #[value(name = "neighbor-g")]
    NeighborG,
    /// Frame pixels inside the dilation.
    Context,
    /// The frame itself.
    Frame,
}

/// The pattern's configuration (`cfg.TRAIN.*`), defaults as the official configs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatternParams {
    /// `MASK_MODAL`.
    pub modal: MaskModal,
    /// `MASK_CHANNEL`: 1 or 3 (ignored by `context` and `frame`, which are 3-channel).
    pub mask_channel: usize,
    /// `MASK_DILATE`: ellipse diameter.
    pub mask_dilate: usize,
    /// `KERNEL_SIZE` of the Gaussian.
    pub kernel_size: usize,
    /// `KERNEL_SIGMA` of the Gaussian.
    pub kernel_sigma: f64,
}

impl Default for PatternParams {
    /// The main experiments: `point`, 3 channels, dilation 31, Gaussian 31 / 5.
    fn default() -> Self {
        PatternParams {
            modal: MaskModal::Point,
            mask_channel: 3,
            mask_dilate: 31,
            kernel_size: 31,
            kernel_sigma: 5.0,
        }
    }
}

/// Inputs `init_mask` cannot take.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PatternError {
    /// Frames must be `[B, 3, H, W]` and masks `[B, 1, H, W]` with the same `B, H, W`.
    #[error("init_mask: frames {frames:?} and masks {masks:?} must be [B,3,H,W] and [B,1,H,W]")]
    Shapes {
        frames: Vec<usize>,
        masks: Vec<usize>,
    },
    /// `MASK_CHANNEL` must be 1 or 3.
    #[error("init_mask: MASK_CHANNEL must be 1 or 3, not {0}")]
    Channels(usize),
    /// Kernel sizes must be odd and positive (the official `padding = size // 2`).
    #[error("init_mask: kernel size {0} must be odd")]
    KernelSize(usize),
}

/// `cv.getStructuringElement(cv.MORPH_ELLIPSE, (d, d))` as 0/1: row `i` is set on
/// `|j - c| <= cvRound(c sqrt(1 - (i - r)² / r²))` with `r = c = d / 2`.
pub fn ellipse_kernel(d: usize) -> Array2<f32> {
    let r = (d / 2) as i64;
    let mut k = Array2::zeros((d, d));
    for i in 0..d as i64 {
        let dy = i - r;
        let dx = if r == 0 {
            0
        } else {
            let v = r as f64 * (((r * r - dy * dy) as f64) / (r * r) as f64).sqrt();
            v.round_ties_even() as i64
        };
        let (j1, j2) = ((r - dx).max(0), (r + dx + 1).min(d as i64));
        for j in j1..j2 {
            k[[i as usize, j as usize]] = 1.0;
        }
    }
    k
}

/// The official `get_kernel(kernel_size, sigma)`: a normalised Gaussian sampled on
/// `linspace(-3σ, 3σ, kernel_size)` (unit spacing only when `kernel_size = 6σ + 1`).
pub fn gaussian_kernel(size: usize, sigma: f64) -> Array2<f32> {
    let step = if size > 1 {
        6.0 * sigma / (size - 1) as f64
    } else {
        0.0
    };
    let t = |i: usize| {
        if size > 1 && i == size - 1 {
            3.0 * sigma
        } else {
            -3.0 * sigma + i as f64 * step
        }
    };
    let g = Array2::from_shape_fn((size, size), |(i, j)| {
        let (y, x) = (t(i), t(j));
        (-(x * x + y * y) / (2.0 * sigma * sigma)).exp()
            / (2.0 * std::f64::consts::PI * sigma * sigma)
    });
    let z = g.sum();
    g.mapv(|v| (v / z) as f32)
}

/// `F.conv2d(m, kernel, padding=k/2)` of one `[H, W]` plane (cross-correlation, zero padding),
/// computed by stamping the kernel at every non-zero pixel.
fn correlate_same(m: &Array2<f32>, kernel: &Array2<f32>) -> Array2<f32> {
    let (h, w) = m.dim();
    let (kh, kw) = kernel.dim();
    let (ry, rx) = ((kh / 2) as isize, (kw / 2) as isize);
    let mut out = Array2::zeros((h, w));
    for ((py, px), &v) in m.indexed_iter().filter(|(_, &v)| v != 0.0) {
        for ((i, j), &k) in kernel.indexed_iter() {
            // out[y, x] += k[i, j] * m[y + i - ry, x + j - rx]  =>  y = py - i + ry.
            let y = py as isize - i as isize + ry;
            let x = px as isize - j as isize + rx;
            if y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w {
                out[[y as usize, x as usize]] += k * v;
            }
        }
    }
    out
}

/// Repeats a `[B, 1, H, W]` array to `c` channels.
fn repeat_channels(m: Array4<f32>, c: usize) -> Array4<f32> {
    if c == 1 {
        return m;
    }
    let views: Vec<_> = (0..c).map(|_| m.view()).collect();
    ndarray::concatenate(Axis(1), &views).expect("equal shapes")
}

/// `init_mask(image1, image2, mask1, mask2, cfg)`: the masks fed to the condition encoder, in
/// 0..255 (apply [`normalize`] next). `mask2` (the reference frame's point mask) is unused by
/// every pattern, as in the official code, and is not taken.
pub fn init_mask(
    image1: &Array4<f32>,
    image2: &Array4<f32>,
    mask1: &Array4<f32>,
    params: &PatternParams,
) -> Result<(Array4<f32>, Array4<f32>), PatternError> {
    let (fs, ms) = (image1.shape(), mask1.shape());
    if fs.len() != 4
        || fs[1] != 3
        || ms[1] != 1
        || image2.shape() != fs
        || (fs[0], fs[2], fs[3]) != (ms[0], ms[2], ms[3])
    {
        return Err(PatternError::Shapes {
            frames: fs.to_vec(),
            masks: ms.to_vec(),
        });
    }
    let c = params.mask_channel;
    if c != 1 && c != 3 {
        return Err(PatternError::Channels(c));
    }
    let per_plane = |f: &dyn Fn(&Array2<f32>) -> Array2<f32>| {
        let mut out = Array4::zeros(mask1.raw_dim());
        for b in 0..ms[0] {
            let plane = mask1.slice(s![b, 0, .., ..]).to_owned();
            out.slice_mut(s![b, 0, .., ..]).assign(&f(&plane));
        }
        out
    };
    let dilated = |d: usize| -> Result<Array4<f32>, PatternError> {
        if d.is_multiple_of(2) {
            return Err(PatternError::KernelSize(d));
        }
        let k = ellipse_kernel(d);
        Ok(per_plane(&|p| {
            let binary = p.mapv(|v| if v > 0.0 { 1.0 } else { 0.0 });
            correlate_same(&binary, &k).mapv(|v| if v > 0.0 { 1.0 } else { 0.0 })
        }))
    };
    let all_255 = |ch: usize| Array4::from_elem((ms[0], ch, ms[2], ms[3]), 255.0f32);
    Ok(match params.modal {
        MaskModal::Point => (repeat_channels(mask1.clone(), c), all_255(c)),
        MaskModal::NeighborE => {
            let m = dilated(params.mask_dilate)?.mapv(|v| v * 255.0);
            (repeat_channels(m, c), all_255(c))
        }
        MaskModal::NeighborG => {
            if params.kernel_size.is_multiple_of(2) {
                return Err(PatternError::KernelSize(params.kernel_size));
            }
            let k = gaussian_kernel(params.kernel_size, params.kernel_sigma);
            let g = per_plane(&|p| correlate_same(p, &k));
            let max = g.iter().fold(0.0f32, |m, &v| m.max(v));
            let g = if max > 0.0 {
                g.mapv(|v| v * 255.0 / max)
            } else {
                g
            };
            (repeat_channels(g, c), all_255(c))
        }
        MaskModal::Context => {
            let d = dilated(params.mask_dilate)?;
            (image1 * &d, image2.clone())
        }
        MaskModal::Frame => (image1.clone(), image2.clone()),
    })
}

/// `2 (x / 255) - 1`, the normalisation frames and masks share.
pub fn normalize(x: &Array4<f32>) -> Array4<f32> {
    x.mapv(|v| 2.0 * (v / 255.0) - 1.0)
}

#[cfg(test)]
#[path = "patterns_tests.rs"]
mod tests;
