//! The study's `study.md`, `study.json` and one bar chart per table: each cell as mean ± spread
//! over seeds (spread: the sample standard deviation), the paper's published number beside it,
//! and, table by table, whether the paper's ordering of the rows held.
//!
//! The ordering is judged on the key-point EPE (the paper's subject): for every pair of rows
//! the paper prints, do our means order them the same way, and is our gap larger than the sum
//! of the two spreads? The paper's ordering *held* when every pair agrees beyond the spread,
//! *did not hold* when a pair is reversed beyond the spread, and is *not resolved* otherwise.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::json;

use super::study_cells::{mean_spread, CellRun, Setting};
use super::study_paper::PAPER_CELLS;
use super::study_plan::{seeds, StudyPlan};
use super::study_tables::{settings, tables, Table};
use crate::viz::bar::{bar_chart, Bar, BarGroup, BarSeries};
use crate::viz::plot::Plot;

/// The paper's column name of a detector's key-point EPE.
fn keypoint_column(detector: &str) -> &'static str {
    match detector {
        "sift" => "SIFT EPE",
        "goodfeature" => "GFTT EPE",
        _ => "ORB EPE",
    }
}

fn paper(table: &str, row: &str, column: &str) -> Option<f64> {
    PAPER_CELLS
        .iter()
        .find(|c| c.table == table && c.row == row && c.column == column)
        .map(|c| c.value)
}

/// A cell's figures over seeds: Overall EPE and its own detector's key-point EPE.
struct Cell {
    overall: Option<(f64, f64)>,
    keypoint: Option<(f64, f64)>,
    runs: usize,
}

fn cell(runs: &[CellRun], s: &Setting) -> Cell {
    let mine: Vec<&CellRun> = runs.iter().filter(|r| r.setting == *s).collect();
    let overall: Vec<f64> = mine.iter().map(|r| r.report.overall_epe).collect();
    let keypoint: Vec<f64> = mine
        .iter()
        .filter_map(|r| r.report.keypoint_epe.get(s.detector).copied())
        .collect();
    Cell {
        overall: mean_spread(&overall),
        keypoint: mean_spread(&keypoint),
        runs: mine.len(),
    }
}

/// Mean ± spread over `runs` seeds; one seed has no spread, so its value stands alone.
fn fmt(v: Option<(f64, f64)>, runs: usize) -> String {
    match v {
        None => "-".into(),
        Some((m, _)) if runs < 2 => format!("{m:.3}"),
        Some((m, s)) => format!("{m:.3} ± {s:.3}"),
    }
}

fn fmt_paper(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3}"))
}

/// Two rows of a table: our (mean, spread) of each and the paper's value of each.
#[derive(Clone, Copy, Debug)]
pub struct RowPair {
    pub ours: [(f64, f64); 2],
    pub paper: [f64; 2],
}

/// The verdict sentence on the paper's ordering of a table's rows; `fewest_seeds` is the
/// fewest finished seeds of a compared row (under two: no spread, so no verdict yet, as in a
/// report of a study still training).
pub fn ordering(pairs: &[RowPair], fewest_seeds: usize) -> String {
    if pairs.is_empty() {
        return "The paper prints fewer than two comparable rows: no ordering to test.".into();
    }
    let (mut agree, mut beyond, mut reversed) = (0, 0, 0);
    for p in pairs {
        let ([(m1, s1), (m2, s2)], [p1, p2]) = (p.ours, p.paper);
        let same = (m1 - m2) * (p1 - p2) > 0.0;
        let separated = (m1 - m2).abs() > s1 + s2;
        agree += same as usize;
        beyond += (same && separated) as usize;
        reversed += (!same && separated) as usize;
    }
    let n = pairs.len();
    if fewest_seeds < 2 {
        return format!(
            "The paper's ordering (key-point EPE) **is not judged yet**: a row has fewer than \
             two finished seeds, so no spread ({agree} of {n} row pairs in the paper's order \
             so far)."
        );
    }
    let verdict = if beyond == n {
        "**held**"
    } else if reversed > 0 {
        "**did not hold**"
    } else {
        "**is not resolved** at this scale"
    };
    format!(
        "The paper's ordering (key-point EPE) {verdict}: {agree} of {n} row pairs in the \
         paper's order, {beyond} of them by more than the spread, {reversed} reversed by more \
         than the spread."
    )
}

