//! Published PWC-Net / FocusPWC-Net checkpoint layouts load through the one name
//! normalisation (`nets::pwcnet::weights`) on the path `train` (`LOAD_MODULE`) and `eval`
//! use (`FlowModel::load`), and the loaded networks reproduce PyTorch's flows.
//!
//! Fixtures (`scripts/fixtures/make_pwc_pth_fixtures.py`): sniklaus/pytorch-pwc's
//! `module*`-named bare state_dict in both torch.save formats, and the official FocusFlow
//! DDP training checkpoint (`{'step', 'model': {'module.net...'}, 'optimizer', ...}`). Their
//! references warp with the focusflow warp (sniklaus `run.py` before 2023, the official
//! `ff_pwcnet.py`), so `pwcnet` runs with `MODEL.PWC_WARP = focusflow` here (its default
//! exact warp on NVlabs-named weights: `pwc_warp.rs`).

use std::path::PathBuf;

use crate::fixture::float;
use focusflow::autograd::params::{read_safetensors, SafetensorsFile};
use focusflow::autograd::Tape;
use focusflow::train::config::Config;
use focusflow::train::model::{as4, FlowModel};
use ndarray::ArrayD;

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pwc_pth")
        .join(name)
}

fn expected() -> SafetensorsFile {
    read_safetensors(&path("expected.safetensors")).expect("expected.safetensors")
}

/// `name` with the fixtures' focusflow warp.
fn model(name: &str) -> FlowModel {
    let mut config = Config::default();
    config.model.name = name.into();
    config.model.pwc_warp = "focusflow".into();
    FlowModel::from_config(&config).expect("builds")
}

/// The largest absolute difference and the reference's largest absolute value.
fn error(got: &ArrayD<f32>, want: &ArrayD<f32>) -> (f32, f32) {
    assert_eq!(got.shape(), want.shape());
    let scale = want.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
    (err, scale)
}

/// Loads `file` strictly into `name`, runs `predict` on the fixture's RGB 0..255 50x70 pair
/// (the net's own convention; resized to 64x128) and compares the five flows with
/// `prefix_flow{k}` and the full-resolution estimate with `prefix_estimate`.
fn check(name: &str, file: &str, prefix: &str) {
    let fx = expected();
    let m = model(name);
    let loaded = m.load(&path(file), true).expect("loads strictly");
    assert_eq!(loaded.len(), m.store.names().len());
    let (i1, i2) = (as4(float(&fx, "rgb1")), as4(float(&fx, "rgb2")));
    let mask = as4(float(&fx, "mask1"));
    let tape = Tape::no_grad();
    let ctx = m.store.ctx(&tape, false);
    let pred = m.predict(&ctx, &i1, &i2, Some(&mask), 1).expect("forward");
    let mut pairs: Vec<(String, ArrayD<f32>)> = pred
        .multiscale
        .iter()
        .enumerate()
        .map(|(k, f)| (format!("{prefix}_flow{k}"), f.value().clone()))
        .collect();
    assert_eq!(pairs.len(), 5);
    pairs.push((format!("{prefix}_estimate"), pred.flows[0].value().clone()));
    for (key, got) in pairs {
        let (err, scale) = error(&got, &float(&fx, &key));
        eprintln!("{file} {key}: max abs error {err:.3e} of {scale:.3e}");
        assert!(
            scale > 0.0 && err <= 1e-4 * scale.max(1.0),
            "{file} {key}: {err}"
        );
    }
}

#[test]
fn sniklaus_zip_checkpoint_reproduces_pytorch() {
    check("pwcnet", "pwc_sniklaus.pth", "pwc");
}

#[test]
fn sniklaus_legacy_checkpoint_reproduces_pytorch() {
    check("pwcnet", "pwc_sniklaus_legacy.pth", "pwc");
}

#[test]
fn official_focuspwc_ddp_checkpoint_reproduces_pytorch() {
    check("focuspwc", "focuspwc_official.pth.tar", "focuspwc");
}

#[test]
fn pwc_weights_in_focuspwc_fill_the_ffe_and_branch_init_copies_them() {
    // LOAD_MODULE of a PWC-Net checkpoint into FocusPWC: the host network loads, the CFE and
    // fusion units are reported missing; LOAD_MODULE_TO_BRANCH then copies netOne..netSix
    // into mask_netOne..mask_netSix (3 convs x weight, bias x 6 levels).
    let m = model("focuspwc");
    let before = m.store.get("netExtractor.mask_netSix.4.weight").unwrap();
    let loaded = m.load(&path("pwc_sniklaus.pth"), false).expect("loads");
    assert_eq!(loaded.len(), 126);
    assert!(!loaded
        .iter()
        .any(|n| n.contains("mask_") || n.contains("fusion")));
    assert!(m.load(&path("pwc_sniklaus.pth"), true).is_err());
    assert_eq!(m.copy_ffe_to_cfe().expect("same shapes").len(), 36);
    for lvl in ["netOne.0.weight", "netThr.2.bias", "netSix.4.weight"] {
        let ffe = m.store.get(&format!("netExtractor.{lvl}")).unwrap();
        let cfe = m.store.get(&format!("netExtractor.mask_{lvl}")).unwrap();
        assert_eq!(ffe, cfe, "{lvl}");
    }
    assert_ne!(
        before,
        m.store.get("netExtractor.mask_netSix.4.weight").unwrap()
    );
}

#[test]
fn a_checkpoint_of_the_other_network_is_refused_naming_tensors() {
    let e = model("pwcnet")
        .load(&path("focuspwc_official.pth.tar"), true)
        .unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("focuspwc_official.pth.tar"), "{msg}");
    assert!(msg.contains("mask_netOne"), "{msg}");
}
