//! The paper's core experiment, end to end, on a fresh machine with no downloads:
//!
//! 1. a synthetic FlyingChairs in the real on-disk layout, and its ORB masks
//!    (`mask/FlyingChairs_release/orb/`, OpenCV-exact ORB);
//! 2. pre-train RAFT (small) with the sequence loss `L_p`;
//! 3. fine-tune two models from that checkpoint for the same steps: RAFT with `L_p` (the
//!    baseline) and FocusRAFT (1x1-conv CCE, point masks) with the mix loss
//!    (`mu = 1, sigma = 0.01, lambda = 1`), its FFE, context FFE and updater loaded from the
//!    pre-trained RAFT;
//! 4. evaluate both on the validation split: Overall EPE, ORB EPE, relative ORB improvement,
//!    `L_c`; pictures and `report.md` in the run folder.
//!
//! The numbers are whatever the run measures; the report states whether the paper's claim
//! (ORB EPE improves, Overall EPE stays competitive) held at this scale.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::config::Config;
use super::data::validation_set;
use super::eval::{markdown_table, predict_sample, EvalReport};
use super::eval_viz::{gt_radius, write_flow_png, write_matches};
use super::model::FlowModel;
use super::trainer::{train, StepRecord, TrainOptions};
use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::{write_chairs, write_chairs_detector_masks, SynthConfig};
use crate::viz::plot::{line_plot, scatter_plot, Plot, Series};

/// The sizes of one demo run.
#[derive(Clone, Copy, Debug)]
pub struct DemoPlan {
    /// Synthetic pairs (about 10% validation).
    pub pairs: usize,
    /// Frame size.
    pub height: usize,
    /// Frame size.
    pub width: usize,
    /// Pre-training steps.
    pub pretrain_steps: usize,
    /// Fine-tuning steps of each model.
    pub finetune_steps: usize,
    /// Pairs per step.
    pub batch_size: usize,
    /// Refinement iterations in training and evaluation.
    pub iters: usize,
}

impl DemoPlan {
    /// The default demo (about 15 minutes on 2 cores).
    pub fn full() -> Self {
        DemoPlan {
            pairs: 400,
            height: 96,
            width: 128,
            pretrain_steps: 400,
            finetune_steps: 200,
            batch_size: 2,
            iters: 6,
        }
    }

    /// `--quick` (about 3 minutes; the CI smoke test).
    pub fn quick() -> Self {
        DemoPlan {
            pairs: 60,
            height: 96,
            width: 128,
            pretrain_steps: 30,
            finetune_steps: 15,
            batch_size: 2,
            iters: 4,
        }
    }
}

/// A config for one stage of the demo.
fn stage_config(
    plan: &DemoPlan,
    data: &Path,
    name: &str,
    model: &str,
    loss: &str,
    steps: usize,
    load: &str,
) -> Config {
    let mut c = Config::default();
    c.global.name = name.into();
    c.train.data_root = data.to_path_buf();
    c.train.num_steps = steps;
    c.train.batch_size = plan.batch_size;
    c.train.image_size = [plan.height, plan.width];
    c.train.loss_type = loss.into();
    c.train.mask_type = "orb".into();
    c.model.name = model.into();
    c.model.small = true;
    c.model.iters = plan.iters;
    c.model.load_module = load.into();
    c.criterion.val_masks = vec!["orb".into()];
    c
}

/// Runs the demo into `out` and returns the path of its report.
pub fn run_demo(out: &Path, plan: &DemoPlan) -> Result<PathBuf> {
    let data = out.join("data");
    let started = std::time::Instant::now();
    println!(
        "[1/5] synthetic FlyingChairs: {} pairs of {}x{} -> {}",
        plan.pairs,
        plan.height,
        plan.width,
        data.display()
    );
    let synth = SynthConfig {
        pairs: plan.pairs,
        height: plan.height,
        width: plan.width,
        seed: 2023,
        val_fraction: 0.1,
    };
    write_chairs(&data, &synth).with_context(|| format!("writing {}", data.display()))?;
    let masks = write_chairs_detector_masks(&data, Detector::Orb)?;
    println!("      ORB masks for {masks} frames");

    let pre = stage_config(
        plan,
        &data,
        "pretrain",
        "raft",
        "EPELoss",
        plan.pretrain_steps,
        "",
    );
    println!("[2/5] pre-train RAFT-small, {} steps", plan.pretrain_steps);
    train(
        &pre,
        &TrainOptions {
            run: &out.join("pretrain"),
            resume: false,
            progress: true,
            max_steps_now: None,
        },
    )?;
    let weights = super::checkpoint::latest(&out.join("pretrain"))?
        .context("pre-training wrote no checkpoint")?
        .join("weights.safetensors");
    let weights = weights.to_string_lossy().to_string();

    let base = stage_config(
        plan,
        &data,
        "raft",
        "raft",
        "EPELoss",
        plan.finetune_steps,
        &weights,
    );
    println!(
        "[3/5] fine-tune RAFT with L_p, {} steps",
        plan.finetune_steps
    );
    let raft_run = train(
        &base,
        &TrainOptions {
            run: &out.join("raft"),
            resume: false,
            progress: true,
            max_steps_now: None,
        },
    )?;
    let focus = stage_config(
        plan,
        &data,
        "focusraft",
        "focusraft",
        "MixLoss",
        plan.finetune_steps,
        &weights,
    );
    println!(
        "[4/5] fine-tune FocusRAFT with the mix loss, {} steps",
        plan.finetune_steps
    );
    let focus_run = train(
        &focus,
        &TrainOptions {
            run: &out.join("focusraft"),
            resume: false,
            progress: true,
            max_steps_now: None,
        },
    )?;

    println!("[5/5] evaluate on the validation split");
    let raft_report = raft_run.validation.context("no validation report")?;
    let focus_report = focus_run.validation.context("no validation report")?;
    let pictures = draw_pictures(
        out,
        &base,
        &focus,
        &raft_run.records,
        &focus_run.records,
        &raft_report,
        &focus_report,
    )?;
    let report = super::demo_report::write_report(
        out,
        plan,
        &raft_report,
        &focus_report,
        &pictures,
        started.elapsed().as_secs_f64(),
    )?;
    print!("{}", markdown_table(&[raft_report, focus_report]));
    println!("report: {}", report.display());
    Ok(report)
}

