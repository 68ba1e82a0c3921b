//! PWC-Net's two feature warps (`nets::pwcnet::Warp`, `docs/pwcnet.md`) against PyTorch.
//!
//! Fixture (`scripts/fixtures/make_pwc_nvlabs_fixtures.py`): NVlabs `PWCDCNet` with the
//! exact warp (`x + flow`, mask `>= 0.9999`) and `script_pwc.py`'s test procedure on a
//! 100x140 pair (resized to 128x192), its random weights saved as NVlabs's `pwc_net.pth.tar`
//! is (NVlabs names under `state_dict`, legacy torch.save format). `pwcnet` loads them and
//! must reproduce every level and the estimate to 1e-3 px max, 1e-4 px mean, with its
//! default warp, in the library and through `focusflow infer`; the focusflow warp
//! (`x + flow W / (W - 1)`, mask `> 0.999`) on the same weights must not.

use std::path::PathBuf;

use crate::fixture::{fixture_png, float, pair_infer_args};
use focusflow::autograd::params::{read_safetensors, SafetensorsFile};
use focusflow::autograd::Tape;
use focusflow::train::config::Config;
use focusflow::train::model::{as4, FlowModel};
use ndarray::{ArrayD, Axis, IxDyn};

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pwc_pth")
        .join(name)
}

fn expected() -> SafetensorsFile {
    read_safetensors(&path("nvlabs_expected.safetensors")).expect("nvlabs_expected.safetensors")
}

/// Largest and mean absolute difference.
fn error(got: &ArrayD<f32>, want: &ArrayD<f32>) -> (f64, f64) {
    assert_eq!(got.shape(), want.shape());
    let (mut max, mut sum) = (0.0f64, 0.0f64);
    for (a, b) in got.iter().zip(want) {
        let d = (*a as f64 - *b as f64).abs();
        max = max.max(d);
        sum += d;
    }
    (max, sum / want.len() as f64)
}

/// `pwcnet` with `MODEL.PWC_WARP = warp` on the NVlabs checkpoint: the error in pixels of
/// levels 2..6 (the flows x 20, at 128x192) and of the estimate (100x140).
fn errors(warp: &str) -> Vec<(String, f64, f64)> {
    let fx = expected();
    let mut config = Config::default();
    config.model.name = "pwcnet".into();
    config.model.pwc_warp = warp.into();
    let m = FlowModel::from_config(&config).expect("builds");
    let loaded = m
        .load(&path("pwc_nvlabs.pth.tar"), true)
        .expect("loads strictly");
    assert_eq!(loaded.len(), 126);
    let (i1, i2) = (as4(float(&fx, "rgb1")), as4(float(&fx, "rgb2")));
    let tape = Tape::no_grad();
    let ctx = m.store.ctx(&tape, false);
    let pred = m.predict(&ctx, &i1, &i2, None, 1).expect("forward");
    assert_eq!(pred.multiscale.len(), 5);
    let mut out: Vec<_> = pred
        .multiscale
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let (max, mean) = error(
                &(f.value() * 20.0),
                &(float(&fx, &format!("flow{k}")) * 20.0),
            );
            (format!("level {}", k + 2), max, mean)
        })
        .collect();
    let (max, mean) = error(pred.flows[0].value(), &float(&fx, "estimate"));
    out.push(("estimate".into(), max, mean));
    for (what, max, mean) in &out {
        eprintln!("warp `{warp}` {what}: max {max:.3e} px, mean {mean:.3e} px");
    }
    out
}

#[test]
fn pwcnet_default_warp_reproduces_nvlabs_at_every_level() {
    for (what, max, mean) in errors("") {
        assert!(
            max <= 1e-3 && mean <= 1e-4,
            "{what}: max {max:e} mean {mean:e}"
        );
    }
}

#[test]
fn pwcnet_exact_warp_named_is_the_default_and_focusflow_is_not_nvlabs() {
    assert_eq!(errors("exact"), errors(""));
    let focus = errors("focusflow");
    // The fixture's net feels the warp (PyTorch: level 2 differs by 0.78 px, the estimate
    // by 0.47 px): far beyond the tolerance. Level 6 warps nothing.
    for (what, max, _) in &focus[..4] {
        assert!(
            *max > 0.05,
            "{what}: the focusflow warp is off by only {max} px"
        );
    }
    assert!(focus[5].1 > 0.1, "estimate: {}", focus[5].1);
}

#[test]
fn a_bad_pwc_warp_is_an_error_naming_the_key() {
    let mut config = Config::default();
    config.model.name = "pwcnet".into();
    config.model.pwc_warp = "sniklaus".into();
    let e = format!(
        "{:#}",
        FlowModel::from_config(&config).err().expect("refused")
    );
    assert!(
        e.contains("MODEL.PWC_WARP") && e.contains("`sniklaus`"),
        "{e}"
    );
}

/// `focusflow infer --model pwcnet` on the NVlabs checkpoint and PNG frames.
#[test]
fn infer_cli_pwcnet_on_nvlabs_weights_reproduces_nvlabs() {
    use focusflow::cli::infer::{run, InferArgs};
    use focusflow::data::io::flo::read_flo;

    let fx = expected();
    let dir = std::env::temp_dir().join(format!("focusflow_pwc_warp_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let png = |key: &str| fixture_png(&fx, key, &dir);
    let args = pair_infer_args(
        "pwcnet",
        path("pwc_nvlabs.pth.tar"),
        [png("rgb1"), png("rgb2")],
        dir.join("flow.flo"),
    );
    run(&args).expect("infer");
    let flow = read_flo(&args.out).expect("read flo"); // [H, W, 2]
    let want = float(&fx, "estimate")
        .index_axis(Axis(0), 0)
        .permuted_axes(IxDyn(&[1, 2, 0]))
        .to_owned();
    let (max, mean) = error(&flow.into_dyn(), &want);
    eprintln!("infer --model pwcnet: max {max:.3e} px, mean {mean:.3e} px");
    assert!(max <= 1e-3 && mean <= 1e-4, "max {max:e} mean {mean:e}");
    let bad = InferArgs {
        pwc_warp: Some("bilinear".into()),
        ..args
    };
    let e = format!("{:#}", run(&bad).unwrap_err());
    assert!(e.contains("unknown PWC warp `bilinear`"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
