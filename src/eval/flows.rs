//! Key-point EPE of any method's flows (`focusflow eval-flows`): predictions read from files
//! named after the dataset's frames, evaluated by [`evaluate_with`], so the figures are
//! aggregated exactly as `focusflow eval` aggregates a model's (the official `evaluate.py`).
//!
//! Names looked for, in this order, each as `.flo`, then KITTI 16-bit `.png`, then `.pfm`
//! (`PRED` is `--pred`):
//!
//! | dataset | ground truth | prediction |
//! |---|---|---|
//! | chairs | `data/NNNNN_flow.flo` | `PRED/NNNNN_flow`, `PRED/NNNNN_img1`, `PRED/NNNNN` |
//! | sintel | `training/flow/<scene>/frame_NNNN.flo` | `PRED/<pass>/<scene>/frame_NNNN`, `PRED/<pass>/<scene>/frameNNNN`, and with one pass also `PRED/<scene>/...` |
//! | kitti | `training/flow_occ/NNNNNN_10.png` | `PRED/NNNNNN_10`, `PRED/flow/NNNNNN_10` |
//!
//! `frameNNNN` is what RAFT's `create_sintel_submission` writes, `PRED/<pass>/<scene>/` the
//! Sintel submission layout; `NNNNNN_10.png` what `create_kitti_submission` writes and
//! `flow/NNNNNN_10.png` the KITTI devkit's submission layout. A prediction's own validity
//! (KITTI png's third channel) is ignored: its stored value is scored.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, ensure, Context, Result};
use ndarray::Array3;

use super::checks::check_pairs;
use super::evaluate::{evaluate_with, EvalReport, PairOutput, Predictor};
use super::flow_masks::{computed_masks, read_masks};
use super::metrics::{keypoint_selection, EpeStats};
use super::sets::ValidationSet;
use super::sets::{EvalDataset, KeypointMean};
use crate::data::datasets::kitti::kitti_2015;
use crate::data::datasets::masks::MaskKind;
use crate::data::datasets::mixed::data_roots;
use crate::data::datasets::sintel::mpi_sintel;
use crate::data::datasets::{chairs::flying_chairs, FlowDataset, PairEntry, Pass, Split};
use crate::data::io::read_flow;

/// What to evaluate: one split (and Sintel pass) against one prediction folder.
#[derive(Clone, Debug)]
pub struct FlowsJob {
    pub dataset: EvalDataset,
    /// The dataset root (`FlyingChairs_release`, `Sintel[-custom]`, `KITTI[-custom]`), or a
    /// folder holding it (as `TRAIN.DATA_ROOT`).
    pub root: PathBuf,
    pub split: Split,
    pub pass: Pass,
    /// Only one Sintel pass is evaluated, so `PRED/<scene>/` (no pass folder) is accepted too.
    pub single_pass: bool,
    /// The prediction folder.
    pub pred: PathBuf,
    /// Detectors whose key-point EPE is reported (none: Overall only).
    pub kinds: Vec<MaskKind>,
    /// Read masks from this mask root (holding `orb/`, `silk/`, ...) instead of computing them.
    pub masks: Option<PathBuf>,
    /// Where computed masks are written (the dataset's mask root, official layout).
    pub mask_out: PathBuf,
    /// Skip (and count) missing or mis-sized predictions instead of failing.
    pub allow_missing: bool,
    /// Method name for the report.
    pub method: String,
    pub progress: bool,
    /// How key-point EPE is averaged over pairs (official: Sintel in batches of 4, counted
    /// over the pairs evaluated, so skipped ones shift the batches).
    pub keypoint_mean: KeypointMean,
}

/// A pair whose prediction was left out under `--allow-missing`.
#[derive(Clone, Debug, PartialEq)]
pub struct Skipped {
    /// The prediction file (the first name looked for when none exists).
    pub file: PathBuf,
    /// `missing`, or `is WxH but the frames are WxH`.
    pub problem: String,
}

/// One pair's figures, a row of the per-image CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageRow {
    pub dataset: String,
    /// Pair index among the evaluated pairs.
    pub index: usize,
    pub frame1: PathBuf,
    pub prediction: PathBuf,
    /// Valid pixels and their mean EPE, 1/3/5-px accuracy and Fl (%).
    pub pixels: u64,
    pub epe: f64,
    pub px1: f64,
    pub px3: f64,
    pub px5: f64,
    pub fl: f64,
    /// Per detector: key points counted and their mean EPE (`None` without key points).
    pub keypoints: BTreeMap<String, (u64, Option<f64>)>,
}

/// The result of one [`FlowsJob`].
#[derive(Clone, Debug)]
pub struct FlowsReport {
    pub report: EvalReport,
    /// Pairs of the split.
    pub listed: usize,
    pub skipped: Vec<Skipped>,
    pub rows: Vec<ImageRow>,
}

