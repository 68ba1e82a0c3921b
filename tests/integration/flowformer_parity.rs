//! Parity of focusflow's FlowFormer with the official code (drinkingcoder/FlowFormer-Official,
//! `cnet = fnet = basicencoder`, small transformer dims, batch 2 at 80x72) on the fixtures made
//! by `scripts/fixtures/make_flowformer_fixtures.py`, without and with GMA (forward and one
//! training step's gradients); and the parameter counts of `flowformer`
//! and `flowformer-lite` against the official code's counts of the same configurations.
//!
//! The official weights are not stored: the script fills them with `gen_tensor` (reproduced
//! by `gen.rs`), by official state-dict name; loading them strictly into our store checks
//! that every name and shape matches (`flowformer_fixture::load`).

use std::collections::BTreeMap;

use focusflow::autograd::params::ParamStore;
use focusflow::autograd::Float;
use focusflow::nets::flowformer::{FlowFormer, FlowFormerConfig};

use crate::flowformer_fixture::{check_forward, fixture, small_dims};
use crate::gen::meta;

const PLAIN: &str = "flowformer_official";
const GMA: &str = "flowformer_gma_official";

/// The fixture's `FIXTURE` dims ([`small_dims`]); GMA in the fixture `GMA`.
fn fixture_config(name: &str) -> FlowFormerConfig {
    FlowFormerConfig {
        gma: name == GMA,
        ..small_dims(FlowFormerConfig::official())
    }
}

fn check<F: Float>(name: &str, tol_feat: f64, tol_flow: f64) {
    check_forward::<F>(&fixture(name), fixture_config(name), [tol_feat, tol_flow]);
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
    crate::flowformer_fixture::check_gradients(&fixture(name), fixture_config(name), min_checked);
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
