//! Key-point masks for `focusflow eval-flows`: computed with the built-in detectors exactly as
//! `focusflow keypoints` computes them (`cv.imread(path, 0)`, OpenCV's defaults, 255 at every
//! point) and written in the official layout, or read from an existing mask tree (SiLK's
//! included) as `focusflow eval` reads them.

use std::path::{Component, Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;

use super::checks::check_masks;
use super::sets::EvalDataset;
use crate::data::datasets::masks::{MaskKind, MaskSource};
use crate::data::datasets::FlowDataset;
use crate::data::io::write_png_gray;
use crate::data::keypoints::detect::{detect, Detector};
use crate::data::keypoints::gray::{load_gray, GrayMode};
use crate::data::keypoints::mask::points_to_mask;
use crate::data::keypoints::tree::Dataset;
use crate::data::keypoints::GrayImage;

/// The built-in detector of a mask kind (`None` for SiLK, which is a network).
pub fn detector_of(kind: MaskKind) -> Option<Detector> {
    match kind {
        MaskKind::Orb => Some(Detector::Orb),
        MaskKind::Sift => Some(Detector::Sift),
        MaskKind::GoodFeature => Some(Detector::Gftt),
        MaskKind::Silk => None,
    }
}

/// The key-point tree of an evaluation dataset (its mask folder name, its layout).
pub fn tree_of(dataset: EvalDataset) -> Dataset {
    match dataset {
        EvalDataset::Chairs => Dataset::Chairs,
        EvalDataset::Sintel => Dataset::Sintel,
        EvalDataset::Kitti => Dataset::Kitti,
    }
}

/// The mask of one frame as `focusflow keypoints --detector D` writes it: the file read as
/// `cv.imread(path, 0)`, the detector with OpenCV's defaults, 255 at `(int(y), int(x))`.
pub fn frame_mask(frame: &Path, detector: Detector) -> Result<GrayImage> {
    let img = load_gray(frame, GrayMode::Imread)?;
    let pts = detect(detector, &img)
        .with_context(|| format!("detecting key points in {}", frame.display()))?;
    let (h, w) = img.dim();
    Ok(points_to_mask(&pts, h, w))
}

/// Where `focusflow keypoints --dataset` puts the mask of `frame` (a frame of the dataset
/// at `root`), relative to `<mask root>/<type>`: Chairs `<stem>.png`; Sintel the frame's path
/// below the root (`training/clean/<scene>/frame_0001.png`); KITTI
/// `<training|val>/<stem>.png` (`image_2` dropped).
pub fn mask_rel_path(dataset: EvalDataset, root: &Path, frame: &Path) -> PathBuf {
    let name = PathBuf::from(frame.with_extension("png").file_name().unwrap_or_default());
    let rel = frame
        .strip_prefix(root)
        .map(|r| r.with_extension("png"))
        .unwrap_or_else(|_| name.clone());
    match dataset {
        EvalDataset::Chairs => name,
        EvalDataset::Sintel => rel,
        EvalDataset::Kitti => match rel.components().next() {
            Some(Component::Normal(first)) if rel.components().count() > 1 => {
                Path::new(first).join(name)
            }
            _ => Path::new("training").join(name),
        },
    }
}

/// Frame 1 of every pair of `base` gets its `kind` mask computed and written below
/// `mask_root/<type>/` (the official layout, see [`mask_rel_path`]); the returned copy of
/// `base` reads them. Frame 2 needs none (key-point EPE is taken at frame 1's points).
pub fn computed_masks(
    base: &FlowDataset,
    dataset: EvalDataset,
    kind: MaskKind,
    mask_root: &Path,
    progress: bool,
) -> Result<FlowDataset> {
    let detector = detector_of(kind).ok_or_else(|| {
        anyhow!(
            "{} masks cannot be computed here (SiLK is a network); fix: pass --masks DIR with \
             the authors' mask tree (DIR/silk/...), or drop silk from --detectors",
            kind.folder_name()
        )
    })?;
    let folder = mask_root.join(kind.folder_name());
    let bar = if progress {
        indicatif::ProgressBar::new(base.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_message(format!("{} masks", kind.folder_name()));
    let paths: Vec<PathBuf> = base
        .entries
        .par_iter()
        .map(|e| {
            let path = folder.join(mask_rel_path(dataset, &base.root, &e.img1));
            let mask = frame_mask(&e.img1, detector)?;
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            write_png_gray(&path, &mask.view())?;
            bar.inc(1);
            Ok(path)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let mut with = base.clone();
    for (e, p) in with.entries.iter_mut().zip(paths) {
        e.mask1 = Some(p);
        e.mask2 = None;
    }
    Ok(with)
}

/// The dataset's mask root inside `dir`: `dir` itself when it holds a detector folder
/// (`orb/`, `sift/`, `goodfeature/`, `silk/`), else `dir/<dataset folder>` as
/// `focusflow keypoints --dataset D --out DIR` writes it (`FlyingChairs_release`,
/// `Sintel-custom` or `Sintel`, `KITTI-custom` or `KITTI`).
pub fn resolve_mask_root(dir: &Path, dataset: EvalDataset) -> PathBuf {
    let has_kinds = |p: &Path| {
        MaskKind::ALL
            .iter()
            .any(|k| p.join(k.folder_name()).is_dir())
    };
    if has_kinds(dir) {
        return dir.to_path_buf();
    }
    let names: &[&str] = match dataset {
        EvalDataset::Chairs => &["FlyingChairs_release"],
        EvalDataset::Sintel => &["Sintel-custom", "Sintel"],
        EvalDataset::Kitti => &["KITTI-custom", "KITTI"],
    };
    names
        .iter()
        .map(|n| dir.join(n))
        .find(|p| has_kinds(p))
        .unwrap_or_else(|| dir.to_path_buf())
}

/// The kinds whose folders exist in `mask_root`, in the paper's order.
pub fn kinds_present(mask_root: &Path) -> Vec<MaskKind> {
    MaskKind::ALL
        .into_iter()
        .filter(|k| mask_root.join(k.folder_name()).is_dir())
        .collect()
}

/// `base` with the `kind` masks of an existing tree, checked as `focusflow eval` checks them
/// (one mask per frame, of its frame's size, as many masks as frames per folder).
pub fn read_masks(
    base: &FlowDataset,
    dataset: EvalDataset,
    kind: MaskKind,
    mask_root: &Path,
) -> Result<FlowDataset> {
    let fix = match detector_of(kind) {
        Some(d) => format!(
            "write them with `focusflow keypoints --detector {} --dataset {} --root {} --out DIR` \
             and pass --masks DIR, or leave out --masks to compute them",
            format!("{d:?}").to_lowercase(),
            format!("{:?}", tree_of(dataset)).to_lowercase(),
            base.root.display()
        ),
        None => "SiLK masks come with the authors' release (data/mask/...); drop silk from \
                 --detectors to evaluate without them"
            .to_string(),
    };
    let with = base
        .clone()
        .with_masks(&MaskSource::new(mask_root, kind))
        .map_err(|e| anyhow!("{e}; fix: {fix}"))?;
    check_masks(&with, &fix)?;
    Ok(with)
}

/// Parses `--detectors` names (`orb`, `sift`, `gftt` / `goodfeature`, `silk`).
pub fn parse_kinds(names: &[String]) -> Result<Vec<MaskKind>> {
    let mut out = Vec::new();
    for n in names.iter().map(|n| n.trim()).filter(|n| !n.is_empty()) {
        let Some(k) = MaskKind::parse(n) else {
            bail!("--detectors: unknown detector `{n}` (orb, sift, gftt, silk)");
        };
        if !out.contains(&k) {
            out.push(k);
        }
    }
    Ok(out)
}
