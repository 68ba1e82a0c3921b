//! `focusflow eval-flows --dataset chairs|sintel|kitti --root R [--split val|train]
//! [--pass clean|final] --pred DIR [--detectors orb,sift,gftt] [--masks DIR] --out OUT
//! [--allow-missing] [--keypoint-mean pair|official]`: the paper's tables for flows any method
//! wrote to files (naming in [`crate::eval::flows`] and docs/eval.md).
//!
//! Writes `OUT/eval.md` and `OUT/eval.json` as `focusflow eval` does, `OUT/per_image.csv`
//! (one row per pair), and, when predictions were skipped, `OUT/skipped.txt`. Computed masks
//! go to `OUT/masks/<dataset>/<type>/...`, the tree `focusflow keypoints --dataset` writes.

use std::path::PathBuf;

use anyhow::{ensure, Context};
use clap::Args;

use super::eval::{passes, PassArg, SplitArg};
use crate::data::datasets::Split;
use crate::eval::evaluate::markdown_table;
use crate::eval::flow_masks::{kinds_present, parse_kinds, resolve_mask_root, tree_of};
use crate::eval::flows::{evaluate_flows, per_image_csv, FlowsJob};
use crate::eval::sets::{EvalDataset, KeypointMean};

/// Arguments of `focusflow eval-flows`.
#[derive(Args, Debug)]
pub struct EvalFlowsArgs {
    /// Dataset of the predictions.
    #[arg(long, value_enum)]
    pub dataset: EvalDataset,
    /// The dataset in its official layout (`FlyingChairs_release`, `Sintel[-custom]`,
    /// `KITTI[-custom]`), or a folder holding it.
    #[arg(long)]
    pub root: PathBuf,
    /// Split (the paper's split files).
    #[arg(long, value_enum, default_value = "val")]
    pub split: SplitArg,
    /// Sintel pass; both when not given (then predictions must be in `PRED/<pass>/<scene>/`).
    #[arg(long, value_enum)]
    pub pass: Option<PassArg>,
    /// Folder of predicted flows (.flo, KITTI 16-bit .png, .pfm) named after the frames.
    #[arg(long)]
    pub pred: PathBuf,
    /// Detectors for key-point EPE, comma-separated: orb, sift, gftt (goodfeature), silk
    /// (with --masks), or none. Default: orb,sift,gftt, or with --masks every detector folder
    /// found there.
    #[arg(long, value_delimiter = ',')]
    pub detectors: Vec<String>,
    /// Read masks from this tree (the dataset's mask root holding orb/, sift/, goodfeature/,
    /// silk/, or the folder `focusflow keypoints --dataset D --out` was given) instead of
    /// computing them.
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip missing or mis-sized predictions (counted, listed in OUT/skipped.txt).
    #[arg(long)]
    pub allow_missing: bool,
    /// Method name in the table (default: the name of the --pred folder).
    #[arg(long)]
    pub name: Option<String>,
    /// How key-point EPE is averaged over pairs: `pair` or `official` (Sintel: pooled per
    /// batch of 4 pairs as `evaluate.py`); see `focusflow eval --help`.
    #[arg(long, value_enum, default_value = "pair")]
    pub keypoint_mean: KeypointMean,
}

/// Runs `focusflow eval-flows`.
pub fn run(args: &EvalFlowsArgs) -> anyhow::Result<()> {
    ensure!(
        args.pred.is_dir(),
        "--pred {}: folder not found",
        args.pred.display()
    );
    let none = args
        .detectors
        .iter()
        .any(|d| d.eq_ignore_ascii_case("none"));
    let mask_root = args
        .masks
        .as_ref()
        .map(|m| resolve_mask_root(m, args.dataset));
    let kinds = match (none, &mask_root, args.detectors.is_empty()) {
        (true, _, _) => Vec::new(),
        (false, _, false) => parse_kinds(&args.detectors)?,
        (false, Some(root), true) => {
            let k = kinds_present(root);
            ensure!(
                !k.is_empty(),
                "--masks {}: no orb/, sift/, goodfeature/ or silk/ folder found",
                root.display()
            );
            k
        }
        (false, None, true) => parse_kinds(&["orb".into(), "sift".into(), "gftt".into()])?,
    };
    let split = Split::from(args.split);
    let passes = passes(args.dataset, args.pass);
    let method = args.name.clone().unwrap_or_else(|| {
        args.pred
            .canonicalize()
            .unwrap_or_else(|_| args.pred.clone())
            .file_name()
            .map_or("predictions".into(), |n| n.to_string_lossy().into_owned())
    });
    let mut job = FlowsJob {
        dataset: args.dataset,
        root: args.root.clone(),
        split,
        pass: passes[0],
        single_pass: passes.len() == 1,
        pred: args.pred.clone(),
        kinds,
        masks: mask_root,
        mask_out: args
            .out
            .join("masks")
            .join(tree_of(args.dataset).mask_folder()),
        allow_missing: args.allow_missing,
        method,
        progress: true,
        keypoint_mean: args.keypoint_mean,
    };
    let (mut reports, mut rows, mut skipped, mut notes) = (vec![], vec![], vec![], vec![]);
    for pass in passes {
        job.pass = pass;
        let r = evaluate_flows(&job)?;
        let note = format!(
            "{}: {} of {} pairs evaluated, {} predictions skipped (missing or mis-sized)",
            r.report.dataset,
            r.report.pairs,
            r.listed,
            r.skipped.len()
        );
        eprintln!("{}: {}", r.report.dataset, r.report.one_line());
        eprintln!("{note}");
        notes.push(note);
        for s in &r.skipped {
            skipped.push(format!("{}\t{}", s.file.display(), s.problem));
        }
        rows.extend(r.rows);
        reports.push(r.report);
    }
    let mut table = markdown_table(&reports);
    print!("{table}");
    table += "\n";
    for n in &notes {
        table += &format!("{n}\n");
    }
    let detectors: Vec<String> = job.kinds.iter().map(|k| k.folder_name().into()).collect();
    let files = [
        ("eval.md", table),
        ("eval.json", serde_json::to_string_pretty(&reports)?),
        ("per_image.csv", per_image_csv(&rows, &detectors)),
    ];
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for (file, text) in files {
        let p = args.out.join(file);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    let p = args.out.join("skipped.txt");
    if !skipped.is_empty() {
        std::fs::write(&p, skipped.join("\n") + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
        eprintln!(
            "{} skipped predictions listed in {}",
            skipped.len(),
            p.display()
        );
    } else if p.exists() {
        std::fs::remove_file(&p).with_context(|| format!("removing stale {}", p.display()))?;
    }
    Ok(())
}
