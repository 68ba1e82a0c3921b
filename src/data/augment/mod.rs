//! RAFT's training augmentation (`core/utils/augmentor.py`): `FlowAugmentor` for dense flow and
//! `SparseFlowAugmentor` for KITTI, extended to FocusFlow's key-point masks.
//!
//! The order is RAFT's: photometric jitter, then the occlusion eraser on frame 2, then the
//! spatial transform (random scale with stretch, flips, random crop). Both variants share one
//! code path; their parameters differ as in RAFT:
//!
//! | | dense (`FlowAugmentor`) | sparse (`SparseFlowAugmentor`) |
//! |---|---|---|
//! | jitter b/c/s, hue | 0.4, 0.5/3.14 | 0.3, 0.3/3.14 |
//! | asymmetric jitter | p = 0.2 | never (RAFT declares 0.2 but does not use it) |
//! | stretch | p = 0.8, 2^U(-0.2, 0.2) per axis | none |
//! | flips (if `do_flip`) | h p = 0.5, v p = 0.1 | h p = 0.5 |
//! | minimum scale | (crop + 8) / size | (crop + 1) / size |
//! | flow resize | bilinear, times (sx, sy) | sparse re-gridding, validity not interpolated |
//! | crop corner | U[0, size - crop) | FocusFlow: U[0, size - crop) ([`SparseCrop::Official`]); RAFT: y from [0, size-crop+20), x from [-50, size-crop+50), clipped ([`SparseCrop::Raft`]) |
//!
//! Masks ([`MaskAug`]): FocusFlow's official augmentor resizes masks with `INTER_LINEAR`, which
//! smears a key point into a grey blob (the losses and input patterns take `mask > 0`); that is
//! the default. With [`MaskAug::Points`] masks follow the spatial transform as points (see
//! [`spatial::resize_point_mask`]): every mask pixel is 0 or 255 and sits where the image
//! content under the key point went. Masks get no photometric change.
//!
//! Sparse crop ([`SparseCrop`]): FocusFlow's `augmentor.py` keeps RAFT's margin crop lines in
//! `SparseFlowAugmentor.spatial_transform` (draws `y0`, `x0` with the 20/50 px margins) and then
//! overwrites both with a uniform corner, `randint(0, size - crop)` where there is slack and 0
//! where there is none. That is the default here; `AUGMENT.SPARSE_CROP = "raft"` keeps RAFT's
//! clipped margin crop, which puts about 50 / (slack + 100) of the crops flush against each side.
//!
//! Every parameter can be changed per config ([`AugOverrides`]); the defaults are the official
//! ones.

pub mod color;
mod overrides;
pub mod spatial;

pub use overrides::{AugOverrides, MaskAug, SparseCrop};

use crate::data::datasets::Sample;
use crate::data::io::dense_valid;
use color::ColorJitter;
use ndarray::{Array2, Array3, Axis};
use rand::Rng;

/// RAFT writes the hue strength as `0.5/3.14` with the literal `3.14`, not `math.pi`.
#[allow(clippy::approx_constant)]
pub const RAFT_PI: f64 = 3.14;

/// A stage's augmentation settings (RAFT's `aug_params`). `crop_size` is `(height, width)`;
/// scales are log2 bounds: the scale is `2^U(min_scale, max_scale)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AugParams {
    pub crop_size: (usize, usize),
    pub min_scale: f64,
    pub max_scale: f64,
    pub do_flip: bool,
}

