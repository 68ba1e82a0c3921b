//! PWC-Net and FocusPWC-Net (1x1conv fusion) against the PyTorch reference layout (`scripts/fixtures/make_pwc_fixtures.py`):
//! every level's flow and the final estimate within 1e-3 px. The weights are not stored in the
//! fixture (37 MB); both sides fill them from the same formula (see the script).

use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile};
use focusflow::autograd::{Tape, Var};
use focusflow::nets::cce::FusionType;
use focusflow::nets::pwcnet::{estimate, PwcNet};
use ndarray::{ArrayD, IxDyn};

fn fixture(name: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn float(f: &SafetensorsFile, key: &str) -> ArrayD<f32> {
    let t = f
        .tensors
        .get(key)
        .unwrap_or_else(|| panic!("fixture has no {key}"));
    t.to_float::<f32>().expect("float tensor")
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

/// Checks a fixture; `fusion` selects FocusPWC-Net (masks read from the fixture).
fn check(name: &str, fusion: Option<FusionType>) {
    let fx = fixture(name);
    let store = ParamStore::<f32>::new(0);
    let net = PwcNet::new(&store.root(), fusion);
    for name in store.param_names() {
        let shape = store.get(&name).expect("registered").shape().to_vec();
        store
            .set(&name, formula(&name, &shape))
            .expect("same shape");
    }
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let (i1, i2) = (float(&fx, "image1"), float(&fx, "image2"));
    let masks = fusion.map(|_| (float(&fx, "mask1"), float(&fx, "mask2")));
    let mv = masks
        .as_ref()
        .map(|(a, b)| (Var::constant(a.clone()), Var::constant(b.clone())));
    let out = net
        .forward(
            &ctx,
            &Var::constant(i1.clone()),
            &Var::constant(i2.clone()),
            mv.as_ref().map(|(a, b)| (a, b)),
        )
        .expect("valid input");
    for (k, flow) in out.flows.iter().enumerate() {
        // Units of 20 px: compare in pixels.
        let err = 20.0 * max_abs(flow.value(), &float(&fx, &format!("flow{k}")));
        eprintln!("{name} level {}: max abs error {err:.3e} px", k + 2);
        assert!(err <= 1e-3, "level {} flow differs by {err} px", k + 2);
    }
    let est =
        estimate(&net, &ctx, &i1, &i2, masks.as_ref().map(|(a, b)| (a, b))).expect("valid input");
    let err = max_abs(&est, &float(&fx, "estimate"));
    eprintln!("{name} estimate: max abs error {err:.3e} px");
    assert!(err <= 1e-3, "estimate differs by {err} px");
}

#[test]
fn pwc_parity_every_level_and_estimate() {
    check("pwc_small.safetensors", None);
}

#[test]
fn focuspwc_parity_every_level_and_estimate() {
    check("focuspwc_small.safetensors", Some(FusionType::Conv1x1));
}
