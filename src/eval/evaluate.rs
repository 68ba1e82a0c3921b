//! Evaluation as the paper reports it: Overall EPE, key-point EPE per detector and `L_c` on a
//! validation split (the official `evaluate.validate_chairs`: one pair at a time, the last
//! prediction, per-pixel means over the whole split).

use std::collections::BTreeMap;

use anyhow::Result;
use ndarray::Array3;
use serde::{Deserialize, Serialize};

use super::metrics::{centroid_distance, keypoint_selection, BatchMean, EpeStats, EpeSummary};
use super::sets::{EvalDataset, ValidationSet};
use crate::data::datasets::Sample;

/// 2-D PCA projections of key-point features and of random-point features.
pub type PcaPoints = (Vec<[f64; 2]>, Vec<[f64; 2]>);

/// The figures of one validation run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    /// Dataset name (`chairs`, `sintel-clean`, `kitti`, ...).
    pub dataset: String,
    /// Model name.
    pub model: String,
    /// Pairs evaluated.
    pub pairs: usize,
    /// The paper's Overall EPE: per pixel over the split (Chairs, Sintel) or the mean of
    /// per-image means (KITTI), as the official `evaluate.py`.
    pub overall_epe: f64,
    /// The paper's key-point EPE per detector: the mean of per-image means over the images
    /// with at least one key point (official `mepe_list`), or with
    /// [`ValidationSet::keypoint_batch`] > 1 the mean over batches of pairs
    /// ([`BatchMean`], official Sintel).
    pub keypoint_epe: BTreeMap<String, f64>,
    /// KITTI's Fl-all (%), over all valid pixels of the split; `None` for dense datasets.
    pub fl_all: Option<f64>,
    /// Every statistic over all valid pixels (both aggregations, 1/3/5-px accuracy).
    pub overall: EpeSummary,
    /// Every statistic at each detector's key points.
    pub keypoints: BTreeMap<String, EpeSummary>,
    /// Mean `L_c` over the pairs (first detector's key points vs as many random points).
    pub lc: Option<f64>,
    /// PCA-2D of the first pair's key-point and random-point features (for a scatter plot).
    pub pca: Option<PcaPoints>,
}

impl EvalReport {
    /// A report (of 40 chairs pairs) with the given Overall and ORB EPE, and summaries of one
    /// zero-error pixel as placeholders: for tests of what reads reports.
    #[cfg(test)]
    pub fn with_epe(overall: f64, orb: f64) -> EvalReport {
        let mut s = EpeStats::default();
        let gt = Array3::<f32>::zeros((2, 1, 1));
        s.add(
            gt.view(),
            gt.view(),
            ndarray::Array2::from_elem((1, 1), true).view(),
        );
        let summary = s.summary().expect("one pixel added");
        EvalReport {
            dataset: "chairs".into(),
            model: "m".into(),
            pairs: 40,
            overall_epe: overall,
            keypoint_epe: [("orb".to_string(), orb)].into(),
            fl_all: None,
            overall: summary,
            keypoints: [("orb".to_string(), summary)].into(),
            lc: Some(0.5),
            pca: None,
        }
    }

    /// `overall EPE 1.234  orb EPE 0.987  L_c 0.42`.
    pub fn one_line(&self) -> String {
        let mut s = format!("overall EPE {:.3}", self.overall_epe);
        if let Some(f) = self.fl_all {
            s += &format!("  Fl-all {f:.2}%");
        }
        for (k, v) in &self.keypoint_epe {
            s += &format!("  {k} EPE {v:.3}");
        }
        if let Some(lc) = self.lc {
            s += &format!("  L_c {lc:.3}");
        }
        s
    }
}

/// A pair's prediction (`[2, H, W]`) and frame-1 features (`[C, H/8, W/8]`).
pub struct PairOutput {
    /// Final flow prediction.
    pub flow: Array3<f32>,
    /// Encoder features of frame 1.
    pub features: Array3<f32>,
}

/// The official evaluation's refinement iterations (`ff-raft/evaluate.py`: `raft_iters=12` in
/// `validate_chairs`, 32 in `validate_sintel` and `validate_kitti`; MODEL.ITERS is the
/// training setting).
pub fn official_iters(dataset: EvalDataset) -> usize {
    match dataset {
        EvalDataset::Chairs => 12,
        EvalDataset::Sintel | EvalDataset::Kitti => 32,
    }
}

/// The zero-flow predictor on `set` (its Overall EPE is the mean ground-truth magnitude): the
/// floor every trained model must beat. `L_c` and PCA are left out (no features).
pub fn zero_flow_report(set: &ValidationSet) -> Result<EvalReport> {
    let net = Predictor {
        name: "zero flow",
        uses_mask: false,
    };
    let mut report = evaluate_with(
        set,
        net,
        false,
        |s| {
            let (h, w, _) = s.img1.dim();
            Ok(PairOutput {
                flow: Array3::zeros((2, h, w)),
                features: Array3::zeros((1, h.div_ceil(8), w.div_ceil(8))),
            })
        },
        |_, _, _, _| Ok(()),
    )?;
    report.lc = None;
    report.pca = None;
    Ok(report)
}

