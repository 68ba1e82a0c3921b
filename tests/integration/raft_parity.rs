//! Parity of focusflow's RAFT, RAFT-small and FocusRAFT with PyTorch (torchvision's RAFT and
//! the official FocusFlow code), on fixtures made by `scripts/fixtures/make_raft_fixtures.py`.
//!
//! Full-size models' weights are not stored: the script fills them with a counter-based
//! generator (`gen_tensor`) that [`gen_tensor`] below reproduces bit for bit; the fixture's
//! `generated` metadata lists the names (official or torchvision) and shapes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::{read_safetensors, ParamStore, SafetensorsFile, StoredTensor};
use focusflow::autograd::Tape;
use focusflow::nets::cce::FusionType;
use focusflow::nets::encoders::EncoderConfig;
use focusflow::nets::layers::{BlockKind, NormKind};
use focusflow::nets::raft::update::{GruKind, UpdateConfig};
use focusflow::nets::raft::weights::load_state_dict;
use focusflow::nets::raft::{CceConfig, CorrPyramid, Raft, RaftConfig, RaftInput, RaftOutput};
use ndarray::{ArrayD, IxDyn};

use crate::fixture::{fixture_png, float, pair_infer_args};
use crate::gen::{generated_for, meta};

fn generated(f: &SafetensorsFile, store: &ParamStore<f32>) -> BTreeMap<String, StoredTensor> {
    generated_for(f, &store.names())
}