impl AugParams {
    /// RAFT's `chairs` stage: scale 2^U(-0.1, 1.0), flips.
    pub fn chairs(crop_size: (usize, usize)) -> Self {
        Self {
            crop_size,
            min_scale: -0.1,
            max_scale: 1.0,
            do_flip: true,
        }
    }
    /// RAFT's `things` stage: 2^U(-0.4, 0.8), flips.
    pub fn things(crop_size: (usize, usize)) -> Self {
        Self {
            crop_size,
            min_scale: -0.4,
            max_scale: 0.8,
            do_flip: true,
        }
    }
    /// RAFT's `sintel` stage (also used for Things inside the Sintel mix): 2^U(-0.2, 0.6), flips.
    pub fn sintel(crop_size: (usize, usize)) -> Self {
        Self {
            crop_size,
            min_scale: -0.2,
            max_scale: 0.6,
            do_flip: true,
        }
    }
    /// KITTI inside the Sintel-stage mix: 2^U(-0.3, 0.5), flips.
    pub fn kitti_in_mix(crop_size: (usize, usize)) -> Self {
        Self {
            crop_size,
            min_scale: -0.3,
            max_scale: 0.5,
            do_flip: true,
        }
    }
    /// RAFT's `kitti` fine-tuning stage: 2^U(-0.2, 0.4), no flips.
    pub fn kitti(crop_size: (usize, usize)) -> Self {
        Self {
            crop_size,
            min_scale: -0.2,
            max_scale: 0.4,
            do_flip: false,
        }
    }
}

/// Why a sample could not be augmented.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AugmentError {
    #[error("image {h}x{w} is smaller than the crop {crop_h}x{crop_w}")]
    TooSmall {
        h: usize,
        w: usize,
        crop_h: usize,
        crop_w: usize,
    },
}

/// RAFT's augmentor; build it with [`FlowAugmentor::dense`] or [`FlowAugmentor::sparse`]. The
/// probabilities are public so a test can switch single steps off.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowAugmentor {
    pub params: AugParams,
    pub sparse: bool,
    pub photo_aug: ColorJitter,
    /// Probability that the jitter runs at all (RAFT: 1).
    pub color_aug_prob: f64,
    pub asymmetric_color_aug_prob: f64,
    pub eraser_aug_prob: f64,
    /// Side lengths of each erased rectangle, `U[lo, hi)` pixels.
    pub eraser_bounds: (usize, usize),
    pub spatial_aug_prob: f64,
    pub stretch_prob: f64,
    pub max_stretch: f64,
    pub h_flip_prob: f64,
    pub v_flip_prob: f64,
    /// Pixels added to the crop before computing the minimum scale (8 dense, 1 sparse).
    pub min_scale_pad: usize,
    /// `(margin_y, margin_x)` of the sparse crop; `(0, 0)` means RAFT's dense crop.
    pub crop_margin: (i64, i64),
    /// With a margin: which sparse crop (FocusFlow's uniform corner or RAFT's margin crop).
    pub sparse_crop: SparseCrop,
    /// How key-point masks follow the rescale.
    pub mask_aug: MaskAug,
}

impl FlowAugmentor {
    /// RAFT's `FlowAugmentor(crop_size, min_scale, max_scale, do_flip)`.
    pub fn dense(params: AugParams) -> Self {
        Self {
            params,
            sparse: false,
            photo_aug: ColorJitter::new(0.4, 0.4, 0.4, 0.5 / RAFT_PI),
            color_aug_prob: 1.0,
            asymmetric_color_aug_prob: 0.2,
            eraser_aug_prob: 0.5,
            eraser_bounds: (50, 100),
            spatial_aug_prob: 0.8,
            stretch_prob: 0.8,
            max_stretch: 0.2,
            h_flip_prob: 0.5,
            v_flip_prob: 0.1,
            min_scale_pad: 8,
            crop_margin: (0, 0),
            sparse_crop: SparseCrop::Official,
            mask_aug: MaskAug::Official,
        }
    }

    /// RAFT's `SparseFlowAugmentor(crop_size, min_scale, max_scale, do_flip)`.
    pub fn sparse(params: AugParams) -> Self {
        Self {
            sparse: true,
            photo_aug: ColorJitter::new(0.3, 0.3, 0.3, 0.3 / RAFT_PI),
            asymmetric_color_aug_prob: 0.0,
            stretch_prob: 0.0,
            v_flip_prob: 0.0,
            min_scale_pad: 1,
            crop_margin: (20, 50),
            ..Self::dense(params)
        }
    }

