//! FlyingThings3D (Mayer et al. 2016), `TRAIN` part, left camera, both temporal directions, as
//! RAFT's `FlyingThings3D` lists it.
//!
//! Layout: `<pass>/TRAIN/<A|B|C>/<NNNN>/left/NNNN.png` and
//! `optical_flow/TRAIN/<A|B|C>/<NNNN>/<into_future|into_past>/left/OptFlowInto*_NNNN_L.pfm`.
//! In each sequence with sorted frames `images` and flows `flows`, for `i < len(flows) - 1`:
//! `into_future` gives `(images[i], images[i+1], flows[i])` and `into_past` gives
//! `(images[i+1], images[i], flows[i+1])`. RAFT zips the sorted image and flow sequence folders;
//! here they are matched by name, which is the same when both trees are complete.

use super::masks::MaskLayout;
use super::{require_dir, sorted_dirs, sorted_files, DatasetError, FlowDataset, PairEntry, Pass};
use std::path::Path;

/// The two temporal directions RAFT uses.
pub const DIRECTIONS: [&str; 2] = ["into_future", "into_past"];

/// Lists FlyingThings3D training pairs of one pass.
pub fn flying_things(root: &Path, pass: Pass) -> Result<FlowDataset, DatasetError> {
    let image_train = root.join(pass.things_folder()).join("TRAIN");
    let flow_train = root.join("optical_flow").join("TRAIN");
    require_dir(&image_train, "FlyingThings3D frames")?;
    require_dir(&flow_train, "FlyingThings3D optical_flow")?;
    let mut entries = Vec::new();
    for direction in DIRECTIONS {
        for letter_dir in sorted_dirs(&image_train)? {
            for seq_dir in sorted_dirs(&letter_dir)? {
                let rel = seq_dir
                    .strip_prefix(&image_train)
                    .unwrap_or(&seq_dir)
                    .to_path_buf();
                let images = sorted_files(&seq_dir.join("left"), ".png")?;
                let fdir = flow_train.join(&rel).join(direction).join("left");
                require_dir(&fdir, "FlyingThings3D flow of a sequence")?;
                let flows = sorted_files(&fdir, ".pfm")?;
                if images.len() < flows.len() {
                    return Err(DatasetError::Layout {
                        path: fdir,
                        problem: format!("{} flows for {} frames", flows.len(), images.len()),
                    });
                }
                for i in 0..flows.len().saturating_sub(1) {
                    entries.push(if direction == "into_future" {
                        PairEntry::new(images[i].clone(), images[i + 1].clone(), flows[i].clone())
                    } else {
                        PairEntry::new(
                            images[i + 1].clone(),
                            images[i].clone(),
                            flows[i + 1].clone(),
                        )
                    });
                }
            }
        }
    }
    Ok(FlowDataset {
        name: format!("FlyingThings3D {}", pass.things_folder()),
        root: root.to_path_buf(),
        entries,
        sparse: false,
        mask_layout: MaskLayout::MirrorRoot,
        augmentor: None,
    })
}
