//! `focusflow bench mechanism` end to end on a tiny synthetic FlyingChairs: the fine-tunes of
//! every lambda x mu from one finished run, lambda = 0 being L_p, the report and the plot,
//! a second call reading the runs back, and clear errors for an unfinished run and an unknown
//! CPCL side.

use std::path::{Path, PathBuf};

use focusflow::data::keypoints::KeyPoint;
use focusflow::data::synthetic::{write_chairs, write_chairs_masks, SynthConfig};
use focusflow::experiments::mechanism::{run_mechanism, MechanismPlan};
use focusflow::train::config::Config;
use focusflow::train::trainer::{train, TrainOptions};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-mechanism-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// 24 pairs of 32x48 with a grid of key points, and a RAFT-small trained 2 steps on them.
fn pretrained(root: &Path) -> PathBuf {
    let data = root.join("data");
    write_chairs(
        &data,
        &SynthConfig {
            pairs: 24,
            height: 32,
            width: 48,
            seed: 5,
            val_fraction: 0.25,
        },
    )
    .unwrap();
    write_chairs_masks(&data, "orb", |_| {
        (0..12)
            .map(|i| KeyPoint {
                x: 4.0 + 3.0 * i as f32,
                y: 6.0 + 2.0 * (i % 8) as f32,
                response: 1.0,
                size: 7.0,
            })
            .collect()
    })
    .unwrap();
    let text = format!(
        "[TRAIN]\nDATA_ROOT = {data:?}\nNUM_STEPS = 2\nBATCH_SIZE = 2\nIMAGE_SIZE = [32, 48]\n\
         [MODEL]\nNAME = \"raft\"\nSMALL = true\nITERS = 2\n[CRITERION]\nVAL_MASKS = [\"orb\"]\n\
         VAL_ITERS = 2\n"
    );
    let config = Config::parse(&text, Path::new("test.toml"), &[]).unwrap();
    let run = root.join("pretrain");
    train(
        &config,
        &TrainOptions {
            run: &run,
            resume: false,
            progress: false,
            max_steps_now: None,
        },
    )
    .unwrap();
    run
}

fn plan(lambdas: Vec<f64>, mus: Vec<usize>) -> MechanismPlan {
    MechanismPlan {
        steps: 3,
        lambdas,
        mus,
        seed: 1,
    }
}

#[test]
fn every_lambda_and_mu_is_fine_tuned_and_reported() {
    let root = temp_dir("runs");
    let from = pretrained(&root);
    let out = root.join("mechanism");
    let report = run_mechanism(&from, &out, &plan(vec![0.0, 4.0], vec![1, 9])).unwrap();
    let md = std::fs::read_to_string(&report).unwrap();
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| l.starts_with("| 0 ") || l.starts_with("| 4 "))
        .collect();
    assert_eq!(rows.len(), 3, "{md}");
    assert!(rows[2].starts_with("| 4 | 9 | 1.5 |"), "{md}");
    assert!(out.join("mechanism.png").metadata().unwrap().len() > 1000);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("mechanism.json")).unwrap())
            .unwrap();
    assert_eq!(json.as_array().unwrap().len(), 3);
    // each fine-tune starts from the run and trains with its own loss
    let cfg = std::fs::read_to_string(out.join("runs/lambda4-mu9/config.toml")).unwrap();
    let cfg: Config = toml::from_str(&cfg).unwrap();
    assert_eq!((cfg.train.loss_lamda, cfg.train.loss_kernel_size), (4.0, 9));
    assert_eq!(
        Path::new(&cfg.model.load_module),
        from.canonicalize().unwrap()
    );
    // lambda = 0 is L_p: an EPELoss fine-tune with the same config reaches the same EPE
    let zero = std::fs::read_to_string(out.join("runs/lambda0/config.toml")).unwrap();
    let mut lp: Config = toml::from_str(&zero).unwrap();
    lp.train.loss_type = "EPELoss".into();
    let lp_run = root.join("lp");
    let summary = train(
        &lp,
        &TrainOptions {
            run: &lp_run,
            resume: false,
            progress: false,
            max_steps_now: None,
        },
    )
    .unwrap();
    let lp_epe = summary.validation.unwrap().overall_epe;
    let zero_epe = json[0]["overall_epe"].as_f64().unwrap();
    assert!(
        (lp_epe - zero_epe).abs() <= 1e-6 * lp_epe,
        "{lp_epe} vs {zero_epe}"
    );
    // a second call reads the finished runs back: same report
    let metrics = out.join("runs/lambda0/metrics.jsonl");
    let before = std::fs::metadata(&metrics).unwrap().modified().unwrap();
    run_mechanism(&from, &out, &plan(vec![0.0, 4.0], vec![1, 9])).unwrap();
    assert_eq!(std::fs::read_to_string(&report).unwrap(), md);
    assert_eq!(
        std::fs::metadata(&metrics).unwrap().modified().unwrap(),
        before
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn an_unfinished_run_and_an_unknown_side_are_refused() {
    let root = temp_dir("errors");
    std::fs::create_dir_all(&root).unwrap();
    let e = run_mechanism(&root, &root.join("m"), &plan(vec![1.0], vec![1])).unwrap_err();
    assert!(format!("{e:#}").contains("config.toml"), "{e:#}");
    let e = run_mechanism(&root, &root.join("m"), &plan(vec![1.0], vec![7])).unwrap_err();
    assert!(
        format!("{e:#}").contains("--mus 7: no official sigma"),
        "{e:#}"
    );
    let e = run_mechanism(&root, &root.join("m"), &plan(vec![-1.0], vec![1])).unwrap_err();
    assert!(format!("{e:#}").contains("--lambdas"), "{e:#}");
    let _ = std::fs::remove_dir_all(&root);
}
