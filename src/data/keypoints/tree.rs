//! The official mask tree: which frames of each dataset get a mask, and where it goes.
//!
//! Layouts follow the official `core/datasets.py` (which reads the masks) and
//! `scripts/maskGenerate.py` (which writes them), for a mask root `OUT/<dataset>`:
//!
//! | dataset  | frames under `--root R`                                  | mask                                  |
//! |----------|----------------------------------------------------------|---------------------------------------|
//! | `chairs` | `R/data/*.ppm`                                           | `<type>/<stem>.png`                   |
//! | `sintel` | `R/{training,testing}/{clean,final}/<scene>/*.png`       | `<type>/<split>/<pass>/<scene>/…png`  |
//! | `kitti`  | `R/{training,testing}/image_2/*.png`                     | `<type>/<split>/<stem>.png`           |
//! | `things` | `R/frames_{clean,final}pass/{TRAIN,TEST}/{A,B,C}/<seq>/{left,right}/*.png` | `<type>/<same path>` |
//!
//! `<type>` is the official `MASK_TYPE`: `orb`, `sift` or `goodfeature`. (The official generator
//! forgot the `<type>` folder for FlyingChairs; its dataset reader expects it, as here.)

use std::path::{Path, PathBuf};

/// The four datasets the paper trains and evaluates on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Dataset {
    /// FlyingChairs (`FlyingChairs_release`).
    Chairs,
    /// MPI Sintel.
    Sintel,
    /// KITTI 2015.
    Kitti,
    /// FlyingThings3D.
    Things,
}

/// One frame to process: its path and its mask path relative to the mask root.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    /// The input frame.
    pub image: PathBuf,
    /// `<type>/…/<stem>.png`, relative to `OUT/<dataset>`.
    pub mask: PathBuf,
}

/// Sorted sub-directories of `dir` (none when it does not exist).
fn subdirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Sorted files of `dir` with extension `ext` (case-insensitive).
pub fn files_with_ext(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file()
                        && p.extension()
                            .and_then(|e| e.to_str())
                            .is_some_and(|e| e.eq_ignore_ascii_case(ext))
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Adds a job for every `ext` file in `dir`, its mask under `rel`.
fn add_dir(jobs: &mut Vec<Job>, dir: &Path, ext: &str, rel: &Path) {
    for image in files_with_ext(dir, ext) {
        let stem = image.file_stem().unwrap_or_default().to_string_lossy();
        let mask = rel.join(format!("{stem}.png"));
        jobs.push(Job { image, mask });
    }
}

impl Dataset {
    /// The folder of this dataset's masks under the mask root, as the official `train.py`
    /// names them (`data/mask/FlyingChairs_release`, `data/mask/Sintel-custom`, ...).
    pub fn mask_folder(self) -> &'static str {
        match self {
            Dataset::Chairs => "FlyingChairs_release",
            Dataset::Sintel => "Sintel-custom",
            Dataset::Kitti => "KITTI-custom",
            Dataset::Things => "FlyingThings3D",
        }
    }
}

/// The first subfolder of `dir` that holds frames of `dataset`: where `--root` was meant to
/// point when it names the folder above the dataset (as `TRAIN.DATA_ROOT` and `synth --out` do).
pub fn dataset_root_below(dataset: Dataset, dir: &Path) -> Option<PathBuf> {
    subdirs(dir)
        .into_iter()
        .find(|d| !dataset_jobs(dataset, d, "").is_empty())
}

/// Every frame of `dataset` under `root`, with its mask path for mask type `mask_type`.
pub fn dataset_jobs(dataset: Dataset, root: &Path, mask_type: &str) -> Vec<Job> {
    let t = Path::new(mask_type);
    let mut jobs = Vec::new();
    match dataset {
        Dataset::Chairs => add_dir(&mut jobs, &root.join("data"), "ppm", t),
        Dataset::Sintel => {
            for split in ["training", "testing"] {
                for pass in ["clean", "final"] {
                    for scene in subdirs(&root.join(split).join(pass)) {
                        let name = scene.file_name().unwrap_or_default();
                        add_dir(
                            &mut jobs,
                            &scene,
                            "png",
                            &t.join(split).join(pass).join(name),
                        );
                    }
                }
            }
        }
        Dataset::Kitti => {
            for split in ["training", "testing"] {
                let dir = root.join(split).join("image_2");
                add_dir(&mut jobs, &dir, "png", &t.join(split));
            }
        }
        Dataset::Things => {
            for pass in ["frames_cleanpass", "frames_finalpass"] {
                for split in ["TRAIN", "TEST"] {
                    for class in ["A", "B", "C"] {
                        let base = Path::new(pass).join(split).join(class);
                        for seq in subdirs(&root.join(&base)) {
                            let name = seq.file_name().unwrap_or_default();
                            for view in ["left", "right"] {
                                let rel = base.join(name).join(view);
                                add_dir(&mut jobs, &seq.join(view), "png", &t.join(&rel));
                            }
                        }
                    }
                }
            }
        }
    }
    jobs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sintel_and_chairs_layouts() {
        let root = std::env::temp_dir().join(format!("ff_tree_{}", std::process::id()));
        let scene = root.join("sintel/training/final/alley_1");
        std::fs::create_dir_all(&scene).unwrap();
        std::fs::write(scene.join("frame_0002.png"), b"").unwrap();
        std::fs::write(scene.join("frame_0001.png"), b"").unwrap();
        std::fs::write(scene.join("notes.txt"), b"").unwrap();
        let jobs = dataset_jobs(Dataset::Sintel, &root.join("sintel"), "orb");
        let masks: Vec<PathBuf> = jobs.iter().map(|j| j.mask.clone()).collect();
        assert_eq!(
            masks,
            vec![
                PathBuf::from("orb/training/final/alley_1/frame_0001.png"),
                PathBuf::from("orb/training/final/alley_1/frame_0002.png"),
            ]
        );
        std::fs::create_dir_all(root.join("chairs/data")).unwrap();
        std::fs::write(root.join("chairs/data/00001_img1.ppm"), b"").unwrap();
        let jobs = dataset_jobs(Dataset::Chairs, &root.join("chairs"), "goodfeature");
        assert_eq!(jobs[0].mask, PathBuf::from("goodfeature/00001_img1.png"));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
