//! Augmentation settings a config may change. RAFT and FocusFlow hard-code their augmentors'
//! parameters for crops of 368x496 and larger (an eraser rectangle of 50-100 px, every sample
//! upscaled at least `(crop + 8) / size`); a 96x128 crop needs them scaled. Every field left at
//! `None` keeps the official value of the augmentor it is applied to (dense or sparse).

use super::FlowAugmentor;

/// How key-point masks follow the spatial transform.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MaskAug {
    /// The official loader: `cv2.resize(mask, INTER_LINEAR)` like the frames
    /// (`FocusFlow_official/core/utils/augmentor.py`). A key point becomes a small grey blob of
    /// about 2x2 to 3x3 pixels when the frame is upscaled; CPCL and the neighbour patterns take
    /// `mask > 0`, the `point` pattern feeds the grey values to the CFE.
    #[default]
    Official,
    /// Each key point moves as a point: one 255 pixel where the image content under it went.
    Points,
}

impl MaskAug {
    /// `official` or `points`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "official" => Some(MaskAug::Official),
            "points" => Some(MaskAug::Points),
            _ => None,
        }
    }
}

/// Where the sparse (KITTI) augmentor puts its crop (see the module doc of [`super`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SparseCrop {
    /// FocusFlow's `augmentor.py`: a uniform corner, `U[0, size - crop)` per axis (RAFT's
    /// margin corner is drawn first and discarded, as there).
    #[default]
    Official,
    /// RAFT's `SparseFlowAugmentor`: y from `[0, slack + 20)`, x from `[-50, slack + 50)`,
    /// clipped to the frame.
    Raft,
}

impl SparseCrop {
    /// `official` or `raft`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "official" => Some(SparseCrop::Official),
            "raft" => Some(SparseCrop::Raft),
            _ => None,
        }
    }
}

/// Replacements for an augmentor's parameters; `None` keeps the augmentor's own value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AugOverrides {
    /// log2 bounds of the random scale, `2^U(min_scale, max_scale)`.
    pub min_scale: Option<f64>,
    pub max_scale: Option<f64>,
    /// Probability of the rescale step (RAFT: 0.8).
    pub spatial_prob: Option<f64>,
    /// Probability of a per-axis stretch and its log2 bound (RAFT dense: 0.8, 0.2).
    pub stretch_prob: Option<f64>,
    pub max_stretch: Option<f64>,
    /// Flip probabilities (RAFT dense: 0.5 and 0.1).
    pub h_flip_prob: Option<f64>,
    pub v_flip_prob: Option<f64>,
    /// Probability of the occlusion eraser (0.5) and the side range of its rectangles in
    /// pixels, `[lo, hi)` (50-100).
    pub eraser_prob: Option<f64>,
    pub eraser_size: Option<(usize, usize)>,
    /// Probability that the photometric jitter runs at all (RAFT: always, 1.0), and that it
    /// draws each frame's jitter separately (0.2 dense).
    pub color_prob: Option<f64>,
    pub asymmetric_color_prob: Option<f64>,
    /// Pixels added to the crop when the minimum scale is computed (8 dense, 1 sparse): the
    /// scale is at least `(crop + pad) / size`.
    pub min_scale_pad: Option<usize>,
    /// The sparse augmentor's crop (the dense one ignores it).
    pub sparse_crop: Option<SparseCrop>,
    /// How masks follow the spatial transform.
    pub mask_aug: MaskAug,
}

impl FlowAugmentor {
    /// This augmentor with the set fields of `o` replaced.
    pub fn with_overrides(mut self, o: &AugOverrides) -> Self {
        let set = |field: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *field = v;
            }
        };
        set(&mut self.params.min_scale, o.min_scale);
        set(&mut self.params.max_scale, o.max_scale);
        set(&mut self.spatial_aug_prob, o.spatial_prob);
        set(&mut self.stretch_prob, o.stretch_prob);
        set(&mut self.max_stretch, o.max_stretch);
        set(&mut self.h_flip_prob, o.h_flip_prob);
        set(&mut self.v_flip_prob, o.v_flip_prob);
        set(&mut self.eraser_aug_prob, o.eraser_prob);
        set(&mut self.color_aug_prob, o.color_prob);
        set(&mut self.asymmetric_color_aug_prob, o.asymmetric_color_prob);
        if let Some(b) = o.eraser_size {
            self.eraser_bounds = b;
        }
        if let Some(p) = o.min_scale_pad {
            self.min_scale_pad = p;
        }
        if let Some(c) = o.sparse_crop {
            self.sparse_crop = c;
        }
        self.mask_aug = o.mask_aug;
        self
    }
}
