//! The demo's pictures: training curves (with a panel zoomed on the fine-tunes), a bar chart of
//! the result, flow colours, key-point errors and PCA scatter plots of the first validation
//! pair.

use std::path::Path;

use anyhow::{Context, Result};

use super::demo_plan::{DemoResults, FINETUNED};
use crate::eval::sets::ValidationSet;
use crate::eval::viz::{gt_radius, write_keypoint_errors};
use crate::train::model::FlowModel;
use crate::train::predict::predict_sample;
use crate::viz::bar::{bar_chart, Bar, BarGroup, BarSeries};
use crate::viz::flow_png::write_flow_png;
use crate::viz::plot::{line_plot_with_zoom, scatter_plot, Plot, Series, Zoom};
use crate::viz::smooth::default_window;

/// Colours of the rows: pre-trained RAFT, RAFT L_p, FocusRAFT L_mix.
const COLOURS: [[u8; 3]; 3] = [[120, 120, 120], [40, 90, 200], [220, 60, 40]];

/// A picture file and its caption.
pub type Picture = (String, String);

/// The short chart label of run `i` of [`super::demo_plan::demo_runs`].
fn short_label(i: usize) -> &'static str {
    ["RAFT pre-trained", "RAFT L_p", "FocusRAFT L_mix"][i]
}

/// The label of run `i` of [`super::demo_plan::demo_runs`].
pub fn row_label(i: usize) -> &'static str {
    match i {
        0 => "RAFT pre-trained",
        i => FINETUNED[i - 1],
    }
}

/// Draws every picture into `out`; returns them with captions.
pub fn draw(out: &Path, results: &DemoResults, set: &ValidationSet) -> Result<Vec<Picture>> {
    let mut pics = vec![curves(out, results)?, bars(out, results)?];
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
    for (i, (spec, result)) in results.runs.iter().enumerate() {
        let model = FlowModel::from_config(&spec.config)?;
        let weights = crate::train::checkpoint::latest(&result.dir)?
            .with_context(|| format!("{} has no checkpoint", result.dir.display()))?
            .join("weights.safetensors");
        model.load(&weights, true)?;
        let iters = spec.config.criterion.val_iters.max(1);
        let pred = predict_sample(&model, &sample, iters)?;
        let hw2 = pred.flow.view().permuted_axes([1, 2, 0]);
        let name = &spec.name;
        write_flow_png(&out.join(format!("flow_{name}.png")), &hw2, None, scale)?;
        pics.push((
            format!("flow_{name}.png"),
            format!(
                "{}: predicted flow (colour scale of the ground truth)",
                row_label(i)
            ),
        ));
        let file = format!("keypoint_errors_{name}.png");
        let title = format!("{}: end-point error at ORB key points", short_label(i));
        let drawn = write_keypoint_errors(&out.join(&file), &sample, &pred.flow.view(), &title)?;
        let which = if drawn.shown < drawn.total {
            format!("{} of its {}", drawn.shown, drawn.total)
        } else {
            format!("all {}", drawn.total)
        };
        pics.push((
            file,
            format!(
                "{}: frame 1 of the first validation pair, {which} ORB key points coloured by \
                 the end-point error of the predicted flow there (px, colour bar)",
                row_label(i)
            ),
        ));
        if i > 0 {
            pics.extend(pca(out, name, row_label(i), &result.report)?);
        }
    }
    Ok(pics)
}

/// Batch EPE per training step of every run; the fine-tunes continue the pre-training's axis.
fn curves(out: &Path, results: &DemoResults) -> Result<Picture> {
    let offset = results.runs[0].1.records.len() as f64;
    let points: Vec<Vec<(f64, f64)>> = results
        .runs
        .iter()
        .enumerate()
        .map(|(i, (_, r))| {
            let start = if i == 0 { 0.0 } else { offset };
            r.records
                .iter()
                .map(|s| (start + s.step as f64, s.epe))
                .collect()
        })
        .collect();
    let series: Vec<Series> = points
        .iter()
        .enumerate()
        .map(|(i, p)| Series::new(p, COLOURS[i], short_label(i)).smoothed(default_window(p.len())))
        .collect();
    // a second panel shows the fine-tunes on their own scale, from a little before they start
    // (where the pre-training's curve leads in)
    let tune = points[1..].iter().map(Vec::len).max().unwrap_or(0) as f64;
    let zoom = Zoom {
        x: (offset - 0.15 * tune).max(0.0)..offset + tune.max(1.0),
        title: "fine-tuning steps (moving means)",
        x_label: "step",
    };
    line_plot_with_zoom(
        &out.join("training_curves.png"),
        &Plot {
            title: "training EPE per step (batch of 2, augmented)",
            x_label: "step (fine-tuning continues from the pre-training's last step)",
            y_label: "end-point error (px)",
            log_y: true,
        },
        &series,
        &zoom,
    )?;
    Ok((
        "training_curves.png".into(),
        "end-point error of each training batch; faint: per step, bold: centred moving mean; \
         right: the fine-tuning steps (shaded on the left) on their own scale"
            .into(),
    ))
}

/// Overall and ORB EPE of every row, the zero-flow predictor first.
fn bars(out: &Path, results: &DemoResults) -> Result<Picture> {
    let orb = |r: &crate::eval::evaluate::EvalReport| {
        r.keypoint_epe.get("orb").copied().unwrap_or(f64::NAN)
    };
    let reports: Vec<_> = std::iter::once(&results.zero)
        .chain(results.runs.iter().map(|(_, r)| &r.report))
        .collect();
    let overall: Vec<Bar> = reports
        .iter()
        .map(|r| Bar {
            mean: r.overall_epe,
            spread: 0.0,
        })
        .collect();
    let keypoint: Vec<Bar> = reports
        .iter()
        .map(|r| Bar {
            mean: orb(r),
            spread: 0.0,
        })
        .collect();
    let mut series = vec![BarSeries {
        label: "zero flow",
        color: [200, 200, 200],
    }];
    series.extend((0..results.runs.len()).map(|i| BarSeries {
        label: short_label(i),
        color: COLOURS[i],
    }));
    bar_chart(
        &out.join("result_bars.png"),
        &Plot {
            title: "validation end-point error (one seed)",
            x_label: "",
            y_label: "EPE (px)",
            log_y: false,
        },
        &series,
        &[
            BarGroup {
                category: "Overall EPE",
                bars: &overall,
            },
            BarGroup {
                category: "ORB key-point EPE",
                bars: &keypoint,
            },
        ],
    )?;
    Ok((
        "result_bars.png".into(),
        "Overall and ORB key-point EPE on the validation split".into(),
    ))
}

/// The PCA scatter of one model's frame-1 features (key points against random points).
fn pca(
    out: &Path,
    name: &str,
    label: &str,
    report: &crate::eval::evaluate::EvalReport,
) -> Result<Vec<Picture>> {
    let Some((kp, rnd)) = &report.pca else {
        return Ok(Vec::new());
    };
    let kp: Vec<(f64, f64)> = kp.iter().map(|p| (p[0], p[1])).collect();
    let rnd: Vec<(f64, f64)> = rnd.iter().map(|p| (p[0], p[1])).collect();
    let title = format!("{label}: PCA of frame-1 features");
    let file = format!("pca_{name}.png");
    scatter_plot(
        &out.join(&file),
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
    Ok(vec![(
        file,
        format!(
            "{label}: 2-D PCA of the 1/8-resolution features at ORB key points and random points"
        ),
    )])
}
