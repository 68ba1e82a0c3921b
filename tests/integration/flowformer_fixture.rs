//! What the FlowFormer parity tests share (`flowformer_parity.rs`, basic encoders, and
//! `flowformer_twins_parity.rs`, Twins-SVT): the fixtures' small transformer dims, loading the
//! fixture's generated official weights strictly, the forward check of every iteration's flow
//! and the float64 check of one training step's loss and gradients.

use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile};
use focusflow::autograd::{Float, Tape};
use focusflow::losses::sequence::SequenceLoss;
use focusflow::losses::FlowTarget;
use focusflow::nets::flowformer::{FlowFormer, FlowFormerConfig};
use focusflow::nets::raft::update::UpdateConfig;
use focusflow::nets::raft::RaftInput;
use ndarray::{ArrayD, Axis, IxDyn};

use crate::fixture::float;
use crate::gen::{generated_for, meta};

/// GMA's index buffer, in the official state_dict, not kept here (`flowformer::load_weights`).
pub const REL_IND: &str = "memory_decoder.att.pos_emb.rel_ind";

pub fn fixture(name: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/fixtures/{name}.safetensors"));
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The fixture scripts' `FIXTURE` dims on top of `base`: E 16, K 4, D 32, query 16,
/// vert_c_dim 16, one encoder layer, 3 iterations.
pub fn small_dims(base: FlowFormerConfig) -> FlowFormerConfig {
    FlowFormerConfig {
        cost_latent_input_dim: 16,
        cost_latent_token_num: 4,
        cost_latent_dim: 32,
        query_latent_dim: 16,
        encoder_depth: 1,
        vert_c_dim: 16,
        update: UpdateConfig {
            corr_planes: 81 + 16,
            ..base.update.clone()
        },
        iters: 3,
        ..base
    }
}

/// Our network of `cfg` with the fixture's official weights, loaded strictly by official name
/// (a stored `rel_ind` is dropped as `flowformer::load_weights` does).
pub fn load<F: Float>(f: &SafetensorsFile, cfg: FlowFormerConfig) -> (ParamStore<F>, FlowFormer) {
    let store = ParamStore::<F>::new(0);
    let net = FlowFormer::new(&store.root(), cfg);
    let mut tensors = generated_for(f, &store.names());
    if let Some(rel_ind) = f.tensors.get(REL_IND) {
        tensors.insert(REL_IND.to_string(), rel_ind.clone());
    }
    let report = store
        .load_tensors(tensors, true, "fixture", |n| {
            (n != REL_IND).then(|| n.to_string())
        })
        .unwrap_or_else(|e| panic!("official names: {e}"));
    assert!(report.is_clean(), "{report}");
    (store, net)
}

/// The fixture's frames; with `mask1` stored, FocusFlow's point pattern (frame 1's key
/// points, the all-255 reference for `mask2`).
pub fn input<F: Float>(f: &SafetensorsFile) -> RaftInput<F> {
    RaftInput {
        image1: float(f, "image1"),
        image2: float(f, "image2"),
        mask1: f.tensors.contains_key("mask1").then(|| float(f, "mask1")),
        mask2: None,
        iters: meta(f, "iters"),
        flow_init: None,
    }
}

/// Max |a - b| over all elements (the shapes must agree).
pub fn max_diff<F: Float>(got: &ArrayD<F>, want: &ArrayD<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    got.iter()
        .zip(want)
        .fold(0.0, |m, (a, b)| m.max((a.as_f64() - b).abs()))
}

/// The context features and cost memory (where the fixture has them) within `tol_feat`,
/// every iteration's upsampled flow within `tol_flow` px.
pub fn check_forward<F: Float>(f: &SafetensorsFile, cfg: FlowFormerConfig, tol: [f64; 2]) {
    let [tol_feat, tol_flow] = tol;
    let (store, net) = load::<F>(f, cfg);
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, true);
    let out = net.forward(&ctx, &input(f)).expect("valid input");
    for (key, got) in [("out.context", &out.context), ("out.memory", &out.memory)] {
        if f.tensors.contains_key(key) {
            let d = max_diff(got.value(), &float::<f64>(f, key));
            eprintln!("{key}: max {d:.2e}");
            assert!(d <= tol_feat, "{key}: {d}");
        }
    }
    let flows = float::<f64>(f, "out.flow_up");
    assert_eq!(out.predictions.len(), flows.shape()[0]);
    for (i, p) in out.predictions.iter().enumerate() {
        let d = max_diff(p.value(), &flows.index_axis(Axis(0), i).to_owned());
        eprintln!("flow after iteration {}: max {d:.2e} px", i + 1);
        assert!(d <= tol_flow, "iteration {}: {d} px", i + 1);
    }
}

/// One training step in float64: RAFT's sequence loss (gamma 0.8, every pixel valid) to 1e-10
/// relative and the gradients of the fixture's `grad.*` tensors to 1e-9 of each gradient's
/// largest entry; at least `min_checked` of them.
pub fn check_gradients(f: &SafetensorsFile, cfg: FlowFormerConfig, min_checked: usize) {
    let (store, net) = load::<f64>(f, cfg);
    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let out = net.forward(&ctx, &input(f)).expect("valid input");
    let gt = float::<f64>(f, "flow_gt");
    let s = gt.shape().to_vec();
    let target = FlowTarget::new(gt, ArrayD::ones(IxDyn(&[s[0], s[2], s[3]]))).expect("target");
    let loss = SequenceLoss::default().loss(&out.predictions, &target);
    let want_loss = float::<f64>(f, "loss")[[0]];
    let got_loss = loss.value().iter().next().copied().expect("scalar");
    eprintln!("loss {got_loss} vs {want_loss}");
    assert!((got_loss - want_loss).abs() <= 1e-10 * want_loss.abs());
    let grads = ctx.into_gradients(loss.backward());
    let mut checked = 0;
    for (key, _) in f.tensors.iter().filter(|(k, _)| k.starts_with("grad.")) {
        let name = &key["grad.".len()..];
        let want = float::<f64>(f, key);
        let got = grads
            .get(name)
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let d = max_diff(got, &want);
        eprintln!("grad {name}: max {d:.2e} (scale {scale:.2e})");
        assert!(
            scale > 0.0 && d <= 1e-9 * scale,
            "{name}: {d} vs scale {scale}"
        );
        checked += 1;
    }
    assert!(checked >= min_checked, "{checked} gradients in the fixture");
}
