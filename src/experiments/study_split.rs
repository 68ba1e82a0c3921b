//! The reading of the study's split table (ours, issue 34). The gap between FocusRAFT (the
//! fusion started at zero) with L_mix and RAFT with L_p, in the main table's settings, is the
//! loss's part (RAFT L_mix - RAFT L_p) plus the part of the CCE (the paper's Condition Control
//! Encoder, Sec. III "Conditional Modeling") with that loss (FocusRAFT L_mix - RAFT L_mix); the
//! CCE's part under L_p stands beside it, so a reader sees whether the two parts add up or
//! interact.
//!
//! Each part is a difference of one seed's two cells (the cells of a seed share their batches
//! and augmentation, so the seed's noise partly cancels), shown as the mean ± sample standard
//! deviation over the seeds with both cells finished, each seed's value, and whether every seed
//! has the same sign: with three seeds, the plainest test that a part is not noise.

use super::study_cells::{mean_spread, CellRun};
use super::study_tables::Table;

/// `(what the part is, minuend row, subtrahend row)`, rows by their names in the split table.
const PARTS: [(&str, &str, &str); 4] = [
    ("the loss's, on RAFT", "RAFT L_mix", "RAFT L_p"),
    ("the CCE's, with L_mix", "FocusRAFT L_mix", "RAFT L_mix"),
    ("the CCE's, with L_p", "FocusRAFT L_p", "RAFT L_p"),
    ("the whole gap", "FocusRAFT L_mix", "RAFT L_p"),
];

/// Per seed (in seed order) the difference `a - b` of a metric of two cells, for the seeds
/// both cells have finished.
fn differences(
    runs: &[CellRun],
    t: &Table,
    a: &str,
    b: &str,
    metric: impl Fn(&CellRun) -> Option<f64>,
) -> Vec<(u64, f64)> {
    let setting = |name: &str| t.rows.iter().find(|(row, _)| *row == name).map(|(_, s)| *s);
    let (Some(sa), Some(sb)) = (setting(a), setting(b)) else {
        return Vec::new();
    };
    let mut seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let value = |s, seed| {
        runs.iter()
            .find(|r| r.setting == s && r.seed == seed)
            .and_then(&metric)
    };
    seeds
        .into_iter()
        .filter_map(|seed| Some((seed, value(sa, seed)? - value(sb, seed)?)))
        .collect()
}

/// One difference column: `mean ± spread (seed values; sign)`, `-` before any seed. A seed
/// whose difference is not finite (a diverged cell) is left out of the mean and named.
fn column(d: &[(u64, f64)]) -> String {
    let values: Vec<f64> = d
        .iter()
        .map(|(_, v)| *v)
        .filter(|v| v.is_finite())
        .collect();
    let diverged: Vec<String> = (d.iter().filter(|(_, v)| !v.is_finite()))
        .map(|(seed, _)| format!("seed {seed} not finite"))
        .collect();
    let note = |text: String| match diverged.is_empty() {
        true => text,
        false => format!("{text}; {}", diverged.join(", ")),
    };
    let Some((mean, spread)) = mean_spread(&values) else {
        return match d.is_empty() {
            true => "-".into(),
            false => format!("- ({})", diverged.join(", ")),
        };
    };
    if values.len() < 2 {
        return format!("{mean:+.3} ({})", note("one seed".into()));
    }
    let each: Vec<String> = values.iter().map(|v| format!("{v:+.3}")).collect();
    let one_sign = values.iter().all(|v| *v > 0.0) || values.iter().all(|v| *v < 0.0);
    let sign = if one_sign {
        "every seed one sign"
    } else {
        "not every seed one sign"
    };
    format!(
        "{mean:+.3} ± {spread:.3} ({}; {})",
        each.join(" / "),
        note(sign.into())
    )
}

