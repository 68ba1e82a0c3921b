//! The one finite-difference checker every op's test calls.
//!
//! For `y = f(x_1, ..., x_n)` it backpropagates a fixed random `R` (so the loss is
//! `sum(y * R)`: a plain sum would hide transposition bugs), then compares every element of
//! every input's gradient with a fourth-order central difference in f64,
//! `(8 (L(x+h) - L(x-h)) - (L(x+2h) - L(x-2h))) / 12h`, whose truncation error is O(h^4):
//! with h = 1e-4 both truncation and round-off stay near 1e-11, so the bound
//! `|a - n| / max(1e-8, |a|, |n|) <= 1e-6` is meaningful on every element.
//! Inputs must keep 2h away from kinks (relu/abs at 0, max ties, integer sampling positions):
//! [`random_away_from`] draws such inputs.

use ndarray::{ArrayD, IxDyn, Zip};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Tape, Var};

/// Step of the finite difference.
const H: f64 = 1e-4;
/// Largest allowed relative error.
pub const TOLERANCE: f64 = 1e-6;

/// Seeded uniform inputs in [-1, 1).
pub fn random_input(shape: &[usize], seed: u64) -> ArrayD<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_simple_fn(IxDyn(shape), || rng.gen_range(-1.0..1.0))
}

/// Seeded uniform inputs in [-1, 1) that keep at least `margin` from `kink + k` for every
/// integer `k` (use `kink` = 0 for relu/abs; integer grids for sampling positions).
pub fn random_away_from(shape: &[usize], seed: u64, kink: f64, margin: f64) -> ArrayD<f64> {
    assert!(
        margin < 0.4,
        "random_away_from: margin {margin} leaves no room"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_simple_fn(IxDyn(shape), || loop {
        let x: f64 = rng.gen_range(-1.0..1.0);
        let d = (x - kink) - (x - kink).round();
        if d.abs() >= margin {
            return x;
        }
    })
}

/// Checks `f`'s gradient with respect to every input; panics naming the op, the input and the
/// worst element when the relative error exceeds [`TOLERANCE`]. `op` names the op under test:
/// the op registry test requires one such call per op.
pub fn gradcheck(op: &str, inputs: &[ArrayD<f64>], f: impl Fn(&[Var<f64>]) -> Var<f64>) {
    gradcheck_with(op, inputs, TOLERANCE, f)
}

/// As [`gradcheck`] with an explicit tolerance (only for ops whose test says why).
pub fn gradcheck_with(
    op: &str,
    inputs: &[ArrayD<f64>],
    tolerance: f64,
    f: impl Fn(&[Var<f64>]) -> Var<f64>,
) {
    let inputs: Vec<ArrayD<f64>> = inputs
        .iter()
        .map(|x| x.as_standard_layout().into_owned())
        .collect();
    let tape = Tape::new();
    let leaves: Vec<Var<f64>> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let y = f(&leaves);
    let r = random_input(y.shape(), 0x5eed);
    let grads = y.backward_with(r.clone());

    let loss = |xs: &[ArrayD<f64>]| -> f64 {
        let vars: Vec<Var<f64>> = xs.iter().map(|x| Var::constant(x.clone())).collect();
        let y = f(&vars);
        Zip::from(y.value())
            .and(&r)
            .fold(0.0, |acc, a, b| acc + a * b)
    };

    for (k, leaf) in leaves.iter().enumerate() {
        let analytic = grads.get_or_zeros(leaf).as_standard_layout().into_owned();
        assert_eq!(
            analytic.shape(),
            inputs[k].shape(),
            "gradcheck `{op}`: gradient of input {k} has the wrong shape"
        );
        let mut xs: Vec<ArrayD<f64>> = inputs.clone();
        let mut worst = (0.0f64, 0usize, 0.0, 0.0);
        for i in 0..inputs[k].len() {
            let x0 = inputs[k]
                .as_slice()
                .expect("gradcheck inputs are contiguous")[i];
            let mut at = |dx: f64| {
                xs[k].as_slice_mut().unwrap()[i] = x0 + dx;
                loss(&xs)
            };
            let numeric = (8.0 * (at(H) - at(-H)) - (at(2.0 * H) - at(-2.0 * H))) / (12.0 * H);
            xs[k].as_slice_mut().unwrap()[i] = x0;
            let a = analytic.as_slice().expect("gradients are contiguous")[i];
            let err = (a - numeric).abs() / a.abs().max(numeric.abs()).max(1e-8);
            if err > worst.0 {
                worst = (err, i, a, numeric);
            }
        }
        let (err, i, a, n) = worst;
        assert!(
            err <= tolerance,
            "gradcheck `{op}`: input {k} (shape {:?}), element {i}: analytic {a:e}, numeric {n:e}, relative error {err:e} > {tolerance:e}",
            inputs[k].shape()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::{gradcheck, random_input};
    use crate::autograd::tensor::map;
    use crate::autograd::Var;

    /// `y = x^2` whose backward forgets the factor 2 of `2 x g`.
    fn square_with_wrong_backward(x: &Var<f64>) -> Var<f64> {
        let kept = x.value_rc();
        let y = map(x.value(), |v| v * v);
        Var::from_op("wrong_square", y, &[x], move |g, _| vec![Some(g * &*kept)])
    }

    #[test]
    #[should_panic(expected = "gradcheck `wrong_square`: input 0")]
    fn a_wrong_backward_is_caught() {
        gradcheck("wrong_square", &[random_input(&[2, 3], 1)], |v| {
            square_with_wrong_backward(&v[0])
        });
    }

    #[test]
    #[should_panic(expected = "gradcheck `transposed`: input 0")]
    fn a_transposed_gradient_is_caught() {
        // The right gradient values at the wrong positions: a plain sum(y) would not notice.
        gradcheck("transposed", &[random_input(&[3, 3], 2)], |v| {
            let y = v[0].value().t().as_standard_layout().into_owned();
            Var::from_op("transposed", y, &[&v[0]], |g, _| vec![Some(g.clone())])
        });
    }

    #[test]
    fn a_right_backward_passes() {
        gradcheck("mul", &[random_input(&[2, 3], 1)], |v| v[0].mul(&v[0]));
    }
}
