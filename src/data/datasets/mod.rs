//! The four training datasets in their published on-disk layouts, FocusFlow's key-point mask
//! folders beside them, and the mixes of the paper's training stages.
//!
//! Each dataset module only *lists* files, the way RAFT's and FocusFlow's `core/datasets.py` pair
//! sorted file lists, and returns a [`FlowDataset`]: a list of [`PairEntry`] paths plus the
//! stage's augmentor. Decoding happens in [`FlowDataset::load`], one pair at a time, so a loader
//! can decode in parallel.

pub mod chairs;
pub mod flow_dataset;
pub mod kitti;
pub mod masks;
pub mod mixed;
pub mod sintel;
pub mod splits;
pub mod things;

pub use flow_dataset::{FlowDataset, PairEntry};
pub use masks::{MaskKind, MaskSource};
pub use mixed::{MixedDataset, Stage};

use ndarray::{Array2, Array3};
use std::path::PathBuf;

/// One training pair in memory, RAFT's layout before `permute(2, 0, 1)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Frame 1, `[H, W, 3]` RGB.
    pub img1: Array3<u8>,
    /// Frame 2, `[H, W, 3]` RGB.
    pub img2: Array3<u8>,
    /// Ground-truth flow frame 1 -> frame 2, `[H, W, 2]` (u right, v down).
    pub flow: Array3<f32>,
    /// Where the flow is known: KITTI's sparse B channel, or `|u|, |v| < 1000` for dense data.
    pub valid: Array2<bool>,
    /// Key-point mask of frame 1, `[H, W]`, 255 at key points, 0 elsewhere (channel 0 of the PNG).
    pub mask1: Option<Array2<u8>>,
    /// Key-point mask of frame 2.
    pub mask2: Option<Array2<u8>>,
}

/// Training or validation part of a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    Train,
    Val,
}

impl Split {
    /// The section name used by `Sintel_split.txt` / `KITTI_split.txt` and by the official
    /// `*-custom` folder layouts.
    pub fn folder(self) -> &'static str {
        match self {
            Split::Train => "training",
            Split::Val => "val",
        }
    }
}

/// Rendering pass of Sintel (`clean` / `final`) and FlyingThings3D (`frames_cleanpass` /
/// `frames_finalpass`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pass {
    Clean,
    Final,
}

impl Pass {
    /// Sintel's folder name.
    pub fn sintel_folder(self) -> &'static str {
        match self {
            Pass::Clean => "clean",
            Pass::Final => "final",
        }
    }

    /// FlyingThings3D's folder name.
    pub fn things_folder(self) -> &'static str {
        match self {
            Pass::Clean => "frames_cleanpass",
            Pass::Final => "frames_finalpass",
        }
    }
}

/// Why a dataset could not be listed or a sample not be read. Every variant names a path.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A folder the layout requires does not exist.
    #[error("{what}: folder {} not found", path.display())]
    MissingFolder { what: String, path: PathBuf },
    /// Listing or reading a folder failed (the OS error is in the message, not repeated as a
    /// `source`).
    #[error("{}: {error}", path.display())]
    Os {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The files present do not form the expected layout.
    #[error("{}: {problem}", path.display())]
    Layout { path: PathBuf, problem: String },
    /// A file could not be decoded.
    #[error(transparent)]
    File(#[from] crate::data::io::IoError),
    /// The decoded pair is inconsistent (sizes differ) or could not be augmented.
    #[error("pair {index} ({}): {problem}", img1.display())]
    Sample {
        index: usize,
        img1: PathBuf,
        problem: String,
    },
}

/// Files in `dir` whose name ends with `suffix`, sorted by name (Python's `sorted(glob(...))`).
pub(crate) fn sorted_files(
    dir: &std::path::Path,
    suffix: &str,
) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    let rd = std::fs::read_dir(dir).map_err(|error| DatasetError::Os {
        path: dir.to_path_buf(),
        error,
    })?;
    for e in rd {
        let e = e.map_err(|error| DatasetError::Os {
            path: dir.to_path_buf(),
            error,
        })?;
        let p = e.path();
        let name_ok = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(suffix));
        if name_ok && p.is_file() {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Sub-folders of `dir`, sorted by name.
pub(crate) fn sorted_dirs(dir: &std::path::Path) -> Result<Vec<PathBuf>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|error| DatasetError::Os {
        path: dir.to_path_buf(),
        error,
    })?;
    let mut out = Vec::new();
    for e in rd {
        let p = e
            .map_err(|error| DatasetError::Os {
                path: dir.to_path_buf(),
                error,
            })?
            .path();
        if p.is_dir() {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Fails with [`DatasetError::MissingFolder`] unless `path` is a directory.
pub(crate) fn require_dir(path: &std::path::Path, what: &str) -> Result<(), DatasetError> {
    if path.is_dir() {
        Ok(())
    } else {
        Err(DatasetError::MissingFolder {
            what: what.to_string(),
            path: path.to_path_buf(),
        })
    }
}

#[cfg(test)]
mod tests;