/// One table's markdown section.
fn section(t: &Table, runs: &[CellRun], n_seeds: usize) -> String {
    let mut md = format!("## {}\n\nRows differ in {}.\n\n", t.title, t.varies);
    md += "| row | Overall EPE (ours) | key-point EPE (ours) | Overall EPE (paper) | key-point EPE (paper) | runs |\n|---|---|---|---|---|---|\n";
    let (mut comparable, mut fewest_seeds) = (Vec::new(), usize::MAX);
    for (name, s) in &t.rows {
        let c = cell(runs, s);
        let col = keypoint_column(s.detector);
        let p_overall = paper(t.key, name, "Overall EPE");
        let p_kp = paper(t.key, name, col);
        md += &format!(
            "| {name} | {} | {} ({}) | {} | {} | {}/{n_seeds} |\n",
            fmt(c.overall, c.runs),
            fmt(c.keypoint, c.runs),
            col.trim_end_matches(" EPE"),
            fmt_paper(p_overall),
            fmt_paper(p_kp),
            c.runs
        );
        if let (Some(k), Some(p)) = (c.keypoint, p_kp) {
            comparable.push((k, p));
            fewest_seeds = fewest_seeds.min(c.runs);
        }
    }
    let mut pairs = Vec::new();
    for i in 0..comparable.len() {
        for j in i + 1..comparable.len() {
            let ((a, pa), (b, pb)) = (comparable[i], comparable[j]);
            if pa != pb {
                pairs.push(RowPair {
                    ours: [a, b],
                    paper: [pa, pb],
                });
            }
        }
    }
    // the split table is ours: no paper ordering to test, its reading is its parts
    let reading = if t.key == "split" {
        super::study_split::parts(t, runs)
    } else {
        ordering(&pairs, fewest_seeds)
    };
    md += &format!("\n{}\n\n![{}](study_{}.png)\n\n", reading, t.title, t.key);
    md
}

/// The bar chart of one table: Overall and key-point EPE of every row, with spreads.
fn chart(out: &Path, t: &Table, runs: &[CellRun]) -> Result<()> {
    let bar = |v: Option<(f64, f64)>| v.map_or(Bar::MISSING, |(mean, spread)| Bar { mean, spread });
    let bars: Vec<[Bar; 2]> = t
        .rows
        .iter()
        .map(|(_, s)| {
            let c = cell(runs, s);
            [bar(c.overall), bar(c.keypoint)]
        })
        .collect();
    let groups: Vec<BarGroup> = t
        .rows
        .iter()
        .zip(&bars)
        .map(|((name, _), b)| BarGroup {
            category: name,
            bars: b,
        })
        .collect();
    let title = format!("{}: mean ± sample std over seeds", t.title);
    bar_chart(
        &out.join(format!("study_{}.png", t.key)),
        &Plot {
            title: &title,
            x_label: t.varies,
            y_label: "validation EPE (px)",
            log_y: false,
        },
        &[
            BarSeries {
                label: "Overall EPE",
                color: [120, 120, 120],
            },
            BarSeries {
                label: "key-point EPE",
                color: [220, 60, 40],
            },
        ],
        &groups,
    )
    .with_context(|| format!("drawing the {} chart", t.key))
}

/// The report's paragraph on how `plan` trains.
fn protocol(plan: &StudyPlan) -> String {
    if settings(plan).iter().all(|s| s.start.is_scratch()) {
        return scratch_protocol(plan);
    }
    let fine_lr = crate::train::config::Optimizer::default().lr;
    let common = format!(
        "Synthetic FlyingChairs, {} pairs of 96x128 (5% validation). Each cell is fine-tuned {} \
         steps from the shared pre-training, once per seed (seeds 1-{}: initialization of the new \
         tensors, batch order, augmentation); the spread is that of fine-tuning. Training uses {} \
         refinement iterations, evaluation {}. Cells are mean ± sample standard deviation over \
         seeds; the paper's numbers are its full-scale FlyingChairs results \
         (`src/experiments/study_paper.rs`), printed for their ordering, not to be matched in \
         value. The plan is `src/experiments/study_plan.rs`, the recipe \
         `src/experiments/tiny.rs`.",
        plan.pairs, plan.finetune_steps, plan.seeds, plan.iters, plan.eval_iters,
    );
    if plan.small {
        format!(
            "{common} One RAFT-small is pre-trained {} steps with L_p at a peak rate of {:e} \
             (fine-tuning: {fine_lr:e}); a scratch cell trains {} steps from random weights. The \
             reference cell is FocusRAFT-small (the narrow variant: the CCE around RAFT-small's \
             encoder), L_mix (mu = 1, sigma = 0.01, lambda = 1), 1x1-conv fusion started at zero \
             (`MODEL.FUSION_INIT = zero`, ours), point masks of ORB, official mask augmentation; \
             each other FocusRAFT row changes one of these.\n\n",
            plan.pretrain_steps,
            plan.pretrain_lr,
            plan.pretrain_steps + plan.finetune_steps,
        )
    } else {
        format!(
            "{common} The paper's protocol: one full RAFT (convex upsampling, the paper's host) is \
             pre-trained {} steps from random weights with L_p at the official peak rate {:e}; \
             every cell, RAFT rows included, is fine-tuned from it for {:.1} times as many steps \
             at {fine_lr:e} with the official OneCycle schedule (the paper: 250k from RAFT's 100k \
             FlyingChairs checkpoint). FocusRAFT's fusions start with the official Kaiming \
             init; the main table adds FocusRAFT with the fusion started at zero (ours). The \
             split table (ours) adds RAFT with L_mix and FocusRAFT (fusion at zero) with L_p in \
             the main table's settings, so that the gap between the zero-started FocusRAFT and \
             RAFT splits into the loss's part and the CCE's. Main comparison: the official main \
             config (`ffraft_chairs_orb`: L_mix with mu = 1, sigma = 0.01, lambda = 1, point \
             masks of ORB, 1x1-conv fusion) against RAFT with L_p. \
             Loss table in its own settings: 31x31 neighbour-context input masks and concat \
             fusion, CPCL's mu = 31, sigma = 5, each scaled by our crop's 96 px over the paper's \
             368 (masks: kernel {}, sigma {:.2}, dilation {}; CPCL: mu {}, sigma {:.2}).\n\n",
            plan.pretrain_steps,
            plan.pretrain_lr,
            plan.finetune_steps as f64 / plan.pretrain_steps as f64,
            plan.scaled_side(31),
            5.0 * plan.neighbourhood_scale,
            plan.scaled_side(31),
            plan.scaled_side(31),
            5.0 * plan.neighbourhood_scale,
        )
    }
}

