//! PWC-Net (sniklaus convention, 64x64) and FocusPWC-Net (1x1conv fusion, the official
//! FocusFlow convention: RGB 0..255, flows in pixels, 50x70 resized to 64x128) against the
//! PyTorch references (`scripts/fixtures/make_pwc_fixtures.py`): every level's flow and the
//! test-mode estimate within 1e-4 of the reference's largest value. The weights are not stored in the
//! fixture (37 MB); both sides fill them from the same formula (see the script). Both
//! references warp with the focusflow warp (`x + flow W / (W - 1)`: sniklaus `run.py` before
//! 2023, the official `ff_pwcnet.py`), FocusPWC's default; PWC-Net runs it by `with_warp`
//! (its default, NVlabs's exact warp, is checked by `pwc_warp.rs`).

use std::path::PathBuf;

use crate::fixture::float;
use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile};
use focusflow::autograd::Tape;
use focusflow::nets::cce::FusionType;
use focusflow::nets::pwcnet::{estimate_with_outputs, PwcConfig, PwcNet, Warp};
use ndarray::{ArrayD, Axis, IxDyn};

fn fixture(name: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The script's `formula(name, shape)`.
fn formula(name: &str, shape: &[usize]) -> ArrayD<f32> {
    let bound = if shape.len() == 4 {
        1.0 / ((shape[1] * shape[2] * shape[3]) as f64).sqrt()
    } else {
        0.05
    };
    let offset = (name.bytes().map(|b| b as u64).sum::<u64>() % 1000) as f64 / 1000.0;
    let mut i = 0u64;
    ArrayD::from_shape_simple_fn(IxDyn(shape), || {
        i += 1;
        let v = 0.618_033_988_749_894_9 * i as f64 + offset;
        (bound * (2.0 * (v - v.floor()) - 1.0)) as f32
    })
}

fn max_abs(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f32 {
    assert_eq!(a.shape(), b.shape());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Checks a fixture; `fusion` selects FocusPWC-Net (official convention, masks from the
/// fixture's one-channel `mask1` as `init_mask` 'point' makes them) over PWC-Net (sniklaus).
fn check(name: &str, fusion: Option<FusionType>) {
    let fx = fixture(name);
    let store = ParamStore::<f32>::new(0);
    let config = fusion.map_or(PwcConfig::pwcnet(), PwcConfig::focuspwc);
    assert_eq!(config.warp, fusion.map_or(Warp::Exact, |_| Warp::FocusFlow));
    let config = config.with_warp(Some(Warp::FocusFlow));
    let net = PwcNet::new(&store.root(), config);
    for name in store.param_names() {
        let shape = store.get(&name).expect("registered").shape().to_vec();
        store
            .set(&name, formula(&name, &shape))
            .expect("same shape");
    }
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let (i1, i2) = (float(&fx, "rgb1"), float(&fx, "rgb2"));
    let masks = fusion.map(|_| {
        let m = float(&fx, "mask1");
        let m1 = ndarray::concatenate(Axis(1), &[m.view(), m.view(), m.view()]).unwrap();
        let m2 = ArrayD::from_elem(m1.raw_dim(), 255.0f32);
        (m1, m2)
    });
    let (out, est) =
        estimate_with_outputs(&net, &ctx, &i1, &i2, masks.as_ref().map(|(a, b)| (a, b)))
            .expect("valid input");
    // Compare in pixels, relative to the reference's largest value.
    let unit = config.convention.flow_unit() as f32;
    let mut pairs: Vec<(String, ArrayD<f32>, ArrayD<f32>)> = out
        .flows
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let want = float(&fx, &format!("flow{k}"));
            (format!("level {}", k + 2), f.value() * unit, want * unit)
        })
        .collect();
    pairs.push(("estimate".into(), est, float(&fx, "estimate")));
    for (what, got, want) in pairs {
        let scale = want.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        let err = max_abs(&got, &want);
        eprintln!("{name} {what}: max abs error {err:.3e} px of {scale:.3e}");
        assert!(
            scale > 0.0 && err <= 1e-4 * scale.max(1e-2),
            "{what} differs by {err} px"
        );
    }
}

#[test]
fn pwc_parity_every_level_and_estimate() {
    check("pwc_small.safetensors", None);
}

#[test]
fn focuspwc_official_convention_parity_every_level_and_estimate() {
    check("focuspwc_small.safetensors", Some(FusionType::Conv1x1));
}
