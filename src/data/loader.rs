//! Batching: seeded shuffling, parallel decoding and augmentation with rayon, and collation into
//! NCHW f32 arrays (PyTorch's `DataLoader(shuffle=True, drop_last=...)` over RAFT's dataset).
//!
//! Determinism: the epoch's order comes from a ChaCha8 stream seeded by `(seed, epoch)`, and each
//! sample is augmented with its own ChaCha8 stream seeded by `(seed, epoch, dataset index)`. No
//! random state is shared between threads, so a batch is bit-identical for any rayon thread
//! count (PyTorch instead seeds each worker, so its batches depend on `num_workers`).
//!
//! Value ranges follow the official code: images and masks stay in `[0, 255]`, flow is in
//! pixels, validity is 0 or 1. Masks hold whole numbers: 0 or 255 as read from disk and under
//! `TRAIN.MASK_AUG = points`; under `MASK_AUG = official` (the default, FocusFlow's bilinear
//! resize) a rescaled sample's key points are blobs of grey values 1..255, and only `mask > 0`
//! marks a key point.

use crate::data::datasets::{DatasetError, FlowDataset, MixedDataset, Sample};
use ndarray::{Array4, Axis};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Anything the loader can draw samples from.
pub trait PairSource: Sync {
    /// Number of samples per epoch.
    fn len(&self) -> usize;
    /// True when there is nothing to load.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Decodes (and augments) sample `index` with `rng`.
    fn sample(&self, index: usize, rng: &mut ChaCha8Rng) -> Result<Sample, DatasetError>;
}

impl PairSource for FlowDataset {
    fn len(&self) -> usize {
        FlowDataset::len(self)
    }
    fn sample(&self, index: usize, rng: &mut ChaCha8Rng) -> Result<Sample, DatasetError> {
        self.get(index, rng)
    }
}

impl PairSource for MixedDataset {
    fn len(&self) -> usize {
        MixedDataset::len(self)
    }
    fn sample(&self, index: usize, rng: &mut ChaCha8Rng) -> Result<Sample, DatasetError> {
        self.get(index, rng)
    }
}

/// One batch, NCHW f32. `indices` are the source indices of its samples, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// `[N, 3, H, W]`, 0..255.
    pub img1: Array4<f32>,
    pub img2: Array4<f32>,
    /// `[N, 2, H, W]`, pixels.
    pub flow: Array4<f32>,
    /// `[N, 1, H, W]`, 0 or 1.
    pub valid: Array4<f32>,
    /// `[N, 1, H, W]`, whole numbers in 0..=255 (0 or 255 unless the official mask
    /// augmentation rescaled them; see the module doc), when the source has masks.
    pub mask1: Option<Array4<f32>>,
    pub mask2: Option<Array4<f32>>,
    pub indices: Vec<usize>,
}

/// How batches are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoaderConfig {
    pub batch_size: usize,
    pub seed: u64,
    pub shuffle: bool,
    /// Drop the last incomplete batch (RAFT trains with `drop_last=True`).
    pub drop_last: bool,
}

/// A seeded loader over a [`PairSource`].
pub struct Loader<'a, S: PairSource> {
    pub source: &'a S,
    pub config: LoaderConfig,
}

/// SplitMix64 finaliser, used to derive independent seeds from tuples of integers.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The RNG of sample `index` in `epoch`: independent of batch size, order and threads.
pub fn sample_rng(seed: u64, epoch: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix64(mix64(mix64(seed) ^ epoch) ^ index))
}

impl<'a, S: PairSource> Loader<'a, S> {
    pub fn new(source: &'a S, config: LoaderConfig) -> Self {
        Self { source, config }
    }

