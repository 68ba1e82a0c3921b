//! The demo's `report.md`: what was run, every row's figures beside the zero-flow floor, and
//! whether the paper's direction held, then the pictures.
//!
//! The direction under test (the paper's FlyingChairs key-point table): FocusRAFT fine-tuned
//! with `L_mix` has a lower ORB key-point EPE than every RAFT row (pre-trained, and fine-tuned
//! with `L_p` for the same steps). The demo trains one seed, so a gap is reported as measured and
//! not tested against a spread; `focusflow study` repeats the comparison over seeds.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::demo_pictures::{row_label, Picture};
use super::demo_plan::{DemoPlan, DemoResults, FINETUNE_PER_PRETRAIN};
use super::tiny::{DEMO_FRAME, TINY_SIZE};
use crate::eval::evaluate::EvalReport;

/// The Overall EPE, as a fraction of zero flow's, every trained model should reach (issue 19).
const TARGET_RATIO: f64 = 0.30;

/// The ORB key-point EPE of a report.
fn orb(r: &EvalReport) -> Option<f64> {
    r.keypoint_epe.get("orb").copied()
}

/// The markdown table: the zero-flow predictor, then every run.
pub fn result_table(results: &DemoResults) -> String {
    let zero = results.zero.overall_epe;
    let mut md = String::from(
        "| row | Overall EPE | / zero flow | ORB EPE | ORB px1 | ORB px3 | L_c |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    let rows = std::iter::once(("zero flow (predicts 0 everywhere)", &results.zero)).chain(
        results
            .runs
            .iter()
            .enumerate()
            .map(|(i, (_, r))| (row_label(i), &r.report)),
    );
    for (label, r) in rows {
        let kp = r.keypoints.get("orb");
        md += &format!(
            "| {label} | {:.3} | {:.2} | {} | {} | {} | {} |\n",
            r.overall_epe,
            r.overall_epe / zero,
            f(orb(r)),
            f(kp.map(|k| k.px1)),
            f(kp.map(|k| k.px3)),
            f(r.lc),
        );
    }
    md
}

/// Whether FocusRAFT's ORB EPE is below every RAFT row's, in one bold sentence with the numbers.
pub fn verdict(results: &DemoResults) -> String {
    let reports: Vec<&EvalReport> = results.runs.iter().map(|(_, r)| &r.report).collect();
    let Some((focus, rafts)) = reports.split_last() else {
        return "No run finished.\n".into();
    };
    let Some(f) = orb(focus) else {
        return "No ORB key point in the validation split: the direction could not be tested.\n"
            .into();
    };
    let raft_orb: Vec<f64> = rafts.iter().filter_map(|r| orb(r)).collect();
    let best = raft_orb.iter().copied().fold(f64::INFINITY, f64::min);
    let all_measured = raft_orb.len() == rafts.len();
    // equal as printed (3 decimals): neither "held (-0.0%)" nor "did not hold (+0.0%)"
    let printed = |x: f64| format!("{x:.3}");
    let (word, gap) = if all_measured && printed(f) == printed(best) {
        ("was a tie", "equal at the printed precision".to_string())
    } else {
        let held = all_measured && f < best;
        let word = if held { "held" } else { "did not hold" };
        (word, format!("{:+.1}%", 100.0 * (f - best) / best))
    };
    let mut md = format!(
        "The paper's direction (FocusRAFT's ORB EPE below every RAFT row) **{word}** in this \
         run: FocusRAFT {f:.3} against the best RAFT row's {best:.3} ({gap}). "
    );
    md += "This is one seed: the gap is not compared with the spread across seeds, which \
           `focusflow study` measures.\n";
    let zero = results.zero.overall_epe;
    // the fine-tuned models: the pre-training is a third of their steps by design
    let worst = reports[1..]
        .iter()
        .map(|r| r.overall_epe / zero)
        .fold(0.0, f64::max);
    let side = if worst <= TARGET_RATIO {
        "every fine-tuned model is within"
    } else {
        "above"
    };
    md += &format!(
        "\nThe largest Overall EPE of a fine-tuned model is {worst:.2} x the zero-flow EPE \
         ({zero:.3} px): {side} {TARGET_RATIO:.2} x, the level this demo aims at.\n"
    );
    md
}

