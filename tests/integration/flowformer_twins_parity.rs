//! Parity of focusflow's Twins-SVT FlowFormer and FocusFlowFormer with the official code on the
//! fixtures of `scripts/fixtures/make_flowformer_twins_fixtures.py`: FlowFormer-Official
//! (`cnet = fnet = twins`) and FocusFlow's `FF_FlowFormer` (`twins_svt_large_CCE` for both
//! encoders), each with timm's full-size `twins_svt_large` stages 1-2 and small transformer
//! dims, batch 2 at 98x78 (not a multiple of 8, nor of 4, nor a multiple of the 7x7 windows at
//! either stage): every iteration's flow, the context features and the cost memory in float64
//! and float32, one training step's loss and gradients in float64; the parameter counts of
//! `flowformer` / `focusflowformer` with Twins (16,168,113 / 24,802,993, the paper's 16.16M /
//! 24.80M) against the official code's; and a strict load of the official full-size
//! state_dicts' names and shapes (`tests/fixtures/flowformer_twins_names.json`).
//!
//! The official weights are not stored: the script fills them with `gen_tensor` (reproduced
//! by `gen.rs`), by official state-dict name; loading them strictly into our store checks
//! that every name and shape matches.

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile, StoredTensor};
use focusflow::autograd::{Float, Tape};
use focusflow::losses::sequence::SequenceLoss;
use focusflow::losses::FlowTarget;
use focusflow::nets::cce::FusionType;
use focusflow::nets::flowformer::{EncoderKind, FlowFormer, FlowFormerConfig, FlowFormerOutput};
use focusflow::nets::raft::update::UpdateConfig;
use focusflow::nets::raft::{CceConfig, RaftInput};
use ndarray::{ArrayD, Axis, IxDyn};

use crate::fixture::float;
use crate::gen::{generated_for, meta};

const PLAIN: &str = "flowformer_twins_official";
const FOCUS: &str = "focusflowformer_twins_official";
/// GMA's index buffer, in the official state_dict, not kept here (`flowformer::load_weights`).
const REL_IND: &str = "memory_decoder.att.pos_emb.rel_ind";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> SafetensorsFile {
    let p = root().join(format!("tests/fixtures/{name}.safetensors"));
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The script's `FIXTURE`: Twins encoders, E 16, K 4, D 32, query 16, vert_c_dim 16, one
/// encoder layer, 3 iterations, no GMA; FocusFlow's both-encoder CCE (`1x1conv`, 3 mask
/// channels) for `FOCUS`.
fn fixture_config(name: &str) -> FlowFormerConfig {
    let base = FlowFormerConfig::official();
    FlowFormerConfig {
        encoder: EncoderKind::Twins,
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
        gma: false,
        cce: (name == FOCUS).then(CceConfig::default),
        ..base
    }
}

fn load<F: Float>(f: &SafetensorsFile, name: &str) -> (ParamStore<F>, FlowFormer) {
    let store = ParamStore::<F>::new(0);
    let net = FlowFormer::new(&store.root(), fixture_config(name));
    let tensors = generated_for(f, &store.names());
    let report = store
        .load_tensors(tensors, true, "fixture", |n| Some(n.to_string()))
        .unwrap_or_else(|e| panic!("official names: {e}"));
    assert!(report.is_clean(), "{report}");
    (store, net)
}

fn input<F: Float>(f: &SafetensorsFile) -> RaftInput<F> {
    RaftInput {
        image1: float(f, "image1"),
        image2: float(f, "image2"),
        // the point pattern: frame 1's key points, the all-255 reference (mask2 None)
        mask1: f.tensors.contains_key("mask1").then(|| float(f, "mask1")),
        mask2: None,
        iters: meta(f, "iters"),
        flow_init: None,
    }
}

fn max_diff<F: Float>(got: &ArrayD<F>, want: &ArrayD<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    got.iter()
        .zip(want)
        .fold(0.0, |m, (a, b)| m.max((a.as_f64() - b).abs()))
}

fn check<F: Float>(name: &str, tol_feat: f64, tol_flow: f64) {
    let f = &fixture(name);
    let (store, net) = load::<F>(f, name);
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, true);
    let out: FlowFormerOutput<F> = net.forward(&ctx, &input(f)).expect("valid input");
    for (key, got) in [("out.context", &out.context), ("out.memory", &out.memory)] {
        let d = max_diff(got.value(), &float::<f64>(f, key));
        eprintln!("{name} {key}: max {d:.2e}");
        assert!(d <= tol_feat, "{key}: {d}");
    }
    let flows = float::<f64>(f, "out.flow_up");
    assert_eq!(out.predictions.len(), flows.shape()[0]);
    // the official output is 8 x the floored 1/8 grid: 96x72 for 98x78 images
    assert_eq!(&flows.shape()[3..], &[96, 72]);
    for (i, p) in out.predictions.iter().enumerate() {
        let d = max_diff(p.value(), &flows.index_axis(Axis(0), i).to_owned());
        eprintln!("{name} flow after iteration {}: max {d:.2e} px", i + 1);
        assert!(d <= tol_flow, "iteration {}: {d} px", i + 1);
    }
}

#[test]
fn flowformer_twins_matches_official_f64() {
    check::<f64>(PLAIN, 1e-9, 1e-9);
}

/// Float32: context features and cost memory within 1e-4, every iteration's flow within
/// 1e-3 px.
#[test]
fn flowformer_twins_matches_official_f32() {
    check::<f32>(PLAIN, 1e-4, 1e-3);
}

