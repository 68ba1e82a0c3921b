//! Published PWC-Net / FocusPWC-Net checkpoint layouts load through the one name
//! normalisation (`nets::pwcnet::weights`) on the path `train` (`LOAD_MODULE`) and `eval`
//! use (`FlowModel::load`), and the loaded networks reproduce PyTorch's flows.
//!
//! Fixtures (`scripts/fixtures/make_pwc_pth_fixtures.py`): sniklaus/pytorch-pwc's
//! `module*`-named bare state_dict in both torch.save formats, and the official FocusFlow
//! DDP training checkpoint (`{'step', 'model': {'module.net...'}, 'optimizer', ...}`).

use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, SafetensorsFile};
use focusflow::autograd::Tape;
use focusflow::train::config::Config;
use focusflow::train::model::{as4, FlowModel};
use ndarray::{s, ArrayD, Axis};

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pwc_pth")
        .join(name)
}

fn expected() -> SafetensorsFile {
    read_safetensors(&path("expected.safetensors")).expect("expected.safetensors")
}

fn float(f: &SafetensorsFile, key: &str) -> ArrayD<f32> {
    let t = f.tensors.get(key).unwrap_or_else(|| panic!("no {key}"));
    t.to_float::<f32>().expect("float tensor")
}

fn model(name: &str) -> FlowModel {
    let mut config = Config::default();
    config.model.name = name.into();
    FlowModel::from_config(&config).expect("builds")
}

/// The fixture's network inputs (BGR in [0, 1]) back as the RGB 0..255 images `predict` takes.
fn rgb255(bgr: &ArrayD<f32>) -> ndarray::Array4<f32> {
    let mut rgb = bgr.mapv(|v| v * 255.0);
    rgb.invert_axis(Axis(1));
    as4(rgb.as_standard_layout().to_owned())
}

/// Loads `file` strictly into `name` and compares the five flows with `prefix_flow{k}`.
fn check(name: &str, file: &str, prefix: &str) {
    let fx = expected();
    let m = model(name);
    let loaded = m.load(&path(file), true).expect("loads strictly");
    assert_eq!(loaded.len(), m.store.names().len());
    let (i1, i2) = (rgb255(&float(&fx, "image1")), rgb255(&float(&fx, "image2")));
    let mask = as4(float(&fx, "mask1")
        .slice(s![.., 0..1, .., ..])
        .to_owned()
        .into_dyn());
    let tape = Tape::no_grad();
    let ctx = m.store.ctx(&tape, false);
    let pred = m.predict(&ctx, &i1, &i2, Some(&mask), 1).expect("forward");
    for (k, flow) in pred.multiscale.iter().enumerate() {
        let want = float(&fx, &format!("{prefix}_flow{k}"));
        let scale = want.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        let err = flow
            .value()
            .iter()
            .zip(&want)
            .fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
        eprintln!(
            "{file} level {}: max abs error {err:.3e} of {scale:.3e}",
            k + 2
        );
        assert!(
            scale > 0.0 && err <= 1e-4 * scale.max(1.0),
            "{file} level {}: {err}",
            k + 2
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
    assert_eq!(m.copy_ffe_to_cfe(&loaded), 36);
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
