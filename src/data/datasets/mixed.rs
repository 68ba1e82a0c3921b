//! The training sets of the paper's four stages, mixed with RAFT's repetition weights
//! (`fetch_dataloader` in RAFT's and FocusFlow's `core/datasets.py`; `k * dataset` repeats the
//! file list `k` times).
//!
//! | stage | mix | augmentation (log2 scale range, flips) |
//! |---|---|---|
//! | `C` | Chairs train | -0.1..1.0, flips |
//! | `C+T` | Things clean + Things final | -0.4..0.8, flips |
//! | `C+T+S` | 100 Sintel clean + 100 Sintel final + Things clean | -0.2..0.6, flips |
//! | `C+T+S+K` | 100 Sintel clean + 100 Sintel final + 200 KITTI | Sintel -0.2..0.6; KITTI -0.3..0.5, flips |
//!
//! Sintel and KITTI are the paper's train splits. `C+T+S+K` follows the paper ("the mixed
//! dataset of Sintel-train and KITTI-train") and the official `kitti` stage; the official
//! `sintel` stage with `TRAIN_DS='C+T+S+K'` also adds Things, which is not done here.

use super::{chairs, kitti, sintel, things};
use super::{DatasetError, FlowDataset, MaskKind, MaskSource, Pass, Sample, Split};
use crate::data::augment::{AugOverrides, AugParams};
use rand::Rng;
use std::path::{Path, PathBuf};

/// A training stage of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    C,
    CT,
    CTS,
    CTSK,
}

impl Stage {
    /// Parses `C`, `C+T`, `C+T+S`, `C+T+S+K` (case-insensitive; `chairs`, `things`, `sintel`,
    /// `kitti` also accepted).
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_uppercase().as_str() {
            "C" | "CHAIRS" => Some(Stage::C),
            "C+T" | "THINGS" => Some(Stage::CT),
            "C+T+S" | "SINTEL" => Some(Stage::CTS),
            "C+T+S+K" | "KITTI" => Some(Stage::CTSK),
            _ => None,
        }
    }
}

/// Where the datasets (and optionally their mask roots) are. Only those a stage uses are needed.
#[derive(Clone, Debug, Default)]
pub struct DataRoots {
    pub chairs: Option<PathBuf>,
    pub things: Option<PathBuf>,
    pub sintel: Option<PathBuf>,
    pub kitti: Option<PathBuf>,
    /// Mask roots (`data/mask/FlyingChairs_release`, `.../FlyingThings3D`, ...), same order.
    pub chairs_masks: Option<PathBuf>,
    pub things_masks: Option<PathBuf>,
    pub sintel_masks: Option<PathBuf>,
    pub kitti_masks: Option<PathBuf>,
}

/// The first of `names` that exists under `root`, else the first name.
fn pick(root: &Path, names: &[&str]) -> PathBuf {
    names
        .iter()
        .map(|n| root.join(n))
        .find(|p| p.exists())
        .unwrap_or_else(|| root.join(names[0]))
}

/// Where every dataset and mask tree of `root` is.
pub fn data_roots(root: &Path) -> DataRoots {
    let mask = root.join("mask");
    DataRoots {
        chairs: Some(root.join("FlyingChairs_release")),
        things: Some(root.join("FlyingThings3D")),
        sintel: Some(pick(root, &["Sintel-custom", "Sintel"])),
        kitti: Some(pick(root, &["KITTI-custom", "KITTI"])),
        chairs_masks: Some(mask.join("FlyingChairs_release")),
        things_masks: Some(mask.join("FlyingThings3D")),
        sintel_masks: Some(pick(&mask, &["Sintel-custom", "Sintel"])),
        kitti_masks: Some(pick(&mask, &["KITTI-custom", "KITTI"])),
    }
}

/// Several datasets, each repeated a number of times; index `i` runs through them in order.
#[derive(Clone, Debug, Default)]
pub struct MixedDataset {
    pub parts: Vec<(FlowDataset, usize)>,
}

impl MixedDataset {
    /// One dataset, once.
    pub fn single(d: FlowDataset) -> Self {
        Self {
            parts: vec![(d, 1)],
        }
    }

    /// Appends `repeat * dataset`.
    pub fn push(&mut self, d: FlowDataset, repeat: usize) {
        self.parts.push((d, repeat));
    }