    /// Augments one sample. Dense validity is re-derived afterwards as RAFT does
    /// (`|u| < 1000 & |v| < 1000` of the resized flow); sparse validity is carried along.
    pub fn apply(&self, mut s: Sample, rng: &mut impl Rng) -> Result<Sample, AugmentError> {
        self.color_transform(&mut s.img1, &mut s.img2, rng);
        self.eraser_transform(&mut s.img2, rng);
        let mut s = self.spatial_transform(s, rng)?;
        if !self.sparse {
            s.valid = dense_valid(&s.flow.view());
        }
        Ok(s)
    }

    /// Photometric jitter: per frame with probability `asymmetric_color_aug_prob`, otherwise
    /// one draw for both frames.
    fn color_transform(&self, img1: &mut Array3<u8>, img2: &mut Array3<u8>, rng: &mut impl Rng) {
        // RAFT draws no number here (it always jitters): only a config that lowers the
        // probability changes the random stream
        if self.color_aug_prob < 1.0 && rng.gen::<f64>() >= self.color_aug_prob {
            return;
        }
        if rng.gen::<f64>() < self.asymmetric_color_aug_prob {
            self.photo_aug.apply(&mut [img1], rng);
            self.photo_aug.apply(&mut [img2], rng);
        } else {
            self.photo_aug.apply(&mut [img1, img2], rng);
        }
    }

    /// Occlusion eraser: with probability `eraser_aug_prob`, one or two rectangles of frame 2
    /// are filled with its mean colour (truncated to bytes, as numpy's assignment does).
    fn eraser_transform(&self, img2: &mut Array3<u8>, rng: &mut impl Rng) {
        let (ht, wd, _) = img2.dim();
        if ht == 0 || wd == 0 || rng.gen::<f64>() >= self.eraser_aug_prob {
            return;
        }
        let n = (ht * wd) as f64;
        let mean: Vec<u8> = (0..3)
            .map(|c| {
                (img2
                    .index_axis(Axis(2), c)
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>()
                    / n) as u8
            })
            .collect();
        let (lo, hi) = self.eraser_bounds;
        for _ in 0..rng.gen_range(1..3) {
            let x0 = rng.gen_range(0..wd);
            let y0 = rng.gen_range(0..ht);
            let dx = randint(rng, lo as i64, hi as i64) as usize;
            let dy = randint(rng, lo as i64, hi as i64) as usize;
            for y in y0..(y0 + dy).min(ht) {
                for x in x0..(x0 + dx).min(wd) {
                    for c in 0..3 {
                        img2[[y, x, c]] = mean[c];
                    }
                }
            }
        }
    }

    /// Random scale (with stretch), flips and crop, applied alike to frames, flow, validity and
    /// masks.
    fn spatial_transform(&self, mut s: Sample, rng: &mut impl Rng) -> Result<Sample, AugmentError> {
        let (ch, cw) = self.params.crop_size;
        let (ht, wd, _) = s.img1.dim();
        if ht == 0 || wd == 0 {
            return Err(AugmentError::TooSmall {
                h: ht,
                w: wd,
                crop_h: ch,
                crop_w: cw,
            });
        }
        let pad = self.min_scale_pad as f64;
        let min_scale = ((ch as f64 + pad) / ht as f64).max((cw as f64 + pad) / wd as f64);
        let scale = 2f64.powf(uniform(rng, self.params.min_scale, self.params.max_scale));
        let (mut sx, mut sy) = (scale, scale);
        if rng.gen::<f64>() < self.stretch_prob {
            sx *= 2f64.powf(uniform(rng, -self.max_stretch, self.max_stretch));
            sy *= 2f64.powf(uniform(rng, -self.max_stretch, self.max_stretch));
        }
        let (sx, sy) = (sx.max(min_scale), sy.max(min_scale));

        if rng.gen::<f64>() < self.spatial_aug_prob {
            s.img1 = spatial::resize_linear_u8(&s.img1, sx, sy);
            s.img2 = spatial::resize_linear_u8(&s.img2, sx, sy);
            if self.sparse {
                (s.flow, s.valid) = spatial::resize_sparse_flow(&s.flow, &s.valid, sx, sy);
            } else {
                let mut flow = spatial::resize_linear_f32(s.flow.view(), sx, sy);
                flow.index_axis_mut(Axis(2), 0)
                    .mapv_inplace(|u| u * sx as f32);
                flow.index_axis_mut(Axis(2), 1)
                    .mapv_inplace(|v| v * sy as f32);
                s.flow = flow;
                s.valid = dense_valid(&s.flow.view());
            }
            let resize_mask = |m: Array2<u8>| match self.mask_aug {
                MaskAug::Official => spatial::resize_linear_mask(&m, sx, sy),
                MaskAug::Points => spatial::resize_point_mask(&m, sx, sy),
            };
            s.mask1 = s.mask1.map(resize_mask);
            s.mask2 = s.mask2.map(resize_mask);
        }

        if self.params.do_flip {
            if rng.gen::<f64>() < self.h_flip_prob {
                s = flip(s, 1);
            }
            if rng.gen::<f64>() < self.v_flip_prob {
                s = flip(s, 0);
            }
        }

        let (h1, w1, _) = s.img1.dim();
        if h1 < ch || w1 < cw {
            return Err(AugmentError::TooSmall {
                h: h1,
                w: w1,
                crop_h: ch,
                crop_w: cw,
            });
        }
        let (y0, x0) = self.crop_corner(h1 - ch, w1 - cw, rng);
        Ok(Sample {
            img1: spatial::crop3(&s.img1, y0, x0, ch, cw),
            img2: spatial::crop3(&s.img2, y0, x0, ch, cw),
            flow: spatial::crop3(&s.flow, y0, x0, ch, cw),
            valid: spatial::crop2(&s.valid, y0, x0, ch, cw),
            mask1: s.mask1.map(|m| spatial::crop2(&m, y0, x0, ch, cw)),
            mask2: s.mask2.map(|m| spatial::crop2(&m, y0, x0, ch, cw)),
        })
    }

