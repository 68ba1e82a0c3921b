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
//! that every name and shape matches (`flowformer_fixture::load`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::{ParamStore, StoredTensor};
use focusflow::autograd::Float;
use focusflow::nets::cce::FusionType;
use focusflow::nets::flowformer::{EncoderKind, FlowFormer, FlowFormerConfig};
use focusflow::nets::raft::CceConfig;
use ndarray::{ArrayD, IxDyn};

use crate::fixture::float;
use crate::flowformer_fixture::{check_forward, fixture, small_dims, REL_IND};
use crate::gen::meta;

const PLAIN: &str = "flowformer_twins_official";
const FOCUS: &str = "focusflowformer_twins_official";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The script's `FIXTURE` ([`small_dims`]) with Twins encoders and no GMA; FocusFlow's
/// both-encoder CCE (`1x1conv`, 3 mask channels) for `FOCUS`.
fn fixture_config(name: &str) -> FlowFormerConfig {
    FlowFormerConfig {
        encoder: EncoderKind::Twins,
        gma: false,
        cce: (name == FOCUS).then(CceConfig::default),
        ..small_dims(FlowFormerConfig::official())
    }
}

fn check<F: Float>(name: &str, tol_feat: f64, tol_flow: f64) {
    let f = &fixture(name);
    // the official output is 8 x the floored 1/8 grid: 96x72 for 98x78 images
    assert_eq!(&float::<f64>(f, "out.flow_up").shape()[3..], &[96, 72]);
    check_forward::<F>(f, fixture_config(name), [tol_feat, tol_flow]);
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
    crate::flowformer_fixture::check_gradients(&fixture(name), fixture_config(name), min_checked);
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