/// The prediction files to look for, in order, for pair `e` (see the module doc).
pub fn prediction_candidates(job: &FlowsJob, e: &PairEntry) -> Vec<PathBuf> {
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let (dirs, stems): (Vec<PathBuf>, Vec<String>) = match job.dataset {
        EvalDataset::Chairs => {
            let f = stem(&e.flow);
            let n = f.strip_suffix("_flow").unwrap_or(&f).to_string();
            let stems = vec![format!("{n}_flow"), format!("{n}_img1"), n];
            (vec![job.pred.clone()], stems)
        }
        EvalDataset::Sintel => {
            let scene = e
                .img1
                .parent()
                .and_then(|p| p.file_name())
                .map(PathBuf::from)
                .unwrap_or_default();
            let mut dirs = vec![job.pred.join(job.pass.sintel_folder()).join(&scene)];
            if job.single_pass {
                dirs.push(job.pred.join(&scene));
            }
            let f = stem(&e.img1);
            let num = f.strip_prefix("frame_").unwrap_or(&f);
            (dirs, vec![format!("frame_{num}"), format!("frame{num}")])
        }
        EvalDataset::Kitti => (
            vec![job.pred.clone(), job.pred.join("flow")],
            vec![stem(&e.img1)],
        ),
    };
    let mut out = Vec::new();
    for d in &dirs {
        for s in &stems {
            for ext in ["flo", "png", "pfm"] {
                out.push(d.join(format!("{s}.{ext}")));
            }
        }
    }
    out
}

/// Reads a prediction as `[2, H, W]`, failing naming the file when it is not `h x w` or holds
/// a value that is not finite.
pub fn read_prediction(path: &Path, h: usize, w: usize) -> Result<Array3<f32>> {
    let flow = read_flow(path)?.flow;
    let (fh, fw, _) = flow.dim();
    ensure!(
        (fh, fw) == (h, w),
        "{}: prediction is {fw}x{fh} but the frames are {w}x{h}",
        path.display()
    );
    let bad = flow.iter().filter(|v| !v.is_finite()).count();
    ensure!(
        bad == 0,
        "{}: {bad} values of the prediction are not finite",
        path.display()
    );
    Ok(flow
        .permuted_axes([2, 0, 1])
        .as_standard_layout()
        .to_owned())
}

/// The report's dataset name, as `focusflow eval` names it: `chairs`, `sintel-clean`,
/// `sintel-final`, `kitti`, with `-train` for the train split.
pub fn dataset_name(job: &FlowsJob) -> String {
    let mut name = match job.dataset {
        EvalDataset::Chairs => "chairs".to_string(),
        EvalDataset::Sintel => format!("sintel-{}", job.pass.sintel_folder()),
        EvalDataset::Kitti => "kitti".to_string(),
    };
    if job.split == Split::Train {
        name += "-train";
    }
    name
}

/// The dataset's pairs of the job's split, checked (frames of a pair of one size).
pub fn list_pairs(job: &FlowsJob) -> Result<FlowDataset> {
    let roots = data_roots(&job.root);
    let inside = |p: Option<PathBuf>| p.filter(|p| p.is_dir()).unwrap_or_else(|| job.root.clone());
    let listed = match job.dataset {
        EvalDataset::Chairs => flying_chairs(&job.root, job.split),
        EvalDataset::Sintel => mpi_sintel(&inside(roots.sintel), job.pass, job.split),
        EvalDataset::Kitti => kitti_2015(&inside(roots.kitti), job.split),
    };
    let set = listed.map_err(|e| {
        anyhow!("{e}; fix: --root must be the dataset in its official layout (see docs/eval.md)")
    })?;
    ensure!(
        !set.is_empty(),
        "{}: no pair of the {} split found",
        set.root.display(),
        job.split.folder()
    );
    check_pairs(&set)?;
    Ok(set)
}

/// Finds every pair's prediction and checks its size (the whole file is decoded, so a corrupt
/// file fails here, before any figure is computed). Returns the pairs kept with their files.
fn find_predictions(
    job: &FlowsJob,
    set: &FlowDataset,
) -> Result<(Vec<usize>, Vec<PathBuf>, Vec<Skipped>)> {
    let (mut keep, mut files, mut skipped) = (Vec::new(), Vec::new(), Vec::new());
    for (i, e) in set.entries.iter().enumerate() {
        let cands = prediction_candidates(job, e);
        let Some(file) = cands.iter().find(|p| p.is_file()).cloned() else {
            let file = cands[0].clone();
            if !job.allow_missing {
                let missing = set
                    .entries
                    .iter()
                    .filter(|e| !prediction_candidates(job, e).iter().any(|p| p.is_file()))
                    .count();
                bail!(
                    "{}: prediction missing for frame {} (also looked for {} other names, see \
                     docs/eval.md); {missing} of {} predictions are missing; pass \
                     --allow-missing to evaluate the others",
                    file.display(),
                    e.img1.display(),
                    cands.len() - 1,
                    set.len()
                );
            }
            skipped.push(Skipped {
                file,
                problem: "missing".into(),
            });
            continue;
        };
        let (w, h) = image::image_dimensions(&e.img1)
            .with_context(|| format!("reading the size of {}", e.img1.display()))?;
        let (fh, fw, _) = read_flow(&file)?.flow.dim();
        if (fh, fw) != (h as usize, w as usize) {
            let problem = format!("is {fw}x{fh} but the frames are {w}x{h}");
            if !job.allow_missing {
                bail!(
                    "{}: prediction {problem} ({}); pass --allow-missing to skip it",
                    file.display(),
                    e.img1.display()
                );
            }
            skipped.push(Skipped { file, problem });
            continue;
        }
        keep.push(i);
        files.push(file);
    }
    Ok((keep, files, skipped))
}

