//! `focusflow eval` end to end with a real (untrained) RAFT-small on a tiny KITTI tree whose
//! frames are not multiples of 8: the report files, the pictures of the first pair at the
//! right sizes, and weights of the other model refused with the key and the fix.

use std::path::{Path, PathBuf};

use super::*;
use crate::eval::fixtures::{config_text, kitti, temp_root};

fn args(root: &Path, model: &str, weights: &Path, out: Option<PathBuf>, viz: usize) -> EvalArgs {
    let config = root.join(format!("{model}.toml"));
    std::fs::write(&config, config_text(&root.join("data"), model)).unwrap();
    EvalArgs {
        config,
        weights: weights.to_path_buf(),
        dataset: EvalDataset::Kitti,
        split: SplitArg::Val,
        pass: None,
        out,
        json: None,
        save_viz: viz,
        iters: None,
        keypoint_mean: KeypointMean::Pair,
        overrides: Vec::new(),
    }
}

/// Fresh weights of `model` saved as safetensors.
fn weights(root: &Path, model: &str) -> PathBuf {
    let text = config_text(&root.join("data"), model);
    let cfg = Config::parse(&text, Path::new("t.toml"), &[]).unwrap();
    let path = root.join(format!("{model}.safetensors"));
    FlowModel::from_config(&cfg)
        .unwrap()
        .store
        .save_safetensors(&path)
        .unwrap();
    path
}

fn size(p: &Path) -> (u32, u32) {
    image::image_dimensions(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn eval_writes_the_report_and_the_first_pictures() {
    let root = temp_root("cli");
    let (h, w) = (30u32, 44u32);
    kitti(&root.join("data"), h as usize, w as usize);
    let raft = weights(&root, "raft");
    let out = root.join("out");
    run(&args(&root, "raft", &raft, Some(out.clone()), 1)).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    let r = &json[0];
    assert_eq!(r["dataset"], "kitti");
    assert_eq!(r["pairs"], 2);
    assert!(r["overall_epe"].as_f64().unwrap().is_finite());
    assert!(r["fl_all"].as_f64().unwrap() >= 0.0);
    assert!(r["keypoint_epe"]["orb"].as_f64().unwrap().is_finite());
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(md.starts_with("| model | dataset | Overall EPE | Fl-all (%) | ORB EPE | L_c |"));
    let viz = out.join("viz/kitti");
    assert_eq!(size(&viz.join("0000_flow_gt.png")), (w, h));
    assert_eq!(size(&viz.join("0000_flow_pred_orb.png")), (w, h));
    // the two frames side by side with an 8-px gap
    assert_eq!(size(&viz.join("0000_matches_orb.png")), (2 * w + 8, h));
    assert!(
        !viz.join("0001_flow_gt.png").exists(),
        "only the first N pairs"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// Full-size RAFT and FocusRAFT (`MODEL.SMALL = false`): RAFT-small's weights fit the narrow
/// FocusRAFT's encoders only, not the official FocusRAFT-small's.
fn full_size(mut a: EvalArgs) -> EvalArgs {
    a.overrides.push("MODEL.SMALL=false".into());
    a
}

#[test]
fn weights_of_the_other_model_are_refused_with_the_fix() {
    let root = temp_root("cli-weights");
    kitti(&root.join("data"), 24, 32);
    let full = ["MODEL.SMALL=false".to_string()];
    let weights = |model: &str| {
        let text = config_text(&root.join("data"), model);
        let cfg = Config::parse(&text, Path::new("t.toml"), &full).unwrap();
        let path = root.join(format!("{model}.safetensors"));
        FlowModel::from_config(&cfg)
            .unwrap()
            .store
            .save_safetensors(&path)
            .unwrap();
        path
    };
    let raft = weights("raft");
    let focus = weights("focusraft");
    let err = format!(
        "{:#}",
        run(&full_size(args(&root, "focusraft", &raft, None, 0))).unwrap_err()
    );
    assert!(!err.contains('\n'), "{err}");
    assert!(
        err.contains("raft.safetensors") && err.contains("missing (e.g. `"),
        "{err}"
    );
    assert!(
        err.contains("mask_") && err.contains("MODEL.NAME = \"raft\""),
        "{err}"
    );
    let err = format!(
        "{:#}",
        run(&full_size(args(&root, "raft", &focus, None, 0))).unwrap_err()
    );
    assert!(err.contains("unexpected (e.g. `"), "{err}");
    assert!(err.contains("MODEL.NAME = \"focusraft\""), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}