/// What [`evaluate_with`] needs to know of the network besides its predictions.
#[derive(Clone, Copy, Debug)]
pub struct Predictor<'a> {
    /// Model name for the report.
    pub name: &'a str,
    /// A FocusFlow model: its prediction depends on the mask, so it runs once per detector.
    pub uses_mask: bool,
}

/// Evaluates `predict` on every pair of `set`. A FocusFlow model is run once per detector (its
/// input mask changes the prediction; Overall EPE and `L_c` come from the first detector's
/// run); a plain model is run once per pair. `visit(pair, detector, sample, output)` sees every
/// prediction (to draw pictures).
pub fn evaluate_with<P, V>(
    set: &ValidationSet,
    net: Predictor,
    progress: bool,
    mut predict: P,
    mut visit: V,
) -> Result<EvalReport>
where
    P: FnMut(&Sample) -> Result<PairOutput>,
    V: FnMut(usize, &str, &Sample, &PairOutput) -> Result<()>,
{
    let mut overall = EpeStats::default();
    let mut keypoints: BTreeMap<String, EpeStats> = BTreeMap::new();
    let mut batched: BTreeMap<String, BatchMean> = BTreeMap::new();
    let (mut lc_sum, mut lc_n) = (0.0, 0usize);
    let mut pca = None;
    let pairs = set.by_detector.first().map_or(0, |(_, d)| d.len());
    let bar = if progress {
        indicatif::ProgressBar::new(pairs as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    for i in 0..pairs {
        let mut shared: Option<PairOutput> = None;
        for (k, (detector, data)) in set.by_detector.iter().enumerate() {
            let sample = data.load(i)?;
            let out = match (&shared, net.uses_mask) {
                (Some(o), false) => PairOutput {
                    flow: o.flow.clone(),
                    features: o.features.clone(),
                },
                _ => predict(&sample)?,
            };
            visit(i, detector, &sample, &out)?;
            let gt = sample.flow.view().permuted_axes([2, 0, 1]);
            if k == 0 {
                overall.add(out.flow.view(), gt, sample.valid.view());
            }
            if let Some(mask) = &sample.mask1 {
                let m = mask.mapv(f32::from);
                let sel = keypoint_selection(sample.valid.view(), m.view());
                // one pair's statistics merged: the same sums as adding to the total directly
                let mut pair = EpeStats::default();
                pair.add(out.flow.view(), gt, sel.view());
                keypoints.entry(detector.clone()).or_default().merge(&pair);
                batched
                    .entry(detector.clone())
                    .or_insert_with(|| BatchMean::new(set.keypoint_batch))
                    .push(pair.sum, pair.count);
                if k == 0 {
                    if let Some(c) = centroid_distance(out.features.view(), m.view(), i as u64) {
                        lc_sum += c.distance;
                        lc_n += 1;
                        pca.get_or_insert((c.keypoints_2d, c.random_2d));
                    }
                }
            }
            shared.get_or_insert(out);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let overall = overall
        .summary()
        .ok_or_else(|| anyhow::anyhow!("{}: no valid pixel to evaluate", set.name))?;
    let keypoints: BTreeMap<String, EpeSummary> = keypoints
        .into_iter()
        .filter_map(|(k, v)| v.summary().map(|s| (k, s)))
        .collect();
    Ok(EvalReport {
        dataset: set.name.clone(),
        model: net.name.to_string(),
        pairs,
        overall_epe: if set.sparse {
            overall.epe_image_mean
        } else {
            overall.epe
        },
        keypoint_epe: if set.keypoint_batch > 1 {
            batched
                .into_iter()
                .filter_map(|(k, b)| b.finish().map(|m| (k, m)))
                .collect()
        } else {
            keypoints
                .iter()
                .map(|(k, v)| (k.clone(), v.epe_image_mean))
                .collect()
        },
        fl_all: set.sparse.then_some(overall.fl_all),
        overall,
        keypoints,
        lc: (lc_n > 0).then(|| lc_sum / lc_n as f64),
        pca,
    })
}

/// A markdown table of reports: one row per model and dataset, Overall (and Fl-all when a
/// report has it), each detector's key-point EPE, then `L_c`.
pub fn markdown_table(reports: &[EvalReport]) -> String {
    let detectors: Vec<String> = reports
        .iter()
        .flat_map(|r| r.keypoint_epe.keys().cloned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let with_fl = reports.iter().any(|r| r.fl_all.is_some());
    let mut s = String::from("| model | dataset | Overall EPE |");
    if with_fl {
        s += " Fl-all (%) |";
    }
    for d in &detectors {
        s += &format!(" {} EPE |", d.to_uppercase());
    }
    s += " L_c |\n|---|---|---|";
    s += &"---|".repeat(detectors.len() + 1 + usize::from(with_fl));
    s.push('\n');
    let cell = |v: Option<f64>, digits: usize| match v {
        Some(v) => format!(" {v:.digits$} |"),
        None => " - |".to_string(),
    };
    for r in reports {
        s += &format!("| {} | {} | {:.3} |", r.model, r.dataset, r.overall_epe);
        if with_fl {
            s += &cell(r.fl_all, 2);
        }
        for d in &detectors {
            s += &cell(r.keypoint_epe.get(d).copied(), 3);
        }
        s += &cell(r.lc, 3);
        s.push('\n');
    }
    s
}
