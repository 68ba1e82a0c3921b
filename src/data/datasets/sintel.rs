//! MPI-Sintel training set (Butler et al. 2012), clean or final pass, split into the paper's
//! Sintel-train / Sintel-val by scene with `Sintel_split.txt`.
//!
//! Layout: `training/{clean,final}/<scene>/frame_%04d.png` and
//! `training/flow/<scene>/frame_%04d.flo`; pair `i` of a scene is frame `i` -> frame `i + 1` with
//! flow `i` (RAFT's `MpiSintel`). Scenes are visited in sorted order (RAFT uses the unsorted
//! `os.listdir`). The authors' re-split copy (`Sintel-custom`, with the val scenes moved to
//! `val/`) is read too: for the val split, `val/` is used when it exists.

use super::masks::MaskLayout;
use super::splits::{SplitList, SINTEL_SPLIT};
use super::{
    require_dir, sorted_dirs, sorted_files, DatasetError, FlowDataset, PairEntry, Pass, Split,
};
use std::path::Path;

/// Lists Sintel pairs of one pass and split, with the paper's scene split.
pub fn mpi_sintel(root: &Path, pass: Pass, split: Split) -> Result<FlowDataset, DatasetError> {
    let list = SplitList::parse(SINTEL_SPLIT).map_err(|problem| DatasetError::Layout {
        path: "data/splits/Sintel_split.txt".into(),
        problem,
    })?;
    mpi_sintel_with_split(root, pass, split, &list)
}

/// As [`mpi_sintel`] with a caller-provided scene split.
pub fn mpi_sintel_with_split(
    root: &Path,
    pass: Pass,
    split: Split,
    list: &SplitList,
) -> Result<FlowDataset, DatasetError> {
    let custom_val = root.join("val");
    let base = if split == Split::Val && custom_val.join(pass.sintel_folder()).is_dir() {
        custom_val
    } else {
        root.join("training")
    };
    let image_root = base.join(pass.sintel_folder());
    let flow_root = base.join("flow");
    require_dir(&image_root, "Sintel frames")?;
    require_dir(&flow_root, "Sintel flow")?;
    let wanted = list.names(split);
    let mut entries = Vec::new();
    for scene_dir in sorted_dirs(&image_root)? {
        let scene = scene_dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !wanted.contains(&scene) {
            continue;
        }
        let images = sorted_files(&scene_dir, ".png")?;
        let flow_dir = flow_root.join(&scene);
        require_dir(&flow_dir, &format!("Sintel flow of scene {scene}"))?;
        let flows = sorted_files(&flow_dir, ".flo")?;
        if images.len() != flows.len() + 1 {
            return Err(DatasetError::Layout {
                path: flow_dir,
                problem: format!(
                    "{} frames but {} flows; expected one flow per consecutive pair",
                    images.len(),
                    flows.len()
                ),
            });
        }
        for (i, flow) in flows.into_iter().enumerate() {
            entries.push(PairEntry::new(
                images[i].clone(),
                images[i + 1].clone(),
                flow,
            ));
        }
    }
    Ok(FlowDataset {
        name: format!("Sintel {} {}", pass.sintel_folder(), split.folder()),
        root: root.to_path_buf(),
        entries,
        sparse: false,
        mask_layout: MaskLayout::MirrorRootTrainingOrVal,
        augmentor: None,
    })
}
