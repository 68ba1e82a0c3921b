//! The loss mechanism check (the paper's lambda / mu ablation, Fig. 8 and the mix-loss rows of
//! its loss table): from one trained checkpoint, RAFT fine-tuned with `L_mix = L_p + lambda
//! L_cpcl` (Eq. 4) for several lambda and CPCL neighbourhoods mu (Eq. 5), all else equal.
//! If the key-point term reaches the key points, ORB EPE falls as lambda grows while Overall
//! EPE moves less. RAFT is the host so that only the loss changes (no CCE, no input masks).
//!
//! `focusflow bench mechanism --from RUN --out DIR` writes `DIR/mechanism.md`,
//! `mechanism.json` and `mechanism.png`; every fine-tune is a run folder under `DIR/runs/`,
//! read back when finished, resumed when interrupted.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::json;

use super::runs::{execute, run_root, RunSpec};
use crate::train::config::{Config, Optimizer};
use crate::viz::plot::{line_plot, Plot, Series};

/// What to fine-tune.
#[derive(Clone, Debug)]
pub struct MechanismPlan {
    /// Steps of every fine-tune.
    pub steps: usize,
    /// The mix loss's lambda values (0 is L_p, one run for every mu).
    pub lambdas: Vec<f64>,
    /// CPCL's neighbourhood sides, each with the official sigma of [`official_sigma`].
    pub mus: Vec<usize>,
    /// The fine-tunes' seed.
    pub seed: u64,
}

/// The sigma the official configs pair with a CPCL side mu (`ablation/loss/mixloss_1_<mu>_<sigma>`:
/// 1 / 0.01, 5 / 0.8, 9 / 1.5, 13 / 2, 21 / 3.5; `ffraft_cpcl`: 31 / 5).
pub fn official_sigma(mu: usize) -> Option<f64> {
    match mu {
        1 => Some(0.01),
        5 => Some(0.8),
        9 => Some(1.5),
        13 => Some(2.0),
        21 => Some(3.5),
        31 => Some(5.0),
        _ => None,
    }
}

/// One fine-tune's result.
#[derive(Clone, Debug)]
pub struct MechanismRow {
    pub lambda: f64,
    /// `None` for lambda = 0 (no CPCL term).
    pub mu: Option<usize>,
    pub overall: f64,
    pub orb: f64,
    /// Median gradient norm before clipping over the fine-tune's steps.
    pub grad_norm: f64,
}

/// The fine-tunes of `plan`: `(lambda, mu)`, lambda = 0 once.
fn cells(plan: &MechanismPlan) -> Vec<(f64, Option<usize>)> {
    let mut cells = Vec::new();
    for &lambda in &plan.lambdas {
        if lambda == 0.0 {
            cells.push((0.0, None));
        } else {
            cells.extend(plan.mus.iter().map(|&mu| (lambda, Some(mu))));
        }
    }
    cells
}

/// The run of one fine-tune from the run folder `from` with config `base`.
fn spec(
    base: &Config,
    from: &Path,
    plan: &MechanismPlan,
    lambda: f64,
    mu: Option<usize>,
) -> RunSpec {
    let mut c = base.clone();
    c.global.seed = plan.seed;
    c.model.name = "raft".into();
    let t = &mut c.train;
    t.num_steps = plan.steps;
    t.loss_type = "MixLoss".into();
    t.loss_lamda = lambda;
    t.mask_type = "orb".into();
    let mu_value = mu.unwrap_or(1);
    t.loss_kernel_size = mu_value;
    t.loss_sigma = official_sigma(mu_value).unwrap_or(0.01);
    c.criterion.val_masks = vec!["orb".into()];
    let lr = Optimizer::default().lr;
    c.optimizer.lr = lr;
    c.scheduler.lr = lr;
    let name = match mu {
        Some(mu) => format!("lambda{lambda}-mu{mu}"),
        None => "lambda0".into(),
    };
    RunSpec {
        name,
        config: c,
        parent: Some(from.to_string_lossy().into_owned()),
    }
}

/// Runs the check from the finished run folder `from` into `out`; returns the report's path.
pub fn run_mechanism(from: &Path, out: &Path, plan: &MechanismPlan) -> Result<PathBuf> {
    for &mu in &plan.mus {
        if official_sigma(mu).is_none() {
            bail!("--mus {mu}: no official sigma for this side (1, 5, 9, 13, 21, 31)");
        }
    }
    if plan.lambdas.iter().any(|l| !l.is_finite() || *l < 0.0) {
        bail!("--lambdas: every lambda must be finite and at least 0");
    }
    let from = from
        .canonicalize()
        .with_context(|| format!("--from {}", from.display()))?;
    let saved = from.join("config.toml");
    let text = std::fs::read_to_string(&saved)
        .with_context(|| format!("reading {} (--from names a run folder)", saved.display()))?;
    let base: Config =
        toml::from_str(&text).with_context(|| format!("{}: not a run config", saved.display()))?;
    if !from.join("validation.json").exists() {
        bail!(
            "{}: the run has not finished (no validation.json)",
            from.display()
        );
    }
    let out = &run_root(out)?;
    let root = out.join("runs");
    let cells = cells(plan);
    let mut rows = Vec::new();
    for (k, &(lambda, mu)) in cells.iter().enumerate() {
        let spec = spec(&base, &from, plan, lambda, mu);
        println!("[{}/{}] {}", k + 1, cells.len(), spec.name);
        let result = execute(&spec, &root, true)?;
        println!("      {}", result.report.one_line());
        let mut norms: Vec<f64> = result
            .records
            .iter()
            .map(|r| r.grad_norm)
            .filter(|g| g.is_finite())
            .collect();
        norms.sort_by(f64::total_cmp);
        rows.push(MechanismRow {
            lambda,
            mu,
            overall: result.report.overall_epe,
            orb: result
                .report
                .keypoint_epe
                .get("orb")
                .copied()
                .unwrap_or(f64::NAN),
            grad_norm: norms.get(norms.len() / 2).copied().unwrap_or(f64::NAN),
        });
    }
    write_report(out, &from, plan, &rows)
}