/// The split table's paragraph: each part of the gap at key points and overall.
pub fn parts(t: &Table, runs: &[CellRun]) -> String {
    let detector = t.rows[0].1.detector;
    let mut md = String::from(
        "Each part is a per-seed difference of two rows (positive: the first row's EPE is \
         higher, i.e. worse), mean ± sample standard deviation over seeds, then each seed's \
         value:\n\n| part | rows | key-point EPE difference | Overall EPE difference |\n\
         |---|---|---|---|\n",
    );
    let mut seed_sets = Vec::new();
    for (what, a, b) in PARTS {
        let kp = differences(runs, t, a, b, |r| {
            r.report.keypoint_epe.get(detector).copied()
        });
        let overall = differences(runs, t, a, b, |r| Some(r.report.overall_epe));
        seed_sets.push(overall.iter().map(|(seed, _)| *seed).collect::<Vec<_>>());
        md += &format!(
            "| {what} | {a} - {b} | {} | {} |\n",
            column(&kp),
            column(&overall)
        );
    }
    if seed_sets.windows(2).any(|w| w[0] != w[1]) {
        md += "\nNot every part has the same seeds yet (each uses the seeds that have both of \
               its rows), so the parts need not add up to the whole gap.\n";
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::evaluate::EvalReport;
    use crate::experiments::study_plan::StudyPlan;
    use crate::experiments::study_tables::tables;

    #[test]
    fn parts_are_per_seed_differences_of_the_split_tables_rows() {
        let plan = StudyPlan::paper();
        let t = tables(&plan)
            .into_iter()
            .find(|t| t.key == "split")
            .expect("the paper plan has the split table");
        // (row, seed, ORB EPE); overall EPE is ORB - 0.25 throughout
        let finished = [
            ("RAFT L_p", 1, 1.25),
            ("RAFT L_p", 2, 1.27),
            ("RAFT L_mix", 1, 1.40),
            ("RAFT L_mix", 2, 1.37),
            ("FocusRAFT L_mix", 1, 1.45),
        ];
        let runs: Vec<CellRun> = finished
            .iter()
            .map(|&(row, seed, orb)| CellRun {
                setting: t.rows.iter().find(|(r, _)| *r == row).unwrap().1,
                seed,
                report: EvalReport::with_epe(orb - 0.25, orb),
            })
            .collect();
        let md = parts(&t, &runs);
        let line = |what: &str| {
            md.lines()
                .find(|l| l.starts_with(&format!("| {what} |")))
                .unwrap_or_else(|| panic!("no line {what} in\n{md}"))
                .to_string()
        };
        // the loss's part: +0.15 and +0.10, at key points and overall alike
        let loss = line("the loss's, on RAFT");
        assert_eq!(
            loss.matches("+0.125 ± 0.035 (+0.150 / +0.100; every seed one sign)")
                .count(),
            2,
            "{loss}"
        );
        // the CCE with L_mix: seed 1 only; with L_p: no seed has both rows
        assert!(
            line("the CCE's, with L_mix").contains("+0.050 (one seed)"),
            "{md}"
        );
        assert!(line("the CCE's, with L_p").ends_with("| - | - |"), "{md}");
        assert!(line("the whole gap").contains("+0.200 (one seed)"), "{md}");
        assert!(md.contains("need not add up to the whole gap"), "{md}");
    }

    #[test]
    fn a_part_says_whether_every_seed_agrees() {
        assert_eq!(column(&[]), "-");
        assert_eq!(column(&[(1, 0.25)]), "+0.250 (one seed)");
        assert_eq!(
            column(&[(1, 0.1), (2, 0.2), (3, 0.3)]),
            "+0.200 ± 0.100 (+0.100 / +0.200 / +0.300; every seed one sign)"
        );
        assert!(column(&[(1, -0.1), (2, 0.3)]).ends_with("; not every seed one sign)"));
        assert!(column(&[(1, 0.0), (2, 0.3)]).ends_with("; not every seed one sign)"));
        // a diverged cell: named, and left out of the mean
        assert_eq!(
            column(&[(1, 0.1), (2, f64::NAN), (3, 0.3)]),
            "+0.200 ± 0.141 (+0.100 / +0.300; every seed one sign; seed 2 not finite)"
        );
        assert_eq!(column(&[(2, f64::INFINITY)]), "- (seed 2 not finite)");
    }
}
