//! KITTI 2015 flow training set (Menze & Geiger 2015), split into the paper's KITTI-train /
//! KITTI-val with `KITTI_split.txt`. Ground truth is sparse: `flow_occ/NNNNNN_10.png` keeps its
//! validity channel.
//!
//! Pairing as RAFT's `KITTI`: `sorted(glob('image_2/*_10.png'))` zipped with `*_11.png` and
//! `sorted(glob('flow_occ/*_10.png'))`. A pair belongs to a split when its `_10` frame is listed
//! there. For the val split the authors' re-split copy (`KITTI-custom/val/...`) is used when it
//! exists.

use super::masks::MaskLayout;
use super::splits::{SplitList, KITTI_SPLIT};
use super::{require_dir, sorted_files, DatasetError, FlowDataset, PairEntry, Split};
use std::path::Path;

/// Lists KITTI 2015 pairs of `split` with the paper's split. `root` holds `training/`.
pub fn kitti_2015(root: &Path, split: Split) -> Result<FlowDataset, DatasetError> {
    let list = SplitList::parse(KITTI_SPLIT).map_err(|problem| DatasetError::Layout {
        path: "data/splits/KITTI_split.txt".into(),
        problem,
    })?;
    kitti_2015_with_split(root, split, &list)
}

/// As [`kitti_2015`] with a caller-provided split list of frame file names.
pub fn kitti_2015_with_split(
    root: &Path,
    split: Split,
    list: &SplitList,
) -> Result<FlowDataset, DatasetError> {
    let custom_val = root.join("val");
    let base = if split == Split::Val && custom_val.join("image_2").is_dir() {
        custom_val
    } else {
        root.join("training")
    };
    let image_dir = base.join("image_2");
    let flow_dir = base.join("flow_occ");
    require_dir(&image_dir, "KITTI frames")?;
    require_dir(&flow_dir, "KITTI flow_occ")?;
    let images1 = sorted_files(&image_dir, "_10.png")?;
    let images2 = sorted_files(&image_dir, "_11.png")?;
    let flows = sorted_files(&flow_dir, "_10.png")?;
    if images1.len() != images2.len() || images1.len() != flows.len() {
        return Err(DatasetError::Layout {
            path: base,
            problem: format!(
                "{} *_10.png frames, {} *_11.png frames and {} flow_occ files; expected equal counts",
                images1.len(),
                images2.len(),
                flows.len()
            ),
        });
    }
    let wanted = list.names(split);
    let entries = images1
        .into_iter()
        .zip(images2)
        .zip(flows)
        .filter(|((a, _), _)| {
            a.file_name()
                .is_some_and(|n| wanted.contains(n.to_string_lossy().as_ref()))
        })
        .map(|((a, b), f)| PairEntry::new(a, b, f))
        .collect();
    Ok(FlowDataset {
        name: format!("KITTI-2015 {}", split.folder()),
        root: root.to_path_buf(),
        entries,
        sparse: true,
        mask_layout: MaskLayout::KittiFlat,
        augmentor: None,
    })
}