fn fixture(name: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    read_safetensors(&p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn build(
    cfg: RaftConfig,
    weights: impl FnOnce(&ParamStore<f32>) -> BTreeMap<String, StoredTensor>,
) -> (ParamStore<f32>, Raft) {
    let store = ParamStore::<f32>::new(1);
    let raft = Raft::new(&store.root(), cfg.clone());
    let w = weights(&store);
    let report = load_state_dict(&store, &cfg, w, "fixture").unwrap_or_else(|e| panic!("{e}"));
    assert!(report.is_clean(), "{report}");
    (store, raft)
}

fn run(
    store: &ParamStore<f32>,
    raft: &Raft,
    f: &SafetensorsFile,
    mask: bool,
    iters: usize,
    flow_init: Option<ArrayD<f32>>,
) -> RaftOutput<f32> {
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let input = RaftInput {
        image1: float(f, "image1"),
        image2: float(f, "image2"),
        mask1: mask.then(|| float(f, "mask1")),
        mask2: None,
        iters,
        flow_init,
    };
    raft.forward(&ctx, &input).expect("valid input")
}

/// Max |a - b| <= tol_max and mean |a - b| <= tol_mean, with tolerances scaled by the
/// reference's magnitude for intermediate features (`scaled`).
fn close(
    what: &str,
    got: &ArrayD<f32>,
    want: &ArrayD<f32>,
    tol_max: f64,
    tol_mean: f64,
    scaled: bool,
) {
    assert_eq!(got.shape(), want.shape(), "{what}: shape");
    let scale = if scaled {
        want.iter().fold(1.0f64, |m, &v| m.max(v.abs() as f64))
    } else {
        1.0
    };
    let (mut max, mut sum) = (0.0f64, 0.0f64);
    for (&a, &b) in got.iter().zip(want) {
        let d = (a as f64 - b as f64).abs();
        max = max.max(d);
        sum += d;
    }
    let mean = sum / want.len() as f64;
    eprintln!("{what}: max {max:.3e} mean {mean:.3e} (scale {scale:.1})");
    assert!(
        max <= tol_max * scale && mean <= tol_mean * scale,
        "{what}: max {max:e}, mean {mean:e}"
    );
}

fn check_outputs(f: &SafetensorsFile, out: &RaftOutput<f32>, tag: &str, radius: usize) {
    let has = |k: &str| f.tensors.contains_key(k);
    let inter = [
        ("out.fmap1", &out.fmap1),
        ("out.fmap2", &out.fmap2),
        ("out.context", &out.context),
        ("out.corr_it1", &out.corr_first),
        ("out.net_it1", &out.net_first),
    ];
    for (k, v) in inter {
        if has(k) {
            close(
                &format!("{tag} {k}"),
                v.value(),
                &float(f, k),
                1e-4,
                1e-5,
                true,
            );
        }
    }
    // the correlation pyramid, rebuilt from focusflow's feature maps
    let pyramid = CorrPyramid::new(&out.fmap1, &out.fmap2, 4, radius);
    if has("out.corr_lvl0_rows64") {
        let got = pyramid.level(0).narrow(0, 0, 64);
        close(
            &format!("{tag} corr level 0 (64 rows)"),
            got.value(),
            &float(f, "out.corr_lvl0_rows64"),
            1e-4,
            1e-5,
            true,
        );
    }
    if has("out.corr_lvl3") {
        close(
            &format!("{tag} corr level 3"),
            pyramid.level(3).value(),
            &float(f, "out.corr_lvl3"),
            1e-4,
            1e-5,
            true,
        );
    }
    let lowres = float(f, "out.flow_lowres");
    assert_eq!(lowres.shape()[0], out.lowres.len());
    for (i, fl) in out.lowres.iter().enumerate() {
        let want = lowres.index_axis(ndarray::Axis(0), i).to_owned();
        close(
            &format!("{tag} lowres flow {}", i + 1),
            fl.value(),
            &want,
            1e-3,
            1e-4,
            false,
        );
    }
    if has("out.flow_up_first") {
        close(
            &format!("{tag} flow 1"),
            out.predictions[0].value(),
            &float(f, "out.flow_up_first"),
            1e-3,
            1e-4,
            false,
        );
    }
    let last = out.predictions.last().expect("predictions");
    close(
        &format!("{tag} final flow"),
        last.value(),
        &float(f, "out.flow_up_last"),
        1e-3,
        1e-4,
        false,
    );
}

#[test]
fn torchvision_narrow_raft_stored_weights() {
    let f = fixture("raft_tv_narrow.safetensors");
    let cfg = RaftConfig {
        feature: EncoderConfig {
            in_channels: 3,
            layers: [16, 16, 24, 32, 48],
            block: BlockKind::Residual,
            norm: NormKind::Instance,
        },
        context: EncoderConfig {
            in_channels: 3,
            layers: [16, 16, 24, 32, 48],
            block: BlockKind::Residual,
            norm: NormKind::Batch,
        },
        corr_levels: 4,
        corr_radius: 4,
        update: UpdateConfig {
            corr_planes: 324,
            motion_corr_layers: vec![32, 24],
            motion_flow_layers: [16, 8],
            motion_out: 32,
            context_dim: 24,
            hidden: 24,
            gru: GruKind::Separable,
            flow_head_hidden: 32,
            mask_hidden: Some(32),
        },
        cce: None,
        alternate_corr: false,
    };
    let weights = f
        .tensors
        .iter()
        .filter_map(|(k, v)| {
            k.strip_prefix("weights.")
                .map(|n| (n.to_string(), v.clone()))
        })
        .collect();
    let (store, raft) = build(cfg.clone(), |_| weights);
    assert_eq!(store.num_params(), meta::<usize>(&f, "num_params"));
    let out = run(&store, &raft, &f, false, 12, None);
    check_outputs(&f, &out, "tv-narrow", 4);
    // the memory-light correlation gives the same flow
    let (store2, raft2) = {
        let mut c = cfg;
        c.alternate_corr = true;
        let w = f
            .tensors
            .iter()
            .filter_map(|(k, v)| {
                k.strip_prefix("weights.")
                    .map(|n| (n.to_string(), v.clone()))
            })
            .collect();
        build(c, |_| w)
    };
    let out2 = run(&store2, &raft2, &f, false, 12, None);
    check_outputs(&f, &out2, "tv-narrow on-the-fly", 4);
}

#[test]
fn torchvision_raft_small() {
    let f = fixture("raft_tv_small.safetensors");
    let (store, raft) = build(RaftConfig::raft_small(), |s| generated(&f, s));
    assert_eq!(store.num_params(), 990_162);
    let out = run(&store, &raft, &f, false, 12, None);
    check_outputs(&f, &out, "tv-small", 3);
}

#[test]
fn official_raft_and_warm_start() {
    let f = fixture("raft_official.safetensors");
    let (store, raft) = build(RaftConfig::raft(), |s| generated(&f, s));
    assert_eq!(store.num_params(), 5_257_536);
    let out = run(&store, &raft, &f, false, 12, None);
    check_outputs(&f, &out, "raft", 4);
    // the warm start (`flow_init`)
    let warm = run(&store, &raft, &f, false, 3, Some(float(&f, "flow_init")));
    let lowres = float(&f, "warm.flow_lowres");
    for (i, fl) in warm.lowres.iter().enumerate() {
        let want = lowres.index_axis(ndarray::Axis(0), i).to_owned();
        close(
            &format!("warm lowres {}", i + 1),
            fl.value(),
            &want,
            1e-3,
            1e-4,
            false,
        );
    }
    close(
        "warm final",
        warm.predictions[2].value(),
        &float(&f, "warm.flow_up_last"),
        1e-3,
        1e-4,
        false,
    );
}

fn focusraft(fusion: &str) {
    let f = fixture(&format!("focusraft_{fusion}.safetensors"));
    let ty: FusionType = fusion.parse().expect("fusion type");
    let cfg = RaftConfig::focusraft(CceConfig {
        fusion: ty,
        ..CceConfig::default()
    });
    let (store, raft) = build(cfg, |s| generated(&f, s));
    assert_eq!(store.num_params(), meta::<usize>(&f, "num_params"));
    let out = run(&store, &raft, &f, true, 12, None);
    check_outputs(&f, &out, &format!("focusraft {fusion}"), 4);
}

#[test]
fn focusraft_1x1conv() {
    focusraft("1x1conv");
}

#[test]
fn focusraft_other_fusions() {
    for fusion in ["1x1conv-unidirection", "concat", "SA", "CA"] {
        focusraft(fusion);
    }
}

#[test]
fn parameter_counts_of_the_issue() {
    let count = |cfg: RaftConfig| {
        let store = ParamStore::<f32>::new(0);
        Raft::new(&store.root(), cfg);
        store.num_params()
    };
    let fr = |fusion, fuse_cnet| {
        RaftConfig::focusraft(CceConfig {
            fusion,
            fuse_cnet,
            mask_channels: 3,
        })
    };
    assert_eq!(count(RaftConfig::raft()), 5_257_536);
    assert_eq!(count(RaftConfig::raft_small()), 990_162);
    assert_eq!(count(fr(FusionType::Conv1x1, true)), 7_662_272);
    assert_eq!(count(fr(FusionType::Conv1x1Unidirection, true)), 7_593_984);
    assert_eq!(count(fr(FusionType::Concat, true)), 7_928_512);
    assert_eq!(count(fr(FusionType::Sa, true)), 14_582_916);
    assert_eq!(count(fr(FusionType::Ca, true)), 14_621_752);
    assert_eq!(count(fr(FusionType::Conv1x1, false)), 6_458_464);
}

#[test]
fn invalid_inputs_are_errors() {
    let store = ParamStore::<f32>::new(0);
    let raft = Raft::new(&store.root(), RaftConfig::focusraft(CceConfig::default()));
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let img = |h, w| ArrayD::<f32>::zeros(IxDyn(&[1, 3, h, w]));
    let mk = |a: ArrayD<f32>, b: ArrayD<f32>, m: Option<ArrayD<f32>>| RaftInput {
        image1: a,
        image2: b,
        mask1: m,
        mask2: None,
        iters: 2,
        flow_init: None,
    };
    let mask = |h, w| Some(ArrayD::<f32>::zeros(IxDyn(&[1, 1, h, w])));
    for (input, expect) in [
        (mk(img(60, 64), img(60, 64), mask(60, 64)), "multiples of 8"),
        (mk(img(64, 64), img(64, 72), mask(64, 64)), "differ"),
        (
            mk(img(64, 64), img(64, 64), None),
            "needs the key-point mask",
        ),
        (mk(img(64, 64), img(64, 64), mask(64, 56)), "mask1 must be"),
    ] {
        let e = raft
            .forward(&ctx, &input)
            .err()
            .expect("must fail")
            .to_string();
        assert!(e.contains(expect), "{e}");
    }
}

/// `focusflow infer` end to end: torchvision-named weights in a file, PNG inputs, `.flo` out.
#[test]
fn infer_cli_reproduces_torchvision_raft_small() {
    use focusflow::autograd::params::write_safetensors;
    use focusflow::cli::infer::{run, InferArgs};
    use focusflow::data::io::flo::read_flo;

    let f = fixture("raft_tv_small.safetensors");
    let dir = std::env::temp_dir().join(format!("focusflow_infer_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let store = ParamStore::<f32>::new(1);
    Raft::new(&store.root(), RaftConfig::raft_small());
    let weights = dir.join("tv_small.safetensors");
    write_safetensors(&weights, &generated(&f, &store), &BTreeMap::new()).expect("write weights");
    let png = |key: &str| fixture_png(&f, key, &dir);
    let args = InferArgs {
        viz: Some(dir.join("flow.png")),
        ..pair_infer_args(
            "raft-small",
            weights,
            [png("image1"), png("image2")],
            dir.join("flow.flo"),
        )
    };
    run(&args).expect("infer");
    let flow = read_flo(&args.out).expect("read flo"); // [H, W, 2]
    let want = float(&f, "out.flow_up_last"); // [1, 2, H, W]
    let want = want
        .index_axis(ndarray::Axis(0), 0)
        .permuted_axes(IxDyn(&[1, 2, 0]))
        .to_owned();
    close(
        "infer cli",
        &flow.into_dyn(),
        &want.into_dyn(),
        1e-3,
        1e-4,
        false,
    );
    assert!(dir.join("flow.png").exists());
    std::fs::remove_dir_all(&dir).ok();
}
