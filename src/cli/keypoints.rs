//! `focusflow keypoints`: detect key points as OpenCV 4.7 would and write FocusFlow's input masks.
//!
//! ```text
//! focusflow keypoints --detector orb --input frame.png --out masks/ --json
//! focusflow keypoints --detector gftt --dataset sintel --root datasets/Sintel --out mask
//! ```
//! For every image, `OUT/<stem>.png` (uint8, 0 or 255 at `(int(y), int(x))` of every point) and,
//! with `--json`, `OUT/<stem>.json`: `[[x, y, response, size], ...]` in OpenCV's order. With
//! `--dataset`, the whole official tree `OUT/<dataset>/<orb|sift|goodfeature>/...` is written
//! (see `focusflow::data::keypoints::tree`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::data::keypoints::detect::detect;
use crate::data::keypoints::gray::{load_gray, GrayMode};
use crate::data::keypoints::mask::points_to_mask;
use crate::data::keypoints::tree::{dataset_jobs, dataset_root_below, Dataset, Job};

pub use crate::data::keypoints::detect::Detector;

/// How the gray image is obtained (see `focusflow::data::keypoints::gray`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GrayArg {
    /// `cv.imread(path, 0)` as the paper's script (formula by file type).
    Imread,
    /// `cv.cvtColor(cv.imread(path), cv.COLOR_BGR2GRAY)`.
    Cvtcolor,
}

/// Arguments of `focusflow keypoints`.
#[derive(Args, Debug)]
pub struct KeypointsArgs {
    /// Which detector to run.
    #[arg(long, value_enum)]
    pub detector: Detector,
    /// An image file, or a folder whose images (png, ppm, pgm, jpg) are all processed.
    #[arg(long, required_unless_present = "dataset", conflicts_with = "dataset")]
    pub input: Option<PathBuf>,
    /// Output folder (the mask root with `--dataset`).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write `<stem>.json` with `[x, y, response, size]` per point.
    #[arg(long)]
    pub json: bool,
    /// Grayscale conversion to reproduce.
    #[arg(long, value_enum, default_value = "imread")]
    pub gray: GrayArg,
    /// Write the official mask tree of this dataset.
    #[arg(long, value_enum, requires = "root")]
    pub dataset: Option<Dataset>,
    /// Dataset root for `--dataset`: the dataset folder itself (for chairs, `FlyingChairs_release`).
    #[arg(long)]
    pub root: Option<PathBuf>,
}

/// Image files of a folder, sorted.
fn images_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = ["png", "ppm", "pgm", "pnm", "jpg", "jpeg"]
        .iter()
        .flat_map(|e| crate::data::keypoints::tree::files_with_ext(dir, e))
        .collect();
    v.sort();
    v
}

/// Reads one frame, detects, writes its mask (and JSON) at `mask_path`.
fn process(job: &Job, out: &Path, args: &KeypointsArgs, mode: GrayMode) -> anyhow::Result<()> {
    let img = load_gray(&job.image, mode)?;
    let pts = detect(args.detector, &img)
        .with_context(|| format!("detecting key points in {}", job.image.display()))?;
    let (h, w) = img.dim();
    let mask = points_to_mask(&pts, h, w);
    let path = out.join(&job.mask);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let buf = image::GrayImage::from_raw(w as u32, h as u32, mask.into_raw_vec_and_offset().0)
        .context("mask buffer size")?;
    buf.save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    if args.json {
        let rows: Vec<[f32; 4]> = pts.iter().map(|p| [p.x, p.y, p.response, p.size]).collect();
        let jpath = path.with_extension("json");
        std::fs::write(&jpath, serde_json::to_string(&rows)?)
            .with_context(|| format!("writing {}", jpath.display()))?;
    }
    Ok(())
}

/// Runs `focusflow keypoints`.
pub fn run(args: &KeypointsArgs) -> anyhow::Result<()> {
    let mode = match args.gray {
        GrayArg::Imread => GrayMode::Imread,
        GrayArg::Cvtcolor => GrayMode::CvtColor,
    };
    let (jobs, out) = match (&args.dataset, &args.root, &args.input) {
        (Some(ds), Some(root), _) => {
            let name = format!("{ds:?}").to_lowercase();
            let jobs = dataset_jobs(*ds, root, args.detector.mask_type());
            if jobs.is_empty() {
                let hint = dataset_root_below(*ds, root).map_or(String::new(), |inner| {
                    format!("; --root is the dataset folder itself: {}", inner.display())
                });
                bail!(
                    "no {name} frames found under {} (official layout expected){hint}",
                    root.display()
                );
            }
            (jobs, args.out.join(ds.mask_folder()))
        }
        (_, _, Some(input)) => {
            let files = if input.is_dir() {
                let v = images_in(input);
                if v.is_empty() {
                    bail!(
                        "no images (png, ppm, pgm, jpg) in folder {}",
                        input.display()
                    );
                }
                v
            } else if input.is_file() {
                vec![input.clone()]
            } else {
                bail!("input {} does not exist", input.display());
            };
            let jobs = files
                .into_iter()
                .map(|image| {
                    let stem = image.file_stem().unwrap_or_default().to_string_lossy();
                    let mask = PathBuf::from(format!("{stem}.png"));
                    Job { image, mask }
                })
                .collect();
            (jobs, args.out.clone())
        }
        _ => bail!("give --input FILE|DIR, or --dataset with --root"),
    };
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed_precise} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let result: anyhow::Result<()> = jobs.par_iter().try_for_each(|job| {
        process(job, &out, args, mode)?;
        bar.inc(1);
        Ok(())
    });
    bar.finish_and_clear();
    result?;
    eprintln!("{} masks written under {}", jobs.len(), out.display());
    Ok(())
}