/// Writes `out/report.md` and `out/results.json`; returns the report's path.
pub fn write_report(
    out: &Path,
    plan: &DemoPlan,
    results: &DemoResults,
    pictures: &[Picture],
    seconds: f64,
) -> Result<PathBuf> {
    let mut md = String::from("# FocusFlow demo: RAFT and FocusRAFT on synthetic FlyingChairs\n\n");
    let val = results.zero.pairs;
    let trained = results.runs.iter().filter(|(_, r)| r.trained_now).count();
    md += &format!(
        "{} synthetic pairs of {}x{} ({val} for validation; training crops {}x{}). RAFT-small \
         is pre-trained {} steps \
         with L_p (peak learning rate {:e}); from its last checkpoint each model below is \
         fine-tuned {} steps, {FINETUNE_PER_PRETRAIN} x the pre-training as in the paper's \
         protocol ({:e}; batch 2, {} iterations, the tiny-scale recipe of \
         `src/experiments/tiny.rs`). Evaluation: {} \
         iterations on the validation split; key-point EPE is the mean of per-image means at \
         ORB key points, as the official `evaluate.py`. This invocation took {:.0} s and \
         trained {trained} of the {} runs (a run finished by an earlier invocation is read \
         back).\n\n",
        plan.pairs,
        DEMO_FRAME[0],
        DEMO_FRAME[1],
        TINY_SIZE[0],
        TINY_SIZE[1],
        plan.pretrain_steps,
        super::tiny::TINY_SCRATCH_LR,
        plan.finetune_steps,
        crate::train::config::Optimizer::default().lr,
        plan.iters,
        plan.eval_iters,
        seconds,
        results.runs.len()
    );
    md += "Rows: *zero flow* is the floor (its EPE is the mean flow magnitude); *RAFT \
           pre-trained* is the checkpoint both fine-tunes start from (the paper's RAFT chairs \
           checkpoint); RAFT fine-tuned with L_p for the same steps is the paper's RAFT row. \
           FocusRAFT adds the Condition Control Encoder (1x1-conv fusion, point masks of ORB \
           key points, fusion convs started at zero so that it starts as the pre-trained RAFT); \
           L_mix is L_p + CPCL (mu = 1, sigma = 0.01, lambda = 1).\n\n## Result\n\n";
    md += &result_table(results);
    md.push('\n');
    md += &verdict(results);
    md += "\n## Pictures\n\n";
    for (file, caption) in pictures {
        md += &format!("- {caption}:\n\n  ![{file}]({file})\n\n");
    }
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    let json = out.join("results.json");
    let mut all = vec![&results.zero];
    all.extend(results.runs.iter().map(|(_, r)| &r.report));
    std::fs::write(&json, serde_json::to_string_pretty(&all)?)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::runs::{RunResult, RunSpec};
    use crate::train::config::Config;

    /// A report with the given Overall and ORB EPE.
    fn report(overall: f64, orb: f64) -> EvalReport {
        EvalReport::with_epe(overall, orb)
    }

    fn results(rows: &[(f64, f64)]) -> DemoResults {
        DemoResults {
            zero: report(4.0, 5.0),
            runs: rows
                .iter()
                .map(|&(o, k)| {
                    let spec = RunSpec {
                        name: "r".into(),
                        config: Config::default(),
                        parent: None,
                    };
                    let result = RunResult {
                        dir: PathBuf::new(),
                        report: report(o, k),
                        records: Vec::new(),
                        trained_now: false,
                    };
                    (spec, result)
                })
                .collect(),
        }
    }

    #[test]
    fn verdict_compares_focusraft_with_every_raft_row() {
        let v = verdict(&results(&[(1.6, 2.0), (1.2, 1.8), (1.0, 1.5)]));
        assert!(
            v.contains("**held**") && v.contains("1.500 against the best RAFT row's 1.800"),
            "{v}"
        );
        // the worst fine-tuned row, 1.2 / 4.0, is at the target (the pre-training's 1.6 is not
        // a fine-tuned model)
        assert!(
            v.contains("0.30 x the zero-flow EPE (4.000 px): every fine-tuned model is within"),
            "{v}"
        );
        // one RAFT row (here the pre-trained one) beats FocusRAFT: did not hold
        let v = verdict(&results(&[(1.2, 1.4), (1.0, 1.8), (1.0, 1.5)]));
        assert!(
            v.contains("**did not hold**") && v.contains("(+7.1%)"),
            "{v}"
        );
        // equal to three decimals: a tie, whichever side of it the fourth decimal falls
        for focus in [2.6608, 2.6612] {
            let v = verdict(&results(&[(1.2, 2.9), (1.0, 2.661), (1.0, focus)]));
            assert!(
                v.contains("**was a tie**") && v.contains("(equal at the printed precision)"),
                "{v}"
            );
        }
        // one fine-tuned row at 1.6 / 4.0 misses the target, and the sentence says so
        let v = verdict(&results(&[(1.2, 2.0), (1.6, 1.8), (1.0, 1.5)]));
        assert!(
            v.contains("0.40 x the zero-flow EPE (4.000 px): above 0.30 x"),
            "{v}"
        );
    }

    #[test]
    fn table_puts_the_zero_flow_row_first_with_ratios() {
        let t = result_table(&results(&[(1.2, 2.0), (1.0, 1.8), (2.0, 1.5)]));
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[2].starts_with("| zero flow") && lines[2].contains("| 4.000 | 1.00 |"));
        assert!(
            lines[5].starts_with("| FocusRAFT fine-tuned with L_mix | 2.000 | 0.50 |"),
            "{t}"
        );
    }
}
