//! The `AUGMENT` section: changes to RAFT's augmentation for small crops (ours; the official
//! code hard-codes these values in `core/utils/augmentor.py`). A key left out keeps the official
//! value of the dataset's augmentor, so official configs have no `AUGMENT` section at all.

use serde::{Deserialize, Serialize};

use crate::data::augment::{AugOverrides, MaskAug, SparseCrop};

/// `AUGMENT` section; every key is optional.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Augment {
    /// log2 bounds of the random scale (chairs: -0.1 and 1.0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_scale: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_scale: Option<f64>,
    /// Probability of the rescale (0.8).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spatial_prob: Option<f64>,
    /// Probability of a per-axis stretch (0.8) and its log2 bound (0.2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stretch_prob: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_stretch: Option<f64>,
    /// Flip probabilities (0.5, 0.1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h_flip_prob: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_flip_prob: Option<f64>,
    /// Probability of the occlusion eraser (0.5) and its rectangle sides `[lo, hi)` in pixels
    /// (`[50, 100]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eraser_prob: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eraser_size: Option<[usize; 2]>,
    /// Probability of the photometric jitter (1.0) and of jittering the frames apart (0.2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub color_prob: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub asymmetric_color_prob: Option<f64>,
    /// Pixels added to the crop in the minimum scale `(crop + pad) / size` (8; sparse 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_scale_pad: Option<usize>,
    /// KITTI's (sparse) crop corner: `official` (FocusFlow's `augmentor.py`: uniform over the
    /// slack, the default) or `raft` (RAFT's: 20 px / 50 px margins, clipped to the frame).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sparse_crop: Option<String>,
}

impl Augment {
    /// Checks ranges; errors name the key.
    pub fn validate(&self) -> Result<(), String> {
        let probs = [
            ("SPATIAL_PROB", self.spatial_prob),
            ("STRETCH_PROB", self.stretch_prob),
            ("H_FLIP_PROB", self.h_flip_prob),
            ("V_FLIP_PROB", self.v_flip_prob),
            ("ERASER_PROB", self.eraser_prob),
            ("COLOR_PROB", self.color_prob),
            ("ASYMMETRIC_COLOR_PROB", self.asymmetric_color_prob),
        ];
        for (key, p) in probs {
            if let Some(p) = p {
                if !(0.0..=1.0).contains(&p) {
                    return Err(format!("AUGMENT.{key} must be in [0, 1], got {p}"));
                }
            }
        }
        for (key, v) in [
            ("MIN_SCALE", self.min_scale),
            ("MAX_SCALE", self.max_scale),
            ("MAX_STRETCH", self.max_stretch),
        ] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(format!("AUGMENT.{key} must be finite"));
            }
        }
        if let (Some(lo), Some(hi)) = (self.min_scale, self.max_scale) {
            if lo > hi {
                return Err(format!(
                    "AUGMENT.MIN_SCALE ({lo}) is above AUGMENT.MAX_SCALE ({hi})"
                ));
            }
        }
        if let Some([lo, hi]) = self.eraser_size {
            if lo == 0 || hi <= lo {
                return Err(format!(
                    "AUGMENT.ERASER_SIZE must be [lo, hi) pixels with 0 < lo < hi, got [{lo}, {hi}]"
                ));
            }
        }
        if let Some(c) = &self.sparse_crop {
            if SparseCrop::parse(c).is_none() {
                return Err(format!(
                    "AUGMENT.SPARSE_CROP must be \"official\" or \"raft\", got \"{c}\""
                ));
            }
        }
        Ok(())
    }

    /// The augmentor overrides of this section and `TRAIN.MASK_AUG`.
    pub fn overrides(&self, mask_aug: MaskAug) -> AugOverrides {
        AugOverrides {
            min_scale: self.min_scale,
            max_scale: self.max_scale,
            spatial_prob: self.spatial_prob,
            stretch_prob: self.stretch_prob,
            max_stretch: self.max_stretch,
            h_flip_prob: self.h_flip_prob,
            v_flip_prob: self.v_flip_prob,
            eraser_prob: self.eraser_prob,
            eraser_size: self.eraser_size.map(|[lo, hi]| (lo, hi)),
            color_prob: self.color_prob,
            asymmetric_color_prob: self.asymmetric_color_prob,
            min_scale_pad: self.min_scale_pad,
            // validated above; an unknown value never gets here
            sparse_crop: self.sparse_crop.as_deref().and_then(SparseCrop::parse),
            mask_aug,
        }
    }
}