/// The paragraph of a plan whose cells all train from random weights (`scratch`).
fn scratch_protocol(plan: &StudyPlan) -> String {
    let steps = plan.pretrain_steps + plan.finetune_steps;
    format!(
        "Synthetic FlyingChairs, {} pairs of 96x128 (5% validation). Every cell trains {steps} \
         steps from random weights with L_p in the tiny from-scratch recipe (peak rate {:e}, \
         OneCycle warming up over 5% of the steps, batch 2, {} refinement iterations in \
         training, {} in evaluation), once per seed (seeds 1-{}: initialization, batch order, \
         augmentation). RAFT is RAFT-small; FocusRAFT is the official FocusRAFT-small \
         (`MODEL.SMALL = true`: the CCE around the full-width basic encoders, 1x1-conv fusion, \
         point masks of ORB), the network `scripts/official_scratch.py` trains the same way in \
         the official code. The other recipes were chosen before any run and not tuned: the \
         fusion started at zero (ours), the official peak rate 4e-4, a warm-up over 30% of \
         the steps. Cells are mean ± sample standard deviation over seeds. The plan is \
         `src/experiments/study_plan.rs`, the recipe `src/experiments/tiny.rs`.\n\n",
        plan.pairs, plan.pretrain_lr, plan.iters, plan.eval_iters, plan.seeds,
    )
}

/// Writes `study.md`, `study.json` and the charts into `out`; returns the report's path.
pub fn write(out: &Path, plan: &StudyPlan, runs: &[CellRun]) -> Result<PathBuf> {
    let n = seeds(plan).len();
    let mut md = format!(
        "# FocusFlow at tiny scale: `focusflow study --plan {}`\n\n",
        plan.name
    );
    md += &protocol(plan);
    for t in tables(plan) {
        md += &section(&t, runs, n);
        chart(out, &t, runs)?;
    }
    let path = out.join("study.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    let all: Vec<_> = runs
        .iter()
        .map(|r| json!({"cell": r.setting.key(), "seed": r.seed, "report": r.report}))
        .collect();
    let json_path = out.join("study.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&all)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_seed_is_shown_without_a_spread() {
        assert_eq!(fmt(Some((1.25, 0.0)), 1), "1.250");
        assert_eq!(fmt(Some((1.25, 0.5)), 3), "1.250 ± 0.500");
        assert_eq!(fmt(None, 0), "-");
    }

    #[test]
    fn ordering_needs_every_pair_beyond_the_spread() {
        // paper: row 1 (2.0) better than row 2 (3.0)
        let pair = |a, b, s| RowPair {
            ours: [(a, s), (b, s)],
            paper: [2.0, 3.0],
        };
        let held = ordering(&[pair(1.0, 2.0, 0.1)], 3);
        assert!(
            held.contains("**held**") && held.contains("1 of 1"),
            "{held}"
        );
        let unresolved = ordering(&[pair(1.0, 2.0, 0.6)], 3);
        assert!(unresolved.contains("not resolved"), "{unresolved}");
        let reversed = ordering(&[pair(2.0, 1.0, 0.1)], 3);
        assert!(
            reversed.contains("did not hold") && reversed.contains("1 reversed"),
            "{reversed}"
        );
        // one finished seed: a spread of 0 separates everything, so no verdict
        let early = ordering(&[pair(2.0, 1.0, 0.0)], 1);
        assert!(
            early.contains("not judged yet") && !early.contains("did not hold"),
            "{early}"
        );
    }
}