    /// Replaces the set fields of `o` in every part's augmentor.
    pub fn override_augmentation(&mut self, o: &AugOverrides) {
        for (d, _) in &mut self.parts {
            d.augmentor = d.augmentor.take().map(|a| a.with_overrides(o));
        }
    }

    /// Total length with repetitions (`len(k * ds) = k * len(ds)`).
    pub fn len(&self) -> usize {
        self.parts.iter().map(|(d, k)| d.len() * k).sum()
    }

    /// True when the mix has no pairs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The dataset and pair index behind mixed index `i`.
    pub fn locate(&self, mut i: usize) -> Option<(&FlowDataset, usize)> {
        for (d, k) in &self.parts {
            let n = d.len() * k;
            if i < n {
                return Some((d, i % d.len()));
            }
            i -= n;
        }
        None
    }

    /// Decodes and augments mixed index `i` with `rng`.
    pub fn get(&self, i: usize, rng: &mut impl Rng) -> Result<Sample, DatasetError> {
        let (d, j) = self.locate(i).ok_or_else(|| DatasetError::Layout {
            path: PathBuf::new(),
            problem: format!("index {i} out of range for a mix of {} pairs", self.len()),
        })?;
        d.get(j, rng)
    }
}

fn need(root: &Option<PathBuf>, what: &str) -> Result<PathBuf, DatasetError> {
    root.clone().ok_or_else(|| DatasetError::Layout {
        path: PathBuf::new(),
        problem: format!("this stage needs the {what} dataset root"),
    })
}

fn masked(
    d: FlowDataset,
    root: &Option<PathBuf>,
    kind: Option<MaskKind>,
    what: &str,
) -> Result<FlowDataset, DatasetError> {
    match kind {
        None => Ok(d),
        Some(kind) => d.with_masks(&MaskSource::new(need(root, &format!("{what} mask"))?, kind)),
    }
}

/// Builds the training mix of `stage`, augmented with crop `crop_size` = (h, w), with masks of
/// `mask_kind` attached when given.
pub fn stage_dataset(
    stage: Stage,
    roots: &DataRoots,
    crop_size: (usize, usize),
    mask_kind: Option<MaskKind>,
) -> Result<MixedDataset, DatasetError> {
    let mut mix = MixedDataset::default();
    let things = |pass, aug| -> Result<FlowDataset, DatasetError> {
        let d = things::flying_things(&need(&roots.things, "FlyingThings3D")?, pass)?
            .with_augmentation(aug);
        masked(d, &roots.things_masks, mask_kind, "FlyingThings3D")
    };
    let sintel = |pass| -> Result<FlowDataset, DatasetError> {
        let d = sintel::mpi_sintel(&need(&roots.sintel, "Sintel")?, pass, Split::Train)?
            .with_augmentation(AugParams::sintel(crop_size));
        masked(d, &roots.sintel_masks, mask_kind, "Sintel")
    };
    match stage {
        Stage::C => {
            let d = chairs::flying_chairs(&need(&roots.chairs, "FlyingChairs")?, Split::Train)?
                .with_augmentation(AugParams::chairs(crop_size));
            mix.push(
                masked(d, &roots.chairs_masks, mask_kind, "FlyingChairs")?,
                1,
            );
        }
        Stage::CT => {
            mix.push(things(Pass::Clean, AugParams::things(crop_size))?, 1);
            mix.push(things(Pass::Final, AugParams::things(crop_size))?, 1);
        }
        Stage::CTS => {
            mix.push(sintel(Pass::Clean)?, 100);
            mix.push(sintel(Pass::Final)?, 100);
            mix.push(things(Pass::Clean, AugParams::sintel(crop_size))?, 1);
        }
        Stage::CTSK => {
            mix.push(sintel(Pass::Clean)?, 100);
            mix.push(sintel(Pass::Final)?, 100);
            let k = kitti::kitti_2015(&need(&roots.kitti, "KITTI")?, Split::Train)?
                .with_augmentation(AugParams::kitti_in_mix(crop_size));
            mix.push(masked(k, &roots.kitti_masks, mask_kind, "KITTI")?, 200);
        }
    }
    Ok(mix)
}
