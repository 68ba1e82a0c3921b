//! The datasets a config names, found under `TRAIN.DATA_ROOT` in the official layout:
//! `FlyingChairs_release/`, `FlyingThings3D/`, `Sintel/` (or `Sintel-custom/`), `KITTI/`
//! (or `KITTI-custom/`), and the mask trees under `mask/<dataset>/<detector>/`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::config::Config;
use crate::data::datasets::masks::{MaskKind, MaskSource};
use crate::data::datasets::mixed::{stage_dataset, DataRoots};
use crate::data::datasets::{chairs::flying_chairs, FlowDataset, MixedDataset, Split, Stage};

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

/// `TRAIN.MASK_TYPE` as a mask kind.
pub fn mask_kind(name: &str) -> Result<MaskKind> {
    MaskKind::parse(name).with_context(|| {
        format!("TRAIN.MASK_TYPE: unknown detector `{name}` (orb, sift, goodfeature, silk)")
    })
}

/// The augmented training mix of `TRAIN.STAGE`, with masks when `with_masks`.
pub fn training_set(config: &Config, with_masks: bool) -> Result<MixedDataset> {
    let t = &config.train;
    let stage = Stage::parse(&t.stage)
        .with_context(|| format!("TRAIN.STAGE: unknown stage `{}`", t.stage))?;
    let kind = if with_masks {
        Some(mask_kind(&t.mask_type)?)
    } else {
        None
    };
    let crop = (t.image_size[0], t.image_size[1]);
    stage_dataset(stage, &data_roots(&t.data_root), crop, kind).with_context(|| {
        format!(
            "building the {} training set under {}",
            t.stage,
            t.data_root.display()
        )
    })
}

/// A validation split with one mask set per detector of `CRITERION.VAL_MASKS`.
pub struct ValidationSet {
    /// Dataset name for reports.
    pub name: String,
    /// The pairs, each copy carrying the masks of one detector.
    pub by_detector: Vec<(String, FlowDataset)>,
}

/// The FlyingChairs validation split of `TRAIN.DATA_ROOT` (the paper's main table), or `None`
/// when `CRITERION.VAL_DATASET` does not list `chairs`.
pub fn validation_set(config: &Config) -> Result<Option<ValidationSet>> {
    if !config.criterion.val_dataset.iter().any(|d| d == "chairs") {
        return Ok(None);
    }
    let roots = data_roots(&config.train.data_root);
    let chairs = roots.chairs.expect("chairs root is always set");
    let base = flying_chairs(&chairs, Split::Val)?;
    let mut by_detector = Vec::new();
    for name in &config.criterion.val_masks {
        let kind = mask_kind(name)?;
        let source = MaskSource::new(roots.chairs_masks.clone().expect("mask root is set"), kind);
        by_detector.push((
            kind.folder_name().to_string(),
            base.clone().with_masks(&source)?,
        ));
    }
    if by_detector.is_empty() {
        by_detector.push(("none".to_string(), base));
    }
    Ok(Some(ValidationSet {
        name: "chairs".into(),
        by_detector,
    }))
}
