//! The optimizers and schedules against PyTorch's own numbers
//! (`scripts/fixtures/make_optim_fixtures.py` -> `tests/fixtures/optim/optim.json`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use ndarray::{ArrayD, IxDyn};
use serde_json::Value;

use super::*;
use crate::autograd::init::Init;

fn fixture() -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/optim/optim.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// |a - b| / max(1e-8, |a|, |b|) <= tol for every element.
fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        let rel = (a - b).abs() / 1e-8f64.max(a.abs()).max(b.abs());
        assert!(rel <= tol, "{what}[{i}]: {a} vs {b} (rel {rel:.2e})");
    }
}

/// Runs `opt` on the fixture's parameter and gradients; compares every step to `key`.
fn check_against_pytorch<F: Float>(mut opt: impl Optimizer<F>, key: &str, tol: f64) {
    let fx = fixture();
    let shape: Vec<usize> = fx["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    let store = ParamStore::<F>::new(0);
    let w = store.root().param("w", &shape, Init::Const(0.0));
    let p0 = ArrayD::from_shape_vec(IxDyn(&shape), floats(&fx["p0"])).unwrap();
    store.set(&w, p0.mapv(F::cast)).unwrap();
    for (k, g) in fx["grads"].as_array().unwrap().iter().enumerate() {
        let g = ArrayD::from_shape_vec(IxDyn(&shape), floats(g))
            .unwrap()
            .mapv(F::cast);
        opt.step(&store, &BTreeMap::from([(w.clone(), g)]));
        let got: Vec<f64> = store.get(&w).unwrap().iter().map(|x| x.as_f64()).collect();
        assert_close(
            &got,
            &floats(&fx[key][k]),
            tol,
            &format!("{key} step {}", k + 1),
        );
    }
}

fn adamw_config() -> AdamWConfig {
    AdamWConfig {
        lr: 1e-2,
        betas: (0.9, 0.99),
        eps: 1e-8,
        weight_decay: 0.1,
    }
}

#[test]
fn adamw_matches_pytorch() {
    check_against_pytorch(AdamW::<f64>::new(adamw_config()), "adamw", 1e-12);
    check_against_pytorch(AdamW::<f32>::new(adamw_config()), "adamw", 1e-5);
}

#[test]
fn sgd_matches_pytorch() {
    let c = SgdConfig {
        dampening: 0.1,
        weight_decay: 1e-2,
        ..SgdConfig::new(0.1, 0.9)
    };
    check_against_pytorch(Sgd::<f64>::new(c), "sgd", 1e-12);
    let n = SgdConfig {
        nesterov: true,
        weight_decay: 1e-2,
        ..SgdConfig::new(0.1, 0.9)
    };
    check_against_pytorch(Sgd::<f64>::new(n), "sgd_nesterov", 1e-12);
}

fn schedule(mut s: OneCycleLr, lrs: &[f64], moms: Option<&[f64]>, what: &str) {
    let mut got_lr = Vec::new();
    let mut got_m = Vec::new();
    for k in 0..lrs.len() {
        got_lr.push(s.lr());
        got_m.push(s.momentum().unwrap_or(f64::NAN));
        if k + 1 < lrs.len() {
            s.step().unwrap();
        }
    }
    assert_close(&got_lr, lrs, 1e-12, what);
    if let Some(m) = moms {
        assert_close(&got_m, m, 1e-12, what);
    }
    assert_eq!(
        s.step(),
        Err(ScheduleError {
            step: s.total_steps + 1,
            total_steps: s.total_steps
        })
    );
}

#[test]
fn one_cycle_matches_pytorch() {
    let fx = fixture();
    let raft = OneCycleLr::raft(4e-4, 50);
    assert_eq!(raft.total_steps, 150);
    schedule(raft, &floats(&fx["onecycle_raft"]), None, "raft");
    let cos = OneCycleLr::new(0.1, 40);
    schedule(
        cos,
        &floats(&fx["onecycle_cos"]),
        Some(&floats(&fx["onecycle_cos_momentum"])),
        "cos",
    );
    let three = OneCycleLr {
        three_phase: true,
        cycle_momentum: false,
        anneal: Anneal::Linear,
        ..OneCycleLr::new(0.1, 40)
    };
    schedule(three, &floats(&fx["onecycle_three"]), None, "three-phase");
}

/// With `pct_start * total_steps == 1` the warm-up has zero length (PyTorch raises
/// ZeroDivisionError): the rate starts at the peak and stays finite, where a 0 / 0 once made it
/// NaN and a 20-step run trained NaN weights.
#[test]
fn zero_length_warm_up_starts_at_the_peak() {
    let raft = OneCycleLr {
        total_steps: 20,
        ..OneCycleLr::raft(1e-3, 20)
    };
    assert_eq!(raft.lr_at(0), Some(1e-3));
    for n in 0..=20 {
        let lr = raft.lr_at(n).unwrap();
        assert!(lr.is_finite() && lr <= 1e-3, "step {n}: {lr}");
    }
    assert!(raft.lr_at(19).unwrap() < raft.lr_at(1).unwrap());
}

#[test]
fn clip_grad_norm_matches_pytorch() {
    let fx = &fixture()["clip"];
    let a = ArrayD::from_shape_vec(IxDyn(&[5]), floats(&fx["a"])).unwrap();
    let b = ArrayD::from_shape_vec(IxDyn(&[2, 3]), floats(&fx["b"])).unwrap();
    let mut grads = BTreeMap::from([("a".to_string(), a.clone()), ("b".to_string(), b)]);
    let norm = clip_grad_norm(&mut grads, 1.0);
    assert_close(&[norm], &[fx["norm"].as_f64().unwrap()], 1e-12, "norm");
    assert_close(
        grads["a"].as_slice().unwrap(),
        &floats(&fx["a_clipped"]),
        1e-12,
        "a",
    );
    assert_close(
        grads["b"].as_slice().unwrap(),
        &floats(&fx["b_clipped"]),
        1e-12,
        "b",
    );
    // Under the limit nothing changes.
    let mut small = BTreeMap::from([("a".to_string(), a.mapv(|x| x * 1e-3))]);
    let before = small.clone();
    assert!(clip_grad_norm(&mut small, 1.0) < 1.0);
    assert_eq!(small, before);
}

#[test]
fn frozen_and_gradless_parameters_are_not_updated() {
    let store = ParamStore::<f32>::new(1);
    let vb = store.root();
    let a = vb.pp("enc").param("w", &[3], Init::Normal(1.0));
    let b = vb.pp("head").param("w", &[3], Init::Normal(1.0));
    let c = vb.pp("head").param("b", &[3], Init::Normal(1.0));
    store.freeze("enc");
    let (a0, c0) = (store.get(&a).unwrap(), store.get(&c).unwrap());
    let b0 = store.get(&b).unwrap();
    let g = ArrayD::from_elem(IxDyn(&[3]), 0.5f32);
    let grads = BTreeMap::from([(a.clone(), g.clone()), (b.clone(), g)]);
    let mut opt = AdamW::new(AdamWConfig::default());
    opt.step(&store, &grads);
    assert_eq!(store.get(&a).unwrap(), a0, "frozen");
    assert_eq!(store.get(&c).unwrap(), c0, "no gradient");
    assert_ne!(store.get(&b).unwrap(), b0, "trained");
    assert_eq!((opt.steps_of(&a), opt.steps_of(&b)), (0, 1));
}

/// Six steps in one go equal three steps, save, load into a fresh optimizer, three steps.
fn resume_is_exact<O: Optimizer<f32>>(make: impl Fn() -> O, tag: &str) {
    let run = |store: &ParamStore<f32>, opt: &mut O, steps: std::ops::Range<usize>| {
        for k in steps {
            let w = store.get("w").unwrap();
            let g = w.mapv(|x| (x * 3.0 + k as f32).sin());
            opt.step(store, &BTreeMap::from([("w".to_string(), g)]));
        }
    };
    let new_store = || {
        let s = ParamStore::<f32>::new(7);
        s.root().param("w", &[4, 5], Init::Normal(1.0));
        s
    };
    let (s1, s2) = (new_store(), new_store());
    let mut o1 = make();
    run(&s1, &mut o1, 0..6);
    let mut o2 = make();
    run(&s2, &mut o2, 0..3);
    let dir = std::env::temp_dir().join(format!("ff-optim-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.safetensors");
    o2.save_state(&path).unwrap();
    let mut o3 = make();
    o3.set_lr(123.0);
    o3.load_state(&path, &s2).unwrap();
    assert_eq!(o3.lr(), o2.lr());
    run(&s2, &mut o3, 3..6);
    assert_eq!(
        s1.get("w").unwrap(),
        s2.get("w").unwrap(),
        "{tag}: bit-exact resume"
    );
    // A state for other parameters is refused, naming the parameter.
    let other = ParamStore::<f32>::new(7);
    other.root().param("w", &[5, 4], Init::Normal(1.0));
    let err = make().load_state(&path, &other).unwrap_err().to_string();
    assert!(
        err.contains("w.") && err.contains("state.safetensors"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn optimizer_state_round_trips_exactly() {
    resume_is_exact(|| AdamW::new(adamw_config()), "adamw");
    resume_is_exact(|| Sgd::new(SgdConfig::new(0.1, 0.9)), "sgd");
    let mut s = OneCycleLr::raft(4e-4, 1000);
    for _ in 0..77 {
        s.step().unwrap();
    }
    let back: OneCycleLr = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
}