/// Evaluates the predictions of `job` (see the module doc).
pub fn evaluate_flows(job: &FlowsJob) -> Result<FlowsReport> {
    let name = &dataset_name(job);
    let mut base = list_pairs(job)?;
    let listed = base.len();
    let (keep, files, skipped) = find_predictions(job, &base)?;
    ensure!(
        !keep.is_empty(),
        "{}: none of the {listed} predictions was found or had the frames' size",
        job.pred.display()
    );
    base.entries = keep.iter().map(|&i| base.entries[i].clone()).collect();
    let mut by_detector = Vec::new();
    for &kind in &job.kinds {
        let with = match &job.masks {
            Some(root) => read_masks(&base, job.dataset, kind, root)?,
            None => computed_masks(&base, job.dataset, kind, &job.mask_out, job.progress)?,
        };
        by_detector.push((kind.folder_name().to_string(), with));
    }
    if by_detector.is_empty() {
        by_detector.push(("none".to_string(), base.clone()));
    }
    let first = by_detector[0].0.clone();
    let set = ValidationSet {
        name: name.to_string(),
        by_detector,
        sparse: base.sparse,
        keypoint_batch: job.keypoint_mean.batch(job.dataset),
    };
    let net = Predictor {
        name: &job.method,
        uses_mask: false,
    };
    // A plain predictor is asked once per pair, in order (`evaluate_with`); `visit` checks it.
    let next = Cell::new(0usize);
    let mut rows: Vec<ImageRow> = Vec::new();
    let mut report = evaluate_with(
        &set,
        net,
        job.progress,
        |s| {
            let i = next.get();
            next.set(i + 1);
            let file = files.get(i).context("more pairs than predictions")?;
            let (h, w, _) = s.img1.dim();
            Ok(PairOutput {
                flow: read_prediction(file, h, w)?,
                features: Array3::zeros((1, h.div_ceil(8), w.div_ceil(8))),
            })
        },
        |i, det, s, out| {
            ensure!(
                next.get() == i + 1,
                "pair {i} was scored with prediction {}",
                next.get().saturating_sub(1)
            );
            let gt = s.flow.view().permuted_axes([2, 0, 1]);
            if det == first {
                let mut st = EpeStats::default();
                st.add(out.flow.view(), gt, s.valid.view());
                let sm = st.summary();
                rows.push(ImageRow {
                    dataset: name.to_string(),
                    index: i,
                    frame1: base.entries[i].img1.clone(),
                    prediction: files[i].clone(),
                    pixels: st.count,
                    epe: sm.map_or(f64::NAN, |m| m.epe),
                    px1: sm.map_or(f64::NAN, |m| m.px1),
                    px3: sm.map_or(f64::NAN, |m| m.px3),
                    px5: sm.map_or(f64::NAN, |m| m.px5),
                    fl: sm.map_or(f64::NAN, |m| m.fl_all),
                    keypoints: BTreeMap::new(),
                });
            }
            if let (Some(mask), Some(row)) = (&s.mask1, rows.last_mut()) {
                let sel = keypoint_selection(s.valid.view(), mask.mapv(f32::from).view());
                let mut st = EpeStats::default();
                st.add(out.flow.view(), gt, sel.view());
                let epe = st.summary().map(|m| m.epe);
                row.keypoints.insert(det.to_string(), (st.count, epe));
            }
            Ok(())
        },
    )?;
    report.lc = None;
    report.pca = None;
    Ok(FlowsReport {
        report,
        listed,
        skipped,
        rows,
    })
}

/// The per-image CSV of `rows` (detector columns from `detectors`): paths as given, quoted.
pub fn per_image_csv(rows: &[ImageRow], detectors: &[String]) -> String {
    let mut s = String::from("dataset,index,frame1,prediction,pixels,epe,px1,px3,px5,fl");
    for d in detectors {
        s += &format!(",{d}_points,{d}_epe");
    }
    s.push('\n');
    let q = |p: &Path| format!("\"{}\"", p.display().to_string().replace('"', "\"\""));
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6}",
            r.dataset,
            r.index,
            q(&r.frame1),
            q(&r.prediction),
            r.pixels,
            r.epe,
            r.px1,
            r.px3,
            r.px5,
            r.fl
        );
        for d in detectors {
            match r.keypoints.get(d) {
                Some((n, Some(e))) => s += &format!(",{n},{e:.6}"),
                Some((n, None)) => s += &format!(",{n},"),
                None => s += ",,",
            }
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
#[path = "flows_tests.rs"]
mod tests;