    /// The crop's top-left corner, given the slack `(size - crop)` on each axis.
    fn crop_corner(&self, slack_y: usize, slack_x: usize, rng: &mut impl Rng) -> (usize, usize) {
        let (my, mx) = self.crop_margin;
        // RAFT's dense crop and FocusFlow's sparse one: np.random.randint(0, size - crop), i.e.
        // U[0, slack); 0 when there is no slack (FocusFlow's `if img1.shape[0] > crop` guard).
        let uniform = |rng: &mut _| {
            let y0 = randint(rng, 0, slack_y as i64);
            (y0 as usize, randint(rng, 0, slack_x as i64) as usize)
        };
        if my == 0 && mx == 0 {
            return uniform(rng);
        }
        // RAFT's sparse crop: y from [0, slack + my), x from [-mx, slack + mx), clipped.
        let y0 = randint(rng, 0, slack_y as i64 + my).clamp(0, slack_y as i64);
        let x0 = randint(rng, -mx, slack_x as i64 + mx).clamp(0, slack_x as i64);
        match self.sparse_crop {
            SparseCrop::Raft => (y0 as usize, x0 as usize),
            // FocusFlow draws RAFT's corner (so its random stream advances by those two
            // numbers, as here) and overwrites it with the uniform one
            SparseCrop::Official => uniform(rng),
        }
    }
}

/// `np.random.randint(lo, hi)`, i.e. U{lo, ..., hi - 1}; `lo` when the range is empty (where
/// numpy would raise).
fn randint(rng: &mut impl Rng, lo: i64, hi: i64) -> i64 {
    if hi > lo {
        rng.gen_range(lo..hi)
    } else {
        lo
    }
}

/// `np.random.uniform(lo, hi)`; never panics, whatever the bounds' order.
pub(crate) fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.gen::<f64>()
}

/// Mirrors every field of a sample along `axis` (1 = horizontal flip, 0 = vertical).
fn flip(s: Sample, axis: usize) -> Sample {
    Sample {
        img1: spatial::flip3(&s.img1, axis),
        img2: spatial::flip3(&s.img2, axis),
        flow: spatial::flip_flow(&s.flow, axis),
        valid: spatial::flip2(&s.valid, axis),
        mask1: s.mask1.map(|m| spatial::flip2(&m, axis)),
        mask2: s.mask2.map(|m| spatial::flip2(&m, axis)),
    }
}

#[cfg(test)]
mod tests;