/// `mechanism.md`, `mechanism.json`, `mechanism.png`.
fn write_report(
    out: &Path,
    from: &Path,
    plan: &MechanismPlan,
    rows: &[MechanismRow],
) -> Result<PathBuf> {
    let mut md = format!(
        "# Mix-loss mechanism check\n\nRAFT fine-tuned {} steps (seed {}) from `{}` with \
         L_mix = L_p + lambda L_cpcl; CPCL's mu with the official sigma; ORB key points. \
         `ORB / Overall`: the key-point error relative to the whole frame.\n\n\
         | lambda | mu | sigma | Overall EPE | ORB EPE | ORB / Overall | median grad norm |\n\
         |---|---|---|---|---|---|---|\n",
        plan.steps,
        plan.seed,
        from.display()
    );
    for r in rows {
        let (mu, sigma) = match r.mu {
            Some(mu) => (
                mu.to_string(),
                format!("{}", official_sigma(mu).unwrap_or(f64::NAN)),
            ),
            None => ("-".into(), "-".into()),
        };
        md += &format!(
            "| {} | {mu} | {sigma} | {:.3} | {:.3} | {:.3} | {:.1} |\n",
            r.lambda,
            r.overall,
            r.orb,
            r.orb / r.overall,
            r.grad_norm
        );
    }
    let path = out.join("mechanism.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    let json: Vec<_> = rows
        .iter()
        .map(|r| json!({"lambda": r.lambda, "mu": r.mu, "overall_epe": r.overall, "orb_epe": r.orb, "median_grad_norm": r.grad_norm}))
        .collect();
    let json_path = out.join("mechanism.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    plot(out, plan, rows)?;
    Ok(path)
}

/// ORB and Overall EPE against log2(1 + lambda), one pair of lines per mu (each starting at
/// the shared lambda = 0 run).
fn plot(out: &Path, plan: &MechanismPlan, rows: &[MechanismRow]) -> Result<()> {
    const COLOURS: [[u8; 3]; 6] = [
        [31, 119, 180],
        [214, 39, 40],
        [44, 160, 44],
        [148, 103, 189],
        [255, 127, 14],
        [23, 190, 207],
    ];
    let x = |l: f64| (1.0 + l).log2();
    let line = |mu: usize, f: fn(&MechanismRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.mu.is_none() || r.mu == Some(mu))
            .map(|r| (x(r.lambda), f(r)))
            .collect()
    };
    let mut points = Vec::new();
    let mut labels = Vec::new();
    for &mu in &plan.mus {
        points.push(line(mu, |r| r.orb));
        labels.push(format!("ORB EPE, mu {mu}"));
        points.push(line(mu, |r| r.overall));
        labels.push(format!("Overall EPE, mu {mu}"));
    }
    let series: Vec<Series> = points
        .iter()
        .zip(&labels)
        .enumerate()
        .map(|(i, (p, l))| Series::new(p, COLOURS[i % COLOURS.len()], l))
        .collect();
    line_plot(
        &out.join("mechanism.png"),
        &Plot {
            title: "RAFT fine-tuned with L_p + lambda L_cpcl",
            x_label: "log2(1 + lambda)   (0: L_p alone)",
            y_label: "validation EPE (px)",
            log_y: false,
        },
        &series,
    )
    .context("drawing mechanism.png")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_zero_is_one_run_and_each_cell_sets_its_loss() {
        let plan = MechanismPlan {
            steps: 5,
            lambdas: vec![0.0, 1.0, 4.0],
            mus: vec![1, 9],
            seed: 3,
        };
        let c = cells(&plan);
        assert_eq!(
            c,
            [
                (0.0, None),
                (1.0, Some(1)),
                (1.0, Some(9)),
                (4.0, Some(1)),
                (4.0, Some(9))
            ]
        );
        let base = Config::default();
        let s = spec(&base, Path::new("/p"), &plan, 4.0, Some(9));
        assert_eq!(s.name, "lambda4-mu9");
        let t = &s.config.train;
        assert_eq!(
            (t.loss_lamda, t.loss_kernel_size, t.loss_sigma, t.num_steps),
            (4.0, 9, 1.5, 5)
        );
        assert_eq!(s.parent.as_deref(), Some("/p"));
        let zero = spec(&base, Path::new("/p"), &plan, 0.0, None);
        assert_eq!(
            (zero.name.as_str(), zero.config.train.loss_lamda),
            ("lambda0", 0.0)
        );
    }
}
