//! FocusFlow's key-point masks in the authors' published layout (`data/mask/...`), one uint8
//! PNG per frame with 255 at `(int(x), int(y))` of every key point (`scripts/maskGenerate.py`).
//!
//! The mask root of a dataset (e.g. `data/mask/FlyingChairs_release`) holds one folder per
//! detector, `orb`, `sift`, `goodfeature`, `silk`, and below it the frames' own layout, as the
//! official `core/datasets.py` reads them:
//!
//! | dataset | frame | mask |
//! |---|---|---|
//! | FlyingChairs | `data/00001_img1.ppm` | `<kind>/00001_img1.png` |
//! | Sintel | `training/clean/alley_1/frame_0001.png` | `<kind>/training/clean/alley_1/frame_0001.png` |
//! | FlyingThings3D | `frames_cleanpass/TRAIN/A/0000/left/0006.png` | `<kind>/frames_cleanpass/TRAIN/A/0000/left/0006.png` |
//! | KITTI | `training/image_2/000000_10.png` | `<kind>/training/000000_10.png` |
//!
//! The official code pairs masks with frames by position in sorted lists; here each frame's mask
//! is found by name, which is the same pairing when both lists are complete and fails loudly
//! when one is not. The published Sintel and KITTI masks follow the authors' re-split folders
//! (`training/` and `val/`), so for those two a frame's mask is looked for under `training/`
//! and then `val/`.

use super::DatasetError;
use std::path::{Component, Path, PathBuf};

/// The key-point detector a mask folder was made with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MaskKind {
    Orb,
    Sift,
    GoodFeature,
    Silk,
}

impl MaskKind {
    /// All kinds, in the paper's order.
    pub const ALL: [MaskKind; 4] = [
        MaskKind::Orb,
        MaskKind::Sift,
        MaskKind::GoodFeature,
        MaskKind::Silk,
    ];

    /// The folder name in the official layout.
    pub fn folder_name(self) -> &'static str {
        match self {
            MaskKind::Orb => "orb",
            MaskKind::Sift => "sift",
            MaskKind::GoodFeature => "goodfeature",
            MaskKind::Silk => "silk",
        }
    }

    /// Parses a folder name; `gftt` and `goodfeatures` are accepted for `goodfeature`.
    pub fn parse(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "orb" => Some(MaskKind::Orb),
            "sift" => Some(MaskKind::Sift),
            "goodfeature" | "goodfeatures" | "gftt" => Some(MaskKind::GoodFeature),
            "silk" => Some(MaskKind::Silk),
            _ => None,
        }
    }
}

/// A dataset's mask root (e.g. `data/mask/FlyingChairs_release`) and the detector to use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MaskSource {
    pub root: PathBuf,
    pub kind: MaskKind,
}

impl MaskSource {
    pub fn new(root: impl Into<PathBuf>, kind: MaskKind) -> Self {
        Self {
            root: root.into(),
            kind,
        }
    }

    /// `root/<kind>`, the folder every mask of this source lives under.
    pub fn folder(&self) -> PathBuf {
        self.root.join(self.kind.folder_name())
    }
}

/// How a frame's path maps to its mask's path below `<mask root>/<kind>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaskLayout {
    /// `<kind>/<frame stem>.png` (FlyingChairs).
    FlatByName,
    /// The frame's path relative to the dataset root, `.png` (FlyingThings3D).
    MirrorRoot,
    /// As `MirrorRoot`, first component tried as `training` then `val` (Sintel).
    MirrorRootTrainingOrVal,
    /// `<training|val>/<frame stem>.png`, `image_2` dropped (KITTI).
    KittiFlat,
}

/// Finds the mask of frame `img` (inside dataset `root`) below `folder` = `<mask root>/<kind>`.
pub fn find_mask(
    layout: MaskLayout,
    root: &Path,
    folder: &Path,
    img: &Path,
) -> Result<PathBuf, DatasetError> {
    let candidates = candidates(layout, root, folder, img);
    if let Some(found) = candidates.iter().find(|p| p.is_file()) {
        return Ok(found.clone());
    }
    let tried: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
    Err(DatasetError::Layout {
        path: img.to_path_buf(),
        problem: format!(
            "no key-point mask for this frame; looked for {}",
            tried.join(", ")
        ),
    })
}

/// The mask paths to try for one frame, in order.
fn candidates(layout: MaskLayout, root: &Path, folder: &Path, img: &Path) -> Vec<PathBuf> {
    let png_name = img
        .with_extension("png")
        .file_name()
        .map(PathBuf::from)
        .unwrap_or_default();
    let rel = img
        .strip_prefix(root)
        .map(|r| r.with_extension("png"))
        .unwrap_or_else(|_| png_name.clone());
    let with_first = |first: &str, rest: &Path| folder.join(first).join(rest);
    match layout {
        MaskLayout::FlatByName => vec![folder.join(&png_name)],
        MaskLayout::MirrorRoot => vec![folder.join(&rel)],
        MaskLayout::MirrorRootTrainingOrVal => {
            let mut comps = rel.components();
            let _first = comps.next();
            let rest: PathBuf = comps.collect();
            vec![with_first("training", &rest), with_first("val", &rest)]
        }
        MaskLayout::KittiFlat => {
            let first = rel.components().next().map(|c| match c {
                Component::Normal(s) => s.to_string_lossy().into_owned(),
                _ => String::new(),
            });
            let mut out = Vec::new();
            if let Some(f) = first.filter(|f| f != "training" && f != "val" && !f.is_empty()) {
                out.push(with_first(&f, &png_name));
            }
            out.push(with_first("training", &png_name));
            out.push(with_first("val", &png_name));
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_paths_are_reproduced() {
        let folder = Path::new("/m/orb");
        let c = candidates(
            MaskLayout::FlatByName,
            Path::new("/d/FC"),
            folder,
            Path::new("/d/FC/data/00001_img1.ppm"),
        );
        assert_eq!(c, vec![PathBuf::from("/m/orb/00001_img1.png")]);
        let c = candidates(
            MaskLayout::MirrorRootTrainingOrVal,
            Path::new("/d/S"),
            folder,
            Path::new("/d/S/training/final/alley_1/frame_0003.png"),
        );
        assert_eq!(
            c[0],
            PathBuf::from("/m/orb/training/final/alley_1/frame_0003.png")
        );
        assert_eq!(
            c[1],
            PathBuf::from("/m/orb/val/final/alley_1/frame_0003.png")
        );
        let c = candidates(
            MaskLayout::KittiFlat,
            Path::new("/d/K"),
            folder,
            Path::new("/d/K/training/image_2/000007_11.png"),
        );
        assert_eq!(c[0], PathBuf::from("/m/orb/training/000007_11.png"));
        let c = candidates(
            MaskLayout::MirrorRoot,
            Path::new("/d/T"),
            folder,
            Path::new("/d/T/frames_cleanpass/TRAIN/A/0000/left/0006.png"),
        );
        assert_eq!(
            c,
            vec![PathBuf::from(
                "/m/orb/frames_cleanpass/TRAIN/A/0000/left/0006.png"
            )]
        );
    }

    #[test]
    fn kinds_parse_their_folder_names() {
        for k in MaskKind::ALL {
            assert_eq!(MaskKind::parse(k.folder_name()), Some(k));
        }
        assert_eq!(MaskKind::parse("gftt"), Some(MaskKind::GoodFeature));
        assert_eq!(MaskKind::parse("harris"), None);
    }
}