#[test]
fn focusflowformer_twins_matches_official_f64() {
    check::<f64>(FOCUS, 1e-9, 1e-9);
}

#[test]
fn focusflowformer_twins_matches_official_f32() {
    check::<f32>(FOCUS, 1e-4, 1e-3);
}

/// One training step in float64: RAFT's sequence loss and the gradients of the fixture's
/// `grad.*` tensors (both Twins stages of both encoders: patch embeddings, LSA, GSA with its
/// sub-sampling conv and norm, MLP, PosConv; the CFE and the fusion units) to 1e-9 of each
/// gradient's largest entry.
fn check_gradients(name: &str, min_checked: usize) {
    let f = fixture(name);
    let (store, net) = load::<f64>(&f, name);
    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let out = net.forward(&ctx, &input(&f)).expect("valid input");
    let gt = float::<f64>(&f, "flow_gt");
    let s = gt.shape().to_vec();
    let target = FlowTarget::new(gt, ArrayD::ones(IxDyn(&[s[0], s[2], s[3]]))).expect("target");
    let loss = SequenceLoss::default().loss(&out.predictions, &target);
    let want_loss = float::<f64>(&f, "loss")[[0]];
    let got_loss = loss.value().iter().next().copied().expect("scalar");
    eprintln!("{name} loss {got_loss} vs {want_loss}");
    assert!((got_loss - want_loss).abs() <= 1e-10 * want_loss.abs());
    let grads = ctx.into_gradients(loss.backward());
    let mut checked = 0;
    for (key, _) in f.tensors.iter().filter(|(k, _)| k.starts_with("grad.")) {
        let pname = &key["grad.".len()..];
        let want = float::<f64>(&f, key);
        let got = grads
            .get(pname)
            .unwrap_or_else(|| panic!("no gradient for {pname}"));
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let d = max_diff(got, &want);
        eprintln!("grad {pname}: max {d:.2e} (scale {scale:.2e})");
        assert!(
            scale > 0.0 && d <= 1e-9 * scale,
            "{pname}: {d} vs scale {scale}"
        );
        checked += 1;
    }
    assert!(checked >= min_checked, "{checked} gradients in the fixture");
}

#[test]
fn flowformer_twins_gradients_match_official_f64() {
    check_gradients(PLAIN, 15);
}

#[test]
fn focusflowformer_twins_gradients_match_official_f64() {
    check_gradients(FOCUS, 23);
}

fn twins(focus: bool) -> FlowFormerConfig {
    let name = if focus {
        "focusflowformer"
    } else {
        "flowformer"
    };
    FlowFormerConfig::by_name(name, FusionType::Conv1x1)
        .and_then(|c| c.with_encoder(EncoderKind::Twins))
        .expect("config")
}

/// Parameter counts equal the official code's (counted by the fixture script from the
/// official modules): `flowformer` with Twins (things.py, GMA) 16,168,113, 15,545,776 without
/// GMA; `focusflowformer` with Twins (ff_things.yaml) 24,802,993; the fixture configs.
#[test]
fn flowformer_twins_parameter_counts_match_official() {
    let counts: BTreeMap<String, usize> = meta(&fixture(PLAIN), "counts");
    let no_gma = FlowFormerConfig {
        gma: false,
        ..twins(false)
    };
    for (name, cfg, want) in [
        ("fixture", fixture_config(PLAIN), 11_732_892),
        ("focus-fixture", fixture_config(FOCUS), 20_367_772),
        ("flowformer-twins", twins(false), 16_168_113),
        ("flowformer-twins-nogma", no_gma, 15_545_776),
        ("focusflowformer-twins", twins(true), 24_802_993),
    ] {
        let store = ParamStore::<f32>::new(0);
        FlowFormer::new(&store.root(), cfg);
        assert_eq!(counts[name], want, "{name}: the official count");
        assert_eq!(store.num_params(), want, "{name}");
    }
}

/// Every tensor of the official full-size state_dicts (names and shapes from the official
/// modules) loads strictly into `flowformer` / `focusflowformer` with Twins, and nothing of
/// ours is left unloaded (GMA's `rel_ind` index buffer dropped as `load_weights` does).
#[test]
fn official_twins_state_dicts_load_strictly() {
    let p = root().join("tests/fixtures/flowformer_twins_names.json");
    let listing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).expect("names json")).expect("json");
    for (key, focus) in [("flowformer-twins", false), ("focusflowformer-twins", true)] {
        let entries: Vec<(String, Vec<usize>)> =
            serde_json::from_value(listing[key].clone()).expect("[[name, shape]]");
        assert!(entries
            .iter()
            .any(|(n, _)| n.contains(".svt.blocks.1.1.attn.sr.weight")));
        let tensors: BTreeMap<String, StoredTensor> = entries
            .iter()
            .map(|(n, s)| (n.clone(), StoredTensor::F32(ArrayD::zeros(IxDyn(s)))))
            .collect();
        let store = ParamStore::<f32>::new(0);
        FlowFormer::new(&store.root(), twins(focus));
        let report = store
            .load_tensors(tensors, true, key, |n| {
                (n != REL_IND).then(|| n.to_string())
            })
            .unwrap_or_else(|e| panic!("{key}: {e}"));
        assert!(report.is_clean(), "{key}: {report}");
        assert_eq!(store.names().len(), entries.len() - 1, "{key}");
    }
}
