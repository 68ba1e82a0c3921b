//! The demo's `report.md`: what was run, the measured figures of both models side by side, and
//! whether the paper's claim held in this run, then the pictures.
//!
//! The claim under test (the paper's Table "FlyingChairs"): FocusRAFT's ORB key-point EPE is
//! lower than RAFT's, while its Overall EPE stays competitive, taken here as within
//! [`OVERALL_TOLERANCE_PCT`] of RAFT's.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::demo::DemoPlan;
use super::eval::{markdown_table, EvalReport};

/// How much worse (in %) FocusRAFT's Overall EPE may be for the claim to count as held.
pub const OVERALL_TOLERANCE_PCT: f64 = 10.0;

/// `100 * (new - old) / old`.
fn change_pct(old: f64, new: f64) -> f64 {
    100.0 * (new - old) / old
}

/// The result section: a table of both models' figures with the relative change, and one
/// sentence saying whether the claim held (in bold), with the numbers it rests on.
pub fn verdict(raft: &EvalReport, focus: &EvalReport) -> String {
    let orb = |r: &EvalReport| r.keypoint_epe.get("orb").copied();
    let mut md = String::from(
        "## Result\n\n| | RAFT (L_p) | FocusRAFT (L_mix) | change |\n|---|---|---|---|\n",
    );
    let mut row = |name: &str, a: Option<f64>, b: Option<f64>| {
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        let c = match (a, b) {
            (Some(a), Some(b)) if a != 0.0 => format!("{:+.1}%", change_pct(a, b)),
            _ => "-".into(),
        };
        md += &format!("| {name} | {} | {} | {c} |\n", f(a), f(b));
    };
    row(
        "Overall EPE (px)",
        Some(raft.overall_epe),
        Some(focus.overall_epe),
    );
    row("ORB key-point EPE (px)", orb(raft), orb(focus));
    row("L_c", raft.lc, focus.lc);
    md.push('\n');
    let (Some(a), Some(b)) = (orb(raft), orb(focus)) else {
        md += "No ORB key point in the validation split: the claim could not be tested.\n";
        return md;
    };
    let orb_change = change_pct(a, b);
    let overall_change = change_pct(raft.overall_epe, focus.overall_epe);
    let held = orb_change < 0.0 && overall_change <= OVERALL_TOLERANCE_PCT;
    md += &format!(
        "The paper's claim (FocusRAFT's ORB EPE lower than RAFT's, Overall EPE within \
         {OVERALL_TOLERANCE_PCT:.0}% of RAFT's) **{}** in this run: ORB EPE {a:.3} -> {b:.3} \
         ({orb_change:+.1}%), Overall EPE {:.3} -> {:.3} ({overall_change:+.1}%).",
        if held { "held" } else { "did not hold" },
        raft.overall_epe,
        focus.overall_epe
    );
    if !held {
        md += " At this scale (minutes of CPU training on synthetic frames) fine-tuning is short \
               and noisy; the paper fine-tunes for 120k+ steps on the real datasets.";
    }
    md.push('\n');
    md
}

/// Writes `out/report.md` and `out/results.json`; returns the report's path.
pub fn write_report(
    out: &Path,
    plan: &DemoPlan,
    raft: &EvalReport,
    focus: &EvalReport,
    pictures: &[(String, String)],
    seconds: f64,
) -> Result<PathBuf> {
    let mut md = String::from("# FocusFlow demo: RAFT vs FocusRAFT on synthetic FlyingChairs\n\n");
    md += &format!(
        "{} pairs of {}x{}; RAFT-small pre-trained {} steps, then each model fine-tuned {} steps \
         (batch {}, {} iterations); evaluated on the validation split ({} pairs). Total time \
         {:.0} s.\n\n",
        plan.pairs,
        plan.height,
        plan.width,
        plan.pretrain_steps,
        plan.finetune_steps,
        plan.batch_size,
        plan.iters,
        raft.pairs,
        seconds
    );
    md += &verdict(raft, focus);
    md += "\n## All figures\n\n";
    md += &markdown_table(&[raft.clone(), focus.clone()]);
    md += "\n## Pictures\n\n";
    for (file, caption) in pictures {
        md += &format!("- {caption}: ![{file}]({file})\n");
    }
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    let json = out.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(&[raft, focus])?)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::metrics::EpeStats;
    use ndarray::{Array2, Array3};

    /// A report with the given Overall and ORB EPE.
    fn report(model: &str, overall: f64, orb: f64) -> EvalReport {
        let mut s = EpeStats::default();
        let gt = Array3::<f32>::zeros((2, 1, 1));
        s.add(gt.view(), gt.view(), Array2::from_elem((1, 1), true).view());
        let summary = s.summary().unwrap();
        EvalReport {
            dataset: "chairs".into(),
            model: model.into(),
            pairs: 1,
            overall_epe: overall,
            keypoint_epe: [("orb".to_string(), orb)].into(),
            fl_all: None,
            overall: summary,
            keypoints: Default::default(),
            lc: Some(0.5),
            pca: None,
        }
    }

    #[test]
    fn verdict_states_the_numbers_and_whether_the_claim_held() {
        let raft = report("raft-small", 2.0, 3.0);
        let v = verdict(&raft, &report("focusraft-small", 2.1, 2.4));
        assert!(
            v.contains("**held**") && v.contains("3.000 -> 2.400 (-20.0%)"),
            "{v}"
        );
        assert!(
            v.contains("| Overall EPE (px) | 2.000 | 2.100 | +5.0% |"),
            "{v}"
        );
        // better key points but Overall 15 % worse: not competitive
        let v = verdict(&raft, &report("focusraft-small", 2.3, 2.4));
        assert!(
            v.contains("**did not hold**") && v.contains("(+15.0%)"),
            "{v}"
        );
        // worse key points
        let v = verdict(&raft, &report("focusraft-small", 1.9, 3.3));
        assert!(
            v.contains("**did not hold**") && v.contains("(+10.0%)"),
            "{v}"
        );
    }
}
