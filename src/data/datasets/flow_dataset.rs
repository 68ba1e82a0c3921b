//! A listed dataset: paths of every pair, how to find its masks, and its stage's augmentor
//! (RAFT's `FlowDataset`, with FocusFlow's `mask_list`).

use super::masks::{self, MaskLayout, MaskSource};
use super::{DatasetError, Sample};
use crate::data::augment::{AugParams, FlowAugmentor};
use crate::data::io;
use ndarray::{Array2, Axis};
use rand::Rng;
use std::path::{Path, PathBuf};

/// The files of one training pair. The flow format follows the extension (`.flo`, `.pfm`,
/// KITTI `.png`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PairEntry {
    pub img1: PathBuf,
    pub img2: PathBuf,
    pub flow: PathBuf,
    pub mask1: Option<PathBuf>,
    pub mask2: Option<PathBuf>,
}

impl PairEntry {
    /// A pair without masks.
    pub fn new(img1: PathBuf, img2: PathBuf, flow: PathBuf) -> Self {
        Self {
            img1,
            img2,
            flow,
            mask1: None,
            mask2: None,
        }
    }
}

/// A dataset as RAFT lists it: pairs, sparse or dense ground truth, and an optional augmentor.
#[derive(Clone, Debug)]
pub struct FlowDataset {
    /// Short name for messages (`"FlyingChairs train"`).
    pub name: String,
    /// The dataset's root folder (used to find masks).
    pub root: PathBuf,
    pub entries: Vec<PairEntry>,
    /// KITTI-style sparse ground truth (uses the sparse augmentor).
    pub sparse: bool,
    /// Where this dataset's masks sit relative to the mask root.
    pub mask_layout: MaskLayout,
    pub augmentor: Option<FlowAugmentor>,
}

impl FlowDataset {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when no pair was listed.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Attaches RAFT's augmentor for this dataset's kind (sparse for KITTI) with a stage's
    /// parameters.
    pub fn with_augmentation(mut self, params: AugParams) -> Self {
        self.augmentor = Some(if self.sparse {
            FlowAugmentor::sparse(params)
        } else {
            FlowAugmentor::dense(params)
        });
        self
    }

    /// Attaches one key-point mask per frame from `source` (the official layout, see
    /// [`masks`]). Fails naming the folder if the mask kind's folder is missing, or naming the
    /// frame and the paths tried if one mask file is absent.
    pub fn with_masks(mut self, source: &MaskSource) -> Result<Self, DatasetError> {
        let folder = source.folder();
        super::require_dir(
            &folder,
            &format!("{} {} masks", self.name, source.kind.folder_name()),
        )?;
        for e in &mut self.entries {
            e.mask1 = Some(masks::find_mask(
                self.mask_layout,
                &self.root,
                &folder,
                &e.img1,
            )?);
            e.mask2 = Some(masks::find_mask(
                self.mask_layout,
                &self.root,
                &folder,
                &e.img2,
            )?);
        }
        Ok(self)
    }

    /// Decodes pair `index` (no augmentation): images as RGB, flow with its validity, masks'
    /// channel 0. Checks that all parts have the same size.
    pub fn load(&self, index: usize) -> Result<Sample, DatasetError> {
        let e = self
            .entries
            .get(index)
            .ok_or_else(|| DatasetError::Layout {
                path: self.root.clone(),
                problem: format!(
                    "{}: index {index} out of range ({} pairs)",
                    self.name,
                    self.len()
                ),
            })?;
        let img1 = io::read_rgb(&e.img1)?;
        let img2 = io::read_rgb(&e.img2)?;
        let io::FlowFile { flow, valid } = io::read_flow(&e.flow)?;
        let mask1 = e.mask1.as_deref().map(read_mask).transpose()?;
        let mask2 = e.mask2.as_deref().map(read_mask).transpose()?;
        let (h, w, _) = img1.dim();
        let mut sizes = vec![
            ("img2", img2.dim().0, img2.dim().1),
            ("flow", flow.dim().0, flow.dim().1),
        ];
        for (name, m) in [("mask1", &mask1), ("mask2", &mask2)] {
            if let Some(m) = m {
                sizes.push((name, m.dim().0, m.dim().1));
            }
        }
        for (name, mh, mw) in sizes {
            if (mh, mw) != (h, w) {
                return Err(DatasetError::Sample {
                    index,
                    img1: e.img1.clone(),
                    problem: format!("{name} is {mh}x{mw} but img1 is {h}x{w}"),
                });
            }
        }
        Ok(Sample {
            img1,
            img2,
            flow,
            valid,
            mask1,
            mask2,
        })
    }

    /// Decodes pair `index` and applies the augmentor (if any) with `rng`.
    pub fn get(&self, index: usize, rng: &mut impl Rng) -> Result<Sample, DatasetError> {
        let sample = self.load(index)?;
        match &self.augmentor {
            None => Ok(sample),
            Some(aug) => aug.apply(sample, rng).map_err(|err| DatasetError::Sample {
                index,
                img1: self.entries[index].img1.clone(),
                problem: err.to_string(),
            }),
        }
    }
}

/// Reads a key-point mask PNG and keeps channel 0 (FocusFlow's `mask[..., :1]`).
pub fn read_mask(path: &Path) -> Result<Array2<u8>, DatasetError> {
    Ok(io::read_rgb(path)?.index_axis_move(Axis(2), 0))
}