/// Loss curves, PCA scatter, flow colours and key-point matches of the first validation pair.
fn draw_pictures(
    out: &Path,
    base: &Config,
    focus: &Config,
    raft_steps: &[StepRecord],
    focus_steps: &[StepRecord],
    raft_report: &EvalReport,
    focus_report: &EvalReport,
) -> Result<Vec<(String, String)>> {
    let mut pics = Vec::new();
    let curve = |r: &[StepRecord]| {
        r.iter()
            .map(|s| (s.step as f64, s.loss))
            .collect::<Vec<_>>()
    };
    let (a, b) = (curve(raft_steps), curve(focus_steps));
    let window = crate::viz::smooth::default_window(a.len().max(b.len()));
    line_plot(
        &out.join("loss_curves.png"),
        &Plot {
            title: "training loss",
            x_label: "step",
            y_label: "loss",
            log_y: false,
        },
        &[
            Series::new(&a, [40, 90, 200], "RAFT, L_p").smoothed(window),
            Series::new(&b, [220, 60, 40], "FocusRAFT, L_mix").smoothed(window),
        ],
    )?;
    pics.push((
        "loss_curves.png".into(),
        "training loss per step: RAFT L_p (blue), FocusRAFT L_mix (red); faint: raw, bold: centred moving mean".into(),
    ));
    for (report, file) in [
        (raft_report, "pca_raft.png"),
        (focus_report, "pca_focusraft.png"),
    ] {
        if let Some((kp, rnd)) = &report.pca {
            let kp: Vec<(f64, f64)> = kp.iter().map(|p| (p[0], p[1])).collect();
            let rnd: Vec<(f64, f64)> = rnd.iter().map(|p| (p[0], p[1])).collect();
            let title = format!("{}: PCA of frame-1 features", report.model);
            scatter_plot(
                &out.join(file),
                &Plot {
                    title: &title,
                    x_label: "PC 1",
                    y_label: "PC 2",
                    log_y: false,
                },
                &[
                    Series::new(&rnd, [150, 150, 150], "random points"),
                    Series::new(&kp, [220, 60, 40], "ORB key points"),
                ],
            )?;
            pics.push((
                file.into(),
                format!(
                    "{}: PCA of frame-1 features at ORB key points (red) and random points (grey)",
                    report.model
                ),
            ));
        }
    }
    let set = validation_set(base)?.context("no validation set")?;
    let sample = set.by_detector[0].1.load(0)?;
    let scale = gt_radius(&sample);
    let valid = sample.valid.view();
    write_flow_png(
        &out.join("flow_gt.png"),
        &sample.flow.view(),
        Some(&valid),
        scale,
    )?;
    pics.push((
        "flow_gt.png".into(),
        "ground-truth flow of the first validation pair".into(),
    ));
    for (cfg, run) in [(base, "raft"), (focus, "focusraft")] {
        let model = FlowModel::from_config(cfg)?;
        let weights = super::checkpoint::latest(&out.join(run))?
            .context("no checkpoint")?
            .join("weights.safetensors");
        model.load(&weights, true)?;
        let pred = predict_sample(&model, &sample, cfg.model.iters)?;
        let hw2 = pred.flow.view().permuted_axes([1, 2, 0]);
        write_flow_png(&out.join(format!("flow_{run}.png")), &hw2, None, scale)?;
        pics.push((
            format!("flow_{run}.png"),
            format!("{run}: predicted flow (colour scale of the ground truth)"),
        ));
        write_matches(
            &out.join(format!("matches_{run}.png")),
            &sample,
            &pred.flow.view(),
        )?;
        pics.push((
            format!("matches_{run}.png"),
            format!(
                "{run}: ORB key points, predicted (green) and true (blue) positions in frame 2"
            ),
        ));
    }
    Ok(pics)
}
