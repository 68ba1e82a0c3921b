//! FlyingChairs (Dosovitskiy et al. 2015) as RAFT and FocusFlow read it:
//! `FlyingChairs_release/data/NNNNN_img1.ppm`, `NNNNN_img2.ppm`, `NNNNN_flow.flo`, split by
//! `FlyingChairs_release/FlyingChairs_train_val.txt` (1 = train, 2 = val).
//!
//! Pairing follows the official code exactly: `images = sorted(glob('data/*.ppm'))`,
//! `flows = sorted(glob('data/*.flo'))`, pair `i` is `(images[2i], images[2i+1], flows[i])`, kept
//! if `split[i]` matches. FocusFlow reads the split file from the dataset root; RAFT reads a
//! `chairs_split.txt` with the same content from its working directory, which is accepted here
//! under the root as a fallback.

use super::masks::MaskLayout;
use super::splits::parse_chairs_split;
use super::{require_dir, sorted_files, DatasetError, FlowDataset, PairEntry, Split};
use std::path::{Path, PathBuf};

/// Name of the split file inside `FlyingChairs_release/`.
pub const SPLIT_FILE: &str = "FlyingChairs_train_val.txt";

/// Lists FlyingChairs pairs of `split`. `root` is the `FlyingChairs_release` folder, or a folder
/// containing it.
pub fn flying_chairs(root: &Path, split: Split) -> Result<FlowDataset, DatasetError> {
    let root = resolve_root(root);
    let data = root.join("data");
    require_dir(&data, "FlyingChairs frames")?;
    let images = sorted_files(&data, ".ppm")?;
    let flows = sorted_files(&data, ".flo")?;
    if images.len() != 2 * flows.len() {
        return Err(DatasetError::Layout {
            path: data,
            problem: format!(
                "{} .ppm frames for {} .flo files; expected two per flow",
                images.len(),
                flows.len()
            ),
        });
    }
    let (split_path, text) = read_split_file(&root)?;
    let splits = parse_chairs_split(&text).map_err(|problem| DatasetError::Layout {
        path: split_path.clone(),
        problem,
    })?;
    if splits.len() < flows.len() {
        return Err(DatasetError::Layout {
            path: split_path,
            problem: format!("{} entries for {} pairs", splits.len(), flows.len()),
        });
    }
    let entries = flows
        .iter()
        .enumerate()
        .filter(|(i, _)| splits[*i] == split)
        .map(|(i, f)| PairEntry::new(images[2 * i].clone(), images[2 * i + 1].clone(), f.clone()))
        .collect();
    Ok(FlowDataset {
        name: format!("FlyingChairs {}", split.folder()),
        root,
        entries,
        sparse: false,
        mask_layout: MaskLayout::FlatByName,
        augmentor: None,
    })
}

/// `root` itself if it has `data/`, else `root/FlyingChairs_release`.
fn resolve_root(root: &Path) -> PathBuf {
    let nested = root.join("FlyingChairs_release");
    if !root.join("data").is_dir() && nested.is_dir() {
        nested
    } else {
        root.to_path_buf()
    }
}

/// Reads `FlyingChairs_train_val.txt` (or RAFT's `chairs_split.txt`) from the root.
fn read_split_file(root: &Path) -> Result<(PathBuf, String), DatasetError> {
    let tried = [root.join(SPLIT_FILE), root.join("chairs_split.txt")];
    for p in &tried {
        if p.is_file() {
            let text = std::fs::read_to_string(p).map_err(|error| DatasetError::Os {
                path: p.clone(),
                error,
            })?;
            return Ok((p.clone(), text));
        }
    }
    Err(DatasetError::Layout {
        path: root.to_path_buf(),
        problem: format!(
            "no split file; looked for {} and {}",
            tried[0].display(),
            tried[1].display()
        ),
    })
}