    /// The epoch's sample order: a seeded permutation (or `0..len` without shuffling).
    pub fn order(&self, epoch: u64) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.source.len()).collect();
        if self.config.shuffle {
            let mut rng =
                ChaCha8Rng::seed_from_u64(mix64(mix64(self.config.seed) ^ epoch) ^ u64::MAX);
            idx.shuffle(&mut rng);
        }
        idx
    }

    /// Number of batches per epoch.
    pub fn num_batches(&self) -> usize {
        let (n, b) = (self.source.len(), self.config.batch_size.max(1));
        if self.config.drop_last {
            n / b
        } else {
            n.div_ceil(b)
        }
    }

    /// Loads batch `b` of `epoch`, decoding and augmenting its samples in parallel.
    pub fn batch(&self, epoch: u64, b: usize) -> Result<Batch, DatasetError> {
        let order = self.order(epoch);
        let bs = self.config.batch_size.max(1);
        let indices: Vec<usize> = order.iter().skip(b * bs).take(bs).copied().collect();
        let samples: Vec<Sample> = indices
            .par_iter()
            .map(|&i| {
                self.source
                    .sample(i, &mut sample_rng(self.config.seed, epoch, i as u64))
            })
            .collect::<Result<_, _>>()?;
        collate(&samples, indices)
    }

    /// All batches of `epoch`, in order.
    pub fn epoch(&self, epoch: u64) -> impl Iterator<Item = Result<Batch, DatasetError>> + '_ {
        (0..self.num_batches()).map(move |b| self.batch(epoch, b))
    }
}

/// Stacks samples of equal size into NCHW arrays (`torch.utils.data.default_collate` after
/// RAFT's `permute(2, 0, 1).float()`).
pub fn collate(samples: &[Sample], indices: Vec<usize>) -> Result<Batch, DatasetError> {
    let first = samples.first().ok_or_else(|| DatasetError::Layout {
        path: Default::default(),
        problem: "empty batch".into(),
    })?;
    let (h, w, _) = first.img1.dim();
    let n = samples.len();
    let has_masks = first.mask1.is_some() && first.mask2.is_some();
    for (s, &i) in samples.iter().zip(&indices) {
        let bad = s.img1.dim() != (h, w, 3)
            || s.img2.dim() != (h, w, 3)
            || s.flow.dim() != (h, w, 2)
            || s.valid.dim() != (h, w)
            || (s.mask1.is_some() && s.mask2.is_some()) != has_masks;
        if bad {
            return Err(DatasetError::Layout {
                path: Default::default(),
                problem: format!("sample {i} does not match the batch's first sample ({h}x{w}, masks: {has_masks}); set a crop size"),
            });
        }
    }
    let mut batch = Batch {
        img1: Array4::zeros((n, 3, h, w)),
        img2: Array4::zeros((n, 3, h, w)),
        flow: Array4::zeros((n, 2, h, w)),
        valid: Array4::zeros((n, 1, h, w)),
        mask1: has_masks.then(|| Array4::zeros((n, 1, h, w))),
        mask2: has_masks.then(|| Array4::zeros((n, 1, h, w))),
        indices,
    };
    for (k, s) in samples.iter().enumerate() {
        let hwc_to_chw = |a: ndarray::ArrayView3<f32>| a.permuted_axes([2, 0, 1]).to_owned();
        batch
            .img1
            .index_axis_mut(Axis(0), k)
            .assign(&hwc_to_chw(s.img1.mapv(f32::from).view()));
        batch
            .img2
            .index_axis_mut(Axis(0), k)
            .assign(&hwc_to_chw(s.img2.mapv(f32::from).view()));
        batch
            .flow
            .index_axis_mut(Axis(0), k)
            .assign(&hwc_to_chw(s.flow.view()));
        batch
            .valid
            .index_axis_mut(Axis(0), k)
            .index_axis_mut(Axis(0), 0)
            .assign(&s.valid.mapv(|v| v as u8 as f32));
        if let (Some(m1), Some(m2), Some(b1), Some(b2)) =
            (&s.mask1, &s.mask2, &mut batch.mask1, &mut batch.mask2)
        {
            b1.index_axis_mut(Axis(0), k)
                .index_axis_mut(Axis(0), 0)
                .assign(&m1.mapv(f32::from));
            b2.index_axis_mut(Axis(0), k)
                .index_axis_mut(Axis(0), 0)
                .assign(&m2.mapv(f32::from));
        }
    }
    Ok(batch)
}

#[cfg(test)]
#[path = "loader_tests.rs"]
mod tests;
