//! One training step of FocusRAFT against PyTorch (official code, train mode, 3 iterations,
//! RAFT's sequence loss with gamma 0.8), in float64 on both sides: the loss, selected gradients, the L2 norm of every
//! parameter's gradient and the BatchNorm running statistics after the step.
//! Fixture: `scripts/fixtures/make_raft_fixtures.py` (`focusraft_grad.safetensors`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, StoredTensor};
use focusflow::autograd::{Tape, Var};
use focusflow::nets::raft::weights::load_state_dict;
use focusflow::nets::raft::{CceConfig, Raft, RaftConfig, RaftInput};
use ndarray::ArrayD;

use crate::fixture::float;
use crate::gen;

/// max |a - b| / max |b|.
fn rel(a: &ArrayD<f64>, b: &ArrayD<f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (&x, &y)| m.max((x - y).abs()));
    let s = b.iter().fold(0.0f64, |m, &y| m.max(y.abs()));
    d / s.max(1e-30)
}

#[test]
fn focusraft_training_step_gradients_match_pytorch() {
    let p =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/focusraft_grad.safetensors");
    let f = read_safetensors(&p).expect("fixture");
    let cfg = RaftConfig::focusraft(CceConfig::default());
    let store = ParamStore::<f64>::new(1);
    let raft = Raft::new(&store.root(), cfg.clone());
    let weights: BTreeMap<String, StoredTensor> = gen::generated_for(&f, &store.names());
    let report = load_state_dict(&store, &cfg, weights, "fixture").expect("load");
    assert!(report.is_clean(), "{report}");

    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let iters: usize = serde_json::from_str(&f.metadata["iters"]).expect("iters");
    let input = RaftInput {
        image1: float(&f, "image1"),
        image2: float(&f, "image2"),
        mask1: Some(float(&f, "mask1")),
        mask2: None,
        iters,
        flow_init: None,
    };
    let out = raft.forward(&ctx, &input).expect("forward");
    let gt = Var::constant(float(&f, "flow_gt"));
    let mut loss: Option<Var<f64>> = None;
    for (i, pred) in out.predictions.iter().enumerate() {
        let w = 0.8f64.powi((iters - i - 1) as i32);
        let term = pred.sub(&gt).abs().mean_all().mul_scalar(w);
        loss = Some(match loss {
            Some(l) => l.add(&term),
            None => term,
        });
    }
    let loss = loss.expect("iters >= 1");
    let want_loss = float::<f64>(&f, "loss")[[0]];
    let got_loss = loss.value().iter().next().copied().expect("scalar");
    eprintln!("loss {got_loss} vs {want_loss}");
    assert!((got_loss - want_loss).abs() <= 1e-5 * want_loss.abs());
    assert!(rel(out.predictions[iters - 1].value(), &float(&f, "final_flow")) < 1e-4);

    let grads = ctx.gradients(&loss.backward());
    let mut worst = 0.0f64;
    for (k, t) in &f.tensors {
        if let Some(name) = k.strip_prefix("grad.") {
            let r = rel(&grads[name], &t.to_float::<f64>().expect("float"));
            eprintln!("grad {name}: rel {r:.2e}");
            worst = worst.max(r);
        }
    }
    let names: Vec<String> = serde_json::from_str(&f.metadata["gradnorm_names"]).expect("names");
    let norms = float::<f64>(&f, "gradnorms");
    assert_eq!(names.len(), grads.len(), "every parameter gets a gradient");
    for (i, n) in names.iter().enumerate() {
        let g = &grads[n];
        let got = g.iter().map(|&v| v * v).sum::<f64>().sqrt();
        let want = norms[[i]];
        // a bias right before a normalisation has a structurally zero gradient (round-off only)
        if want < 1e-12 {
            assert!(got < 1e-12, "{n}: gradient {got:e} should vanish");
            continue;
        }
        let r = (got - want).abs() / want;
        if r > 1e-9 {
            eprintln!("grad norm {n}: {got:e} vs {want:e} (rel {r:.2e})");
        }
        worst = worst.max(r);
    }
    for k in ["cnet.norm1.running_mean", "cnet.norm1.running_var"] {
        let got = store.get(k).expect("buffer");
        let r = rel(&got, &float(&f, k));
        assert!(r < 1e-5, "{k}: rel {r:e}");
    }
    eprintln!("worst relative gradient error {worst:.2e}");
    // float64 on both sides: agreement to round-off (the bar is 1e-4)
    assert!(worst <= 1e-9, "worst relative gradient error {worst:e}");
}
