//! Parity of focusflow's FlowFormer with the official code (drinkingcoder/FlowFormer-Official,
//! `cnet = fnet = basicencoder`, small transformer dims, batch 2 at 80x72) on the fixtures made
//! by `scripts/fixtures/make_flowformer_fixtures.py`, without and with GMA (forward and one
//! training step's gradients); and the parameter counts of `flowformer`
//! and `flowformer-lite` against the official code's counts of the same configurations.
//!
//! The official weights are not stored: the script fills them with `gen_tensor` (reproduced
//! by `raft_parity_common/gen.rs`), by official state-dict name; loading them strictly into
//! our store checks that every name and shape matches.

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile};
use focusflow::autograd::{Float, Tape};
use focusflow::losses::sequence::SequenceLoss;
use focusflow::losses::FlowTarget;
use focusflow::nets::flowformer::{FlowFormer, FlowFormerConfig, FlowFormerOutput};
use focusflow::nets::raft::update::UpdateConfig;
use focusflow::nets::raft::RaftInput;
use ndarray::{ArrayD, Axis};

use crate::fixture::float;
use crate::gen::{generated_for, meta};

const PLAIN: &str = "flowformer_official";
const GMA: &str = "flowformer_gma_official";
/// The official GMA index buffer, stored in the GMA fixture (focusflow does not keep it).
const REL_IND: &str = "memory_decoder.att.pos_emb.rel_ind";

fn fixture(name: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/fixtures/{name}.safetensors"));
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The fixture's `FIXTURE` dims: E 16, K 4, D 32, query 16, vert_c_dim 16, one encoder layer;
/// GMA in the fixture `GMA`.
fn fixture_config(name: &str) -> FlowFormerConfig {
    let base = FlowFormerConfig::official();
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
        gma: name == GMA,
        ..base
    }
}

/// Our FlowFormer with the fixture's official weights, loaded strictly by official name
/// (the GMA fixture's `rel_ind` dropped as `flowformer::load_weights` does).
fn load<F: Float>(f: &SafetensorsFile, name: &str) -> (ParamStore<F>, FlowFormer) {
    let store = ParamStore::<F>::new(0);
    let net = FlowFormer::new(&store.root(), fixture_config(name));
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

fn input<F: Float>(f: &SafetensorsFile) -> RaftInput<F> {
    RaftInput {
        image1: float(f, "image1"),
        image2: float(f, "image2"),
        mask1: None,
        mask2: None,
        iters: meta(f, "iters"),
        flow_init: None,
    }
}

fn run<F: Float>(f: &SafetensorsFile, name: &str) -> FlowFormerOutput<F> {
    let (store, net) = load::<F>(f, name);
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, true);
    net.forward(&ctx, &input(f)).expect("valid input")
}

/// Max |a - b| over all elements.
fn max_diff<F: Float>(got: &ArrayD<F>, want: &ArrayD<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    got.iter()
        .zip(want)
        .fold(0.0, |m, (a, b)| m.max((a.as_f64() - b).abs()))
}

fn check<F: Float>(name: &str, tol_feat: f64, tol_flow: f64) {
    let f = &fixture(name);
    let out = run::<F>(f, name);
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
        let want = flows.index_axis(Axis(0), i).to_owned();
        let d = max_diff(p.value(), &want);
        eprintln!("flow after iteration {}: max {d:.2e} px", i + 1);
        assert!(d <= tol_flow, "iteration {}: {d} px", i + 1);
    }
}

/// Float64 (the fixture's precision, float32 weights exact in it): agreement to rounding.
#[test]
fn flowformer_matches_official_f64() {
    check::<f64>(PLAIN, 1e-9, 1e-9);
}

/// With GMA, float64: every iteration's flow agrees to rounding.
#[test]
fn flowformer_gma_matches_official_f64() {
    check::<f64>(GMA, 1e-9, 1e-9);
}

/// With GMA, float32: every iteration's flow within 1e-3 px.
#[test]
fn flowformer_gma_matches_official_f32() {
    check::<f32>(GMA, 1e-4, 1e-3);
}

/// Float32: features within 1e-4, every iteration's flow within 1e-3 px.
#[test]
fn flowformer_matches_official_f32() {
    check::<f32>(PLAIN, 1e-4, 1e-3);
}

/// One training step in float64: RAFT's sequence loss (gamma 0.8, every pixel valid) and the
/// gradients of parameters from every part of the network (`grad.*` in the fixture) agree
/// with the official code's backward to 1e-9 relative to each gradient's largest entry.
fn check_gradients(name: &str, min_checked: usize) {
    let f = fixture(name);
    let (store, net) = load::<f64>(&f, name);
    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let out = net.forward(&ctx, &input(&f)).expect("valid input");
    let gt = float::<f64>(&f, "flow_gt");
    let valid = ArrayD::ones(
        gt.shape()[..1]
            .iter()
            .chain(&gt.shape()[2..])
            .copied()
            .collect::<Vec<_>>(),
    );
    let target = FlowTarget::new(gt, valid).expect("target");
    let loss = SequenceLoss::default().loss(&out.predictions, &target);
    let want_loss = float::<f64>(&f, "loss")[[0]];
    let got_loss = loss.value().iter().next().copied().expect("scalar");
    eprintln!("loss {got_loss} vs {want_loss}");
    assert!((got_loss - want_loss).abs() <= 1e-10 * want_loss.abs());
    let grads = ctx.into_gradients(loss.backward());
    let mut checked = 0;
    for (key, _) in f.tensors.iter().filter(|(k, _)| k.starts_with("grad.")) {
        let name = &key["grad.".len()..];
        let want = float::<f64>(&f, key);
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

#[test]
fn flowformer_gradients_match_official_f64() {
    check_gradients(PLAIN, 10);
}

/// As above with GMA: the attention's `to_qk`, the aggregator's `to_v` and `gamma`, the
/// widened GRU and the parameters upstream of them.
#[test]
fn flowformer_gma_gradients_match_official_f64() {
    check_gradients(GMA, 8);
}

/// Parameter counts equal the official code's for the same configuration (counted by the
/// fixture script): `flowformer` (things.py dims, basicencoder, GMA on as the official
/// default) 9,864,561 (9,242,224 with GMA off) and `flowformer-lite` (no GMA) 5,714,360.
#[test]
fn flowformer_parameter_counts_match_official() {
    let f = fixture(PLAIN);
    let counts: BTreeMap<String, usize> = meta(&f, "counts");
    let no_gma = FlowFormerConfig {
        gma: false,
        ..FlowFormerConfig::official()
    };
    for (name, cfg, want) in [
        ("fixture", fixture_config(PLAIN), 5_429_340),
        ("fixture-gma", fixture_config(GMA), 6_051_677),
        ("flowformer", no_gma, 9_242_224),
        ("flowformer-gma", FlowFormerConfig::official(), 9_864_561),
        ("flowformer-lite", FlowFormerConfig::lite(), 5_714_360),
    ] {
        let store = ParamStore::<f32>::new(0);
        FlowFormer::new(&store.root(), cfg);
        assert_eq!(counts[name], want, "{name}: the official count");
        assert_eq!(store.num_params(), want, "{name}");
    }
}
