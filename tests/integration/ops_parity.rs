//! focusflow's sampling and normalization ops against PyTorch's forward values (and
//! grid_sample's gradients), from `tests/fixtures/ops_misc.safetensors` written by
//! `scripts/fixtures/make_op_fixtures.py`. Everything is f32; tolerance 1e-5 (absolute, or
//! relative for values above 1).

use std::path::PathBuf;

use focusflow::autograd::{Tape, Var};
use ndarray::{ArrayD, IxDyn};
use safetensors::{Dtype, SafeTensors};

const TOLERANCE: f32 = 1e-5;

struct Fixture {
    bytes: Vec<u8>,
}

impl Fixture {
    fn load() -> Fixture {
        let path: PathBuf = [
            env!("CARGO_MANIFEST_DIR"),
            "tests",
            "fixtures",
            "ops_misc.safetensors",
        ]
        .iter()
        .collect();
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Fixture { bytes }
    }

    fn get(&self, name: &str) -> ArrayD<f32> {
        let st = SafeTensors::deserialize(&self.bytes).expect("valid safetensors fixture");
        let view = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("fixture tensor {name}: {e}"));
        assert_eq!(view.dtype(), Dtype::F32, "{name}: fixtures are f32");
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        ArrayD::from_shape_vec(IxDyn(view.shape()), data).expect("shape matches data")
    }

    fn var(&self, name: &str) -> Var<f32> {
        Var::constant(self.get(name))
    }
}

fn assert_close(name: &str, actual: &ArrayD<f32>, expected: &ArrayD<f32>) {
    assert_eq!(actual.shape(), expected.shape(), "{name}: shape");
    let (mut worst, mut at) = (0.0f32, 0);
    for (i, (a, e)) in actual.iter().zip(expected.iter()).enumerate() {
        let err = (a - e).abs() / e.abs().max(1.0);
        if err > worst {
            (worst, at) = (err, i);
        }
    }
    assert!(
        worst <= TOLERANCE,
        "{name}: element {at}: {} vs PyTorch {} (error {worst:e})",
        actual.iter().nth(at).unwrap(),
        expected.iter().nth(at).unwrap()
    );
}

#[test]
fn grid_sample_matches_pytorch() {
    let f = Fixture::load();
    for align in ["true", "false"] {
        let key = format!("grid_sample.align_{align}");
        let tape = Tape::new();
        let x = tape.leaf(f.get("grid_sample.input"));
        let grid = tape.leaf(f.get("grid_sample.grid"));
        let y = x.grid_sample(&grid, align == "true");
        assert_close(
            &format!("{key}.output"),
            y.value(),
            &f.get(&format!("{key}.output")),
        );
        let grads = y.backward_with(f.get("grid_sample.r"));
        let expect = |t: &str| f.get(&format!("{key}.{t}"));
        assert_close(
            &format!("{key}.grad_input"),
            grads.get(&x).unwrap(),
            &expect("grad_input"),
        );
        assert_close(
            &format!("{key}.grad_grid"),
            grads.get(&grid).unwrap(),
            &expect("grad_grid"),
        );
    }
}

#[test]
fn interpolate_matches_pytorch() {
    let f = Fixture::load();
    let x = f.var("interpolate.input");
    for (h, w) in [(9, 13), (3, 4)] {
        for align in ["true", "false"] {
            let key = format!("interpolate.{h}x{w}.align_{align}.output");
            let y = x.resize_bilinear(h, w, align == "true");
            assert_close(&key, y.value(), &f.get(&key));
        }
    }
}

#[test]
fn batch_norm_matches_pytorch() {
    let f = Fixture::load();
    let x = f.var("batch_norm.input");
    let (w, b) = (f.var("batch_norm.weight"), f.var("batch_norm.bias"));
    let (y, mean, var) = x.batch_norm_train(Some(&w), Some(&b), 1e-5);
    assert_close(
        "batch_norm.train_output",
        y.value(),
        &f.get("batch_norm.train_output"),
    );
    // PyTorch's update with momentum 0.1: running = 0.9 running + 0.1 batch statistic.
    let blend =
        |before: ArrayD<f32>, stat: ndarray::Array1<f32>| before * 0.9 + stat.into_dyn() * 0.1;
    let rm = blend(f.get("batch_norm.running_mean_before"), mean);
    let rv = blend(f.get("batch_norm.running_var_before"), var);
    assert_close(
        "batch_norm.running_mean_after",
        &rm,
        &f.get("batch_norm.running_mean_after"),
    );
    assert_close(
        "batch_norm.running_var_after",
        &rv,
        &f.get("batch_norm.running_var_after"),
    );
    let y = x.batch_norm_eval(&rm, &rv, Some(&w), Some(&b), 1e-5);
    assert_close(
        "batch_norm.eval_output",
        y.value(),
        &f.get("batch_norm.eval_output"),
    );
}

#[test]
fn instance_group_and_layer_norm_match_pytorch() {
    let f = Fixture::load();
    let x = f.var("norms.input");
    let y = x.instance_norm(1e-5);
    assert_close(
        "instance_norm.output",
        y.value(),
        &f.get("instance_norm.output"),
    );
    let (w, b) = (f.var("group_norm.weight"), f.var("group_norm.bias"));
    let y = x.group_norm(3, Some(&w), Some(&b), 1e-5);
    assert_close("group_norm.output", y.value(), &f.get("group_norm.output"));
    let (w, b) = (f.var("layer_norm.weight"), f.var("layer_norm.bias"));
    let y = x.layer_norm(Some(&w), Some(&b), 1e-5);
    assert_close("layer_norm.output", y.value(), &f.get("layer_norm.output"));
}
