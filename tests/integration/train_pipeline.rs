//! The training pipeline end to end on a tiny synthetic FlyingChairs: exact resume after an
//! interruption, and clear errors for a missing dataset, a missing mask folder and a
//! checkpoint of another model.

use std::path::{Path, PathBuf};

use focusflow::data::keypoints::KeyPoint;
use focusflow::data::synthetic::{write_chairs, write_chairs_masks, SynthConfig};
use focusflow::train::config::Config;
use focusflow::train::trainer::{train, TrainOptions};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A 24-pair tree of 32x48 frames with a regular grid of "key points" as masks.
fn tiny_chairs(root: &Path) {
    let cfg = SynthConfig {
        pairs: 24,
        height: 32,
        width: 48,
        seed: 5,
        val_fraction: 0.25,
    };
    write_chairs(root, &cfg).unwrap();
    write_chairs_masks(root, "orb", |_| {
        (0..12)
            .map(|i| KeyPoint {
                x: 4.0 + 4.0 * i as f32,
                y: 8.0 + 2.0 * (i % 8) as f32,
                response: 1.0,
                size: 7.0,
            })
            .collect()
    })
    .unwrap();
}

fn config(root: &Path, model: &str, loss: &str) -> Config {
    let text = format!(
        "[TRAIN]\nDATA_ROOT = {root:?}\nNUM_STEPS = 4\nBATCH_SIZE = 2\nIMAGE_SIZE = [32, 48]\n\
         LOSS_TYPE = \"{loss}\"\nCHECKPOINT_FREQ = 2\n[MODEL]\nNAME = \"{model}\"\nSMALL = true\nITERS = 2\n\
         [CRITERION]\nVAL_MASKS = [\"orb\"]\n"
    );
    Config::parse(&text, Path::new("test.toml"), &[]).unwrap()
}

fn opts(run: &Path, resume: bool, max: Option<usize>) -> TrainOptions<'_> {
    TrainOptions {
        run,
        resume,
        progress: false,
        max_steps_now: max,
    }
}

#[test]
fn resume_reproduces_the_uninterrupted_run() {
    let root = temp_dir("resume");
    tiny_chairs(&root.join("data"));
    let cfg = config(&root.join("data"), "focusraft", "MixLoss");
    let full = train(&cfg, &opts(&root.join("full"), false, None)).unwrap();
    assert_eq!(full.records.len(), 4);
    assert!(full
        .records
        .iter()
        .all(|r| r.loss.is_finite() && !r.skipped));
    let report = full.validation.expect("chairs validation runs at the end");
    assert!(report.overall.epe.is_finite() && report.keypoints.contains_key("orb"));

    let run = root.join("interrupted");
    let first = train(&cfg, &opts(&run, false, Some(2))).unwrap();
    let rest = train(&cfg, &opts(&run, true, None)).unwrap();
    let losses: Vec<f64> = first
        .records
        .iter()
        .chain(&rest.records)
        .map(|r| r.loss)
        .collect();
    let expect: Vec<f64> = full.records.iter().map(|r| r.loss).collect();
    assert_eq!(
        losses, expect,
        "a resumed run must repeat the uninterrupted losses exactly"
    );
    assert!(run.join("loss_curve.png").is_file() && run.join("metrics.jsonl").is_file());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn missing_dataset_and_masks_are_named() {
    let root = temp_dir("missing");
    let cfg = config(&root.join("nowhere"), "raft", "EPELoss");
    let err = format!(
        "{:#}",
        train(&cfg, &opts(&root.join("run"), false, None))
            .err()
            .unwrap()
    );
    assert!(err.contains("nowhere"), "{err}");

    let data = root.join("data");
    write_chairs(
        &data,
        &SynthConfig {
            pairs: 8,
            height: 32,
            width: 48,
            seed: 1,
            val_fraction: 0.25,
        },
    )
    .unwrap();
    let cfg = config(&data, "focusraft", "MixLoss");
    let err = format!(
        "{:#}",
        train(&cfg, &opts(&root.join("run2"), false, None))
            .err()
            .unwrap()
    );
    assert!(
        err.contains("orb"),
        "the missing mask folder is named: {err}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn resuming_with_another_model_is_refused() {
    let root = temp_dir("other");
    tiny_chairs(&root.join("data"));
    let run = root.join("run");
    train(
        &config(&root.join("data"), "raft", "EPELoss"),
        &opts(&run, false, Some(2)),
    )
    .unwrap();
    let err = format!(
        "{:#}",
        train(
            &config(&root.join("data"), "focusraft", "MixLoss"),
            &opts(&run, true, None)
        )
        .err()
        .unwrap()
    );
    assert!(
        err.contains("raft-small") && err.contains("focusraft-small"),
        "{err}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// `FREEZE_MODULE` in `train`: the official `freeze_self` rule (frame encoders, motion encoder
/// and GRU frozen; CFE, fusion and flow head trained), applied with no `LOAD_MODULE` too, as
/// the official code does.
#[test]
fn prompt_tuning_updates_only_what_the_official_freezing_leaves() {
    use focusflow::train::checkpoint;
    use focusflow::train::model::FlowModel;
    let root = temp_dir("prompt");
    tiny_chairs(&root.join("data"));
    let mut cfg = config(&root.join("data"), "focusraft", "MixLoss");
    cfg.model.freeze_module = true;
    cfg.train.num_steps = 2;
    let run = root.join("run");
    train(&cfg, &opts(&run, false, None)).unwrap();
    let initial = FlowModel::from_config(&cfg).unwrap();
    let trained = FlowModel::from_config(&cfg).unwrap();
    let ckpt = checkpoint::latest(&run).unwrap().unwrap();
    trained
        .load(&ckpt.join("weights.safetensors"), true)
        .unwrap();
    for (name, frozen) in [
        ("fnet.conv1.weight", true),
        ("fnet.layer3.1.conv2.weight", true),
        ("cnet.conv2.bias", true),
        ("update_block.encoder.convc1.weight", true),
        ("update_block.gru.convz.weight", true),
        ("update_block.flow_head.conv2.weight", false),
        ("fnet.mask_conv1.weight", false),
        ("cnet.mask_layer1.0.conv1.weight", false),
    ] {
        let (a, b) = (initial.store.get(name), trained.store.get(name));
        assert!(a.is_some(), "{name}");
        assert_eq!(a == b, frozen, "{name}: frozen {frozen}");
    }
    // a net with no official freezing is refused before any step
    let mut pwc = config(&root.join("data"), "focuspwc", "MixLoss");
    pwc.model.freeze_module = true;
    let err = train(&pwc, &opts(&root.join("pwc"), false, None))
        .err()
        .expect("focuspwc has no prompt tuning")
        .to_string();
    assert!(err.contains("FREEZE_MODULE"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}
