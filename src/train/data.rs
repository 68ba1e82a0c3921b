//! The datasets a config names, found under `TRAIN.DATA_ROOT` in the official layout:
//! `FlyingChairs_release/`, `FlyingThings3D/`, `Sintel/` (or `Sintel-custom/`), `KITTI/`
//! (or `KITTI-custom/`), and the mask trees under `mask/<dataset>/<detector>/`.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

use super::config::Config;
use crate::data::augment::MaskAug;
use crate::data::datasets::kitti::kitti_2015;
use crate::data::datasets::masks::{MaskKind, MaskSource};
use crate::data::datasets::mixed::{data_roots, stage_dataset};
use crate::data::datasets::sintel::mpi_sintel;
use crate::data::datasets::{chairs::flying_chairs, MixedDataset, Pass, Split, Stage};
use crate::data::keypoints::tree::Dataset;
use crate::eval::checks::{check_masks, check_pairs};
use crate::eval::sets::{EvalDataset, ValidationSet};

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
    let mut mix =
        stage_dataset(stage, &data_roots(&t.data_root), crop, kind).with_context(|| {
            format!(
                "building the {} training set under {}",
                t.stage,
                t.data_root.display()
            )
        })?;
    let mask_aug = MaskAug::parse(&t.mask_aug)
        .with_context(|| format!("TRAIN.MASK_AUG: unknown value `{}`", t.mask_aug))?;
    mix.override_augmentation(&config.augment.overrides(mask_aug));
    Ok(mix)
}

/// The FlyingChairs validation split of `TRAIN.DATA_ROOT` (the paper's main table), or `None`
/// when `CRITERION.VAL_DATASET` does not list `chairs`.
pub fn validation_set(config: &Config) -> Result<Option<ValidationSet>> {
    if !config.criterion.val_dataset.iter().any(|d| d == "chairs") {
        return Ok(None);
    }
    evaluation_set(config, EvalDataset::Chairs, Split::Val, Pass::Clean).map(Some)
}

/// One split of `dataset` under `TRAIN.DATA_ROOT` (`pass` matters for Sintel only), with one
/// copy per detector of `CRITERION.VAL_MASKS`, checked before any pair is evaluated: frames of
/// a pair of one size, one mask per frame of its frame's size, as many masks as frames.
/// Errors end with the fix.
pub fn evaluation_set(
    config: &Config,
    dataset: EvalDataset,
    split: Split,
    pass: Pass,
) -> Result<ValidationSet> {
    let data_root = &config.train.data_root;
    let roots = data_roots(data_root);
    let (tree, layout) = dataset.describe();
    let (root, mask_root, listed, mut name) = match dataset {
        EvalDataset::Chairs => {
            let root = roots.chairs.clone().expect("chairs root is always set");
            let listed = flying_chairs(&root, split);
            (root, roots.chairs_masks, listed, "chairs".to_string())
        }
        EvalDataset::Sintel => {
            let root = roots.sintel.clone().expect("sintel root is always set");
            let listed = mpi_sintel(&root, pass, split);
            let name = format!("sintel-{}", pass.sintel_folder());
            (root, roots.sintel_masks, listed, name)
        }
        EvalDataset::Kitti => {
            let root = roots.kitti.clone().expect("kitti root is always set");
            let listed = kitti_2015(&root, split);
            (root, roots.kitti_masks, listed, "kitti".to_string())
        }
    };
    let base = listed.map_err(|e| {
        anyhow!(
            "{e}; fix: put the dataset under TRAIN.DATA_ROOT = {} in its official layout \
             ({layout}), or pass --set TRAIN.DATA_ROOT=DIR",
            data_root.display()
        )
    })?;
    if split == Split::Train {
        name += "-train";
    }
    if base.is_empty() {
        bail!(
            "{}: no pair of the {} split found (the paper's split files name the pairs); \
             fix: use the full dataset in its official layout ({layout})",
            root.display(),
            split.folder()
        );
    }
    check_pairs(&base)?;
    let mask_root = mask_root.expect("mask roots are always set");
    let mut by_detector = Vec::new();
    for det in &config.criterion.val_masks {
        let kind = mask_kind(det)?;
        let fix = mask_fix(kind, tree, &root, data_root);
        let with = base
            .clone()
            .with_masks(&MaskSource::new(mask_root.clone(), kind))
            .map_err(|e| anyhow!("{e}; fix: {fix}"))?;
        check_masks(&with, &fix)?;
        by_detector.push((kind.folder_name().to_string(), with));
    }
    if by_detector.is_empty() {
        by_detector.push(("none".to_string(), base.clone()));
    }
    Ok(ValidationSet {
        name,
        by_detector,
        sparse: base.sparse,
        keypoint_batch: 1,
    })
}

/// How to (re)write the masks of `kind` for a dataset tree.
fn mask_fix(kind: MaskKind, tree: Dataset, root: &Path, data_root: &Path) -> String {
    let detector = match kind {
        MaskKind::Orb => "orb",
        MaskKind::Sift => "sift",
        MaskKind::GoodFeature => "gftt",
        MaskKind::Silk => {
            return "SiLK masks come with the authors' release (data/mask/...); \
                    drop `silk` from CRITERION.VAL_MASKS to evaluate without them"
                .into()
        }
    };
    format!(
        "write them with `focusflow keypoints --detector {detector} --dataset {} --root {} --out {}`",
        format!("{tree:?}").to_lowercase(),
        root.display(),
        data_root.join("mask").display()
    )
}
