//! Element-wise ops. Binary ops broadcast as NumPy/PyTorch do; their backward sums the
//! gradient back down to each input's shape. Unary ops declare only `f` and `df`, where `df`
//! is written in terms of the input `x` or of the output `y`, whichever the backward keeps.

use std::rc::Rc;

use ndarray::{ArrayD, IxDyn, Zip};

use crate::autograd::tensor::{
    broadcast_shape, map, map_slices, map_slices2, sum_to_shape, zip_map,
};
use crate::autograd::{Float, Var};

/// `f(a, b)` element by element with NumPy/PyTorch broadcasting; arrays of one shape go
/// through the parallel [`zip_map`] (ndarray's operators run on one core).
fn broadcast_zip<F: Float>(
    a: &ArrayD<F>,
    b: &ArrayD<F>,
    op: &str,
    f: impl Fn(F, F) -> F + Sync + Send,
) -> ArrayD<F> {
    if a.shape() == b.shape() {
        return zip_map(a, b, f);
    }
    let shape = broadcast_shape(a.shape(), b.shape()).unwrap_or_else(|| {
        panic!(
            "{op}: shapes {:?} and {:?} do not broadcast",
            a.shape(),
            b.shape()
        )
    });
    let (a, b) = (a.broadcast(IxDyn(&shape)), b.broadcast(IxDyn(&shape)));
    let (a, b) = (a.expect("broadcastable"), b.expect("broadcastable"));
    Zip::from(&a).and(&b).map_collect(|&x, &y| f(x, y))
}

/// Which value a unary op's derivative is written in.
enum Keep {
    Input,
    Output,
}

impl<F: Float> Var<F> {
    /// `f(self, other)` element by element, broadcasting (NumPy/PyTorch rules); arrays of one
    /// shape go through the parallel [`zip_map`].
    fn binary(&self, other: &Var<F>, op: &str, f: impl Fn(F, F) -> F + Sync + Send) -> ArrayD<F> {
        broadcast_zip(self.value(), other.value(), op, f)
    }

    /// `self + other` (broadcasting).
    pub fn add(&self, other: &Var<F>) -> Var<F> {
        let y = self.binary(other, "add", |a, b| a + b);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        Var::from_op("add", y, &[self, other], move |g, need| {
            vec![
                need[0].then(|| sum_to_shape(g, &sa)),
                need[1].then(|| sum_to_shape(g, &sb)),
            ]
        })
    }

    /// `self - other` (broadcasting).
    pub fn sub(&self, other: &Var<F>) -> Var<F> {
        let y = self.binary(other, "sub", |a, b| a - b);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        Var::from_op("sub", y, &[self, other], move |g, need| {
            vec![
                need[0].then(|| sum_to_shape(g, &sa)),
                need[1].then(|| sum_to_shape(&map(g, |v| -v), &sb)),
            ]
        })
    }

    /// `self * other` (broadcasting). d/da = g*b, d/db = g*a.
    pub fn mul(&self, other: &Var<F>) -> Var<F> {
        let y = self.binary(other, "mul", |a, b| a * b);
        let (a, b) = (self.value_rc(), other.value_rc());
        Var::from_op("mul", y, &[self, other], move |g, need| {
            let times = |v: &ArrayD<F>| broadcast_zip(g, v, "mul", |g, v| g * v);
            vec![
                need[0].then(|| sum_to_shape(&times(&b), a.shape())),
                need[1].then(|| sum_to_shape(&times(&a), b.shape())),
            ]
        })
    }

    /// `self / other` (broadcasting). d/da = g/b, d/db = -g*a/b^2.
    pub fn div(&self, other: &Var<F>) -> Var<F> {
        let y = self.binary(other, "div", |a, b| a / b);
        let (a, b) = (self.value_rc(), other.value_rc());
        Var::from_op("div", y, &[self, other], move |g, need| {
            vec![
                need[0]
                    .then(|| sum_to_shape(&broadcast_zip(g, &b, "div", |g, b| g / b), a.shape())),
                need[1].then(|| {
                    let ga = broadcast_zip(g, &a, "div", |g, a| g * a);
                    let gb = broadcast_zip(&ga, &b, "div", |ga, b| -ga / (b * b));
                    sum_to_shape(&gb, b.shape())
                }),
            ]
        })
    }

    /// `self + c`.
    pub fn add_scalar(&self, c: f64) -> Var<F> {
        let c = F::cast(c);
        let y = map(self.value(), |x| x + c);
        Var::from_op("add_scalar", y, &[self], |g, _| vec![Some(g.clone())])
    }

    /// `self * c`.
    pub fn mul_scalar(&self, c: f64) -> Var<F> {
        let c = F::cast(c);
        let y = map(self.value(), |x| x * c);
        Var::from_op("mul_scalar", y, &[self], move |g, _| {
            vec![Some(map(g, |v| v * c))]
        })
    }

    /// `-self`.
    pub fn neg(&self) -> Var<F> {
        self.mul_scalar(-1.0)
    }

    fn unary(
        &self,
        name: &'static str,
        keep: Keep,
        f: impl Fn(F) -> F + Sync + Send,
        df: impl Fn(F) -> F + Sync + Send + 'static,
    ) -> Var<F> {
        let y = Rc::new(map(self.value(), f));
        let kept = match keep {
            Keep::Input => self.value_rc(),
            Keep::Output => Rc::clone(&y),
        };
        Var::from_op_shared(name, y, &[self], move |g, _| {
            vec![Some(zip_map(g, &kept, |gi, k| gi * df(k)))]
        })
    }

    /// `exp(x)`; d = y. f32 uses the vectorized form ([`Float::exp_into`]).
    pub fn exp(&self) -> Var<F> {
        let y = Rc::new(map_slices(self.value(), F::exp_into));
        let kept = Rc::clone(&y);
        Var::from_op_shared("exp", y, &[self], move |g, _| {
            vec![Some(zip_map(g, &kept, |gi, y| gi * y))]
        })
    }

    /// `ln(x)`; d = 1/x.
    pub fn log(&self) -> Var<F> {
        self.unary("log", Keep::Input, |x| x.ln(), |x| x.recip())
    }

    /// `sqrt(x)`; d = 1/(2y).
    pub fn sqrt(&self) -> Var<F> {
        let half = F::cast(0.5);
        self.unary("sqrt", Keep::Output, |x| x.sqrt(), move |y| half / y)
    }

    /// `x^p` for a constant exponent; d = p x^(p-1).
    pub fn pow_scalar(&self, p: f64) -> Var<F> {
        let p = F::cast(p);
        self.unary(
            "pow_scalar",
            Keep::Input,
            move |x| x.powf(p),
            move |x| p * x.powf(p - F::one()),
        )
    }

    /// `|x|`; d = sign(x) (0 at 0, as PyTorch).
    pub fn abs(&self) -> Var<F> {
        self.unary(
            "abs",
            Keep::Input,
            |x| x.abs(),
            |x| {
                if x > F::zero() {
                    F::one()
                } else if x < F::zero() {
                    -F::one()
                } else {
                    F::zero()
                }
            },
        )
    }

    /// `clamp(x, lo, hi)`; d = 1 strictly inside, 0 outside (PyTorch passes the gradient
    /// at the bounds themselves; so do we: `lo <= x <= hi`).
    pub fn clamp(&self, lo: f64, hi: f64) -> Var<F> {
        let (lo, hi) = (F::cast(lo), F::cast(hi));
        self.unary(
            "clamp",
            Keep::Input,
            move |x| x.max(lo).min(hi),
            move |x| {
                if x >= lo && x <= hi {
                    F::one()
                } else {
                    F::zero()
                }
            },
        )
    }

    /// `max(x, 0)`; d = `[y > 0]`.
    pub fn relu(&self) -> Var<F> {
        self.unary(
            "relu",
            Keep::Output,
            |x| x.max(F::zero()),
            |y| if y > F::zero() { F::one() } else { F::zero() },
        )
    }

    /// `relu(self + relu(branch))`, the end of RAFT's residual block (`relu(x + y)` with
    /// `y = relu(norm2(..))`), as one pass instead of three. Same shapes, no broadcasting.
    /// d/dself = `g [out > 0]`; d/dbranch = `g [out > 0] [branch > 0]`.
    pub fn residual_relu(&self, branch: &Var<F>) -> Var<F> {
        assert_eq!(self.shape(), branch.shape(), "residual_relu: shapes differ");
        let zero = F::zero();
        let out = Rc::new(zip_map(self.value(), branch.value(), |x, y| {
            (x + y.max(zero)).max(zero)
        }));
        let (kept, y) = (Rc::clone(&out), branch.value_rc());
        Var::from_op_shared("residual_relu", out, &[self, branch], move |g, need| {
            let through = zip_map(g, &kept, |g, o| if o > zero { g } else { zero });
            let to_branch =
                need[1].then(|| zip_map(&through, &y, |g, y| if y > zero { g } else { zero }));
            vec![need[0].then_some(through), to_branch]
        })
    }

    /// `x` for x > 0, `slope * x` otherwise.
    pub fn leaky_relu(&self, slope: f64) -> Var<F> {
        let s = F::cast(slope);
        self.unary(
            "leaky_relu",
            Keep::Input,
            move |x| if x > F::zero() { x } else { x * s },
            move |x| if x > F::zero() { F::one() } else { s },
        )
    }

    /// `1 / (1 + exp(-x))`; d = y (1 - y). f32 uses the vectorized form ([`Float::sigmoid_into`]).
    pub fn sigmoid(&self) -> Var<F> {
        let y = Rc::new(map_slices(self.value(), F::sigmoid_into));
        let kept = Rc::clone(&y);
        Var::from_op_shared("sigmoid", y, &[self], move |g, _| {
            vec![Some(zip_map(g, &kept, |gi, y| gi * y * (F::one() - y)))]
        })
    }

    /// `tanh(x)`; d = 1 - y^2. f32 uses the vectorized form ([`Float::tanh_into`]).
    pub fn tanh(&self) -> Var<F> {
        let y = Rc::new(map_slices(self.value(), F::tanh_into));
        let kept = Rc::clone(&y);
        Var::from_op_shared("tanh", y, &[self], move |g, _| {
            vec![Some(zip_map(g, &kept, |gi, y| gi * (F::one() - y * y)))]
        })
    }

    /// Exact GELU, `x * Phi(x)` with `Phi(x) = (1 + erf(x / sqrt 2)) / 2` (`nn.GELU()`);
    /// d = Phi(x) + x * phi(x). f32 uses the vectorized forms ([`Float::gelu_into`]).
    pub fn gelu(&self) -> Var<F> {
        let y = Rc::new(map_slices(self.value(), F::gelu_into));
        let x = self.value_rc();
        Var::from_op_shared("gelu", y, &[self], move |g, _| {
            vec![Some(map_slices2(&x, g, F::gelu_grad_into))]
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::gradcheck::{gradcheck, random_away_from, random_input};
    use crate::autograd::Var;

    #[test]
    fn binary_ops_broadcast() {
        let a = random_input(&[2, 3, 4], 1);
        let b = random_input(&[3, 1], 2);
        gradcheck("add", &[a.clone(), b.clone()], |v| v[0].add(&v[1]));
        gradcheck("sub", &[a.clone(), b.clone()], |v| v[0].sub(&v[1]));
        gradcheck("mul", &[a.clone(), b.clone()], |v| v[0].mul(&v[1]));
        let den = random_input(&[3, 1], 3).mapv(|x| x.abs() + 0.5);
        gradcheck("div", &[a, den], |v| v[0].div(&v[1]));
    }

    #[test]
    fn repeated_input() {
        let a = random_input(&[3, 5], 4);
        gradcheck("mul", std::slice::from_ref(&a), |v| v[0].mul(&v[0]));
        gradcheck("add", &[a], |v| v[0].add(&v[0].mul(&v[0])));
    }

    #[test]
    fn scalar_ops() {
        let a = random_input(&[2, 3, 5], 5);
        gradcheck("add_scalar", std::slice::from_ref(&a), |v| {
            v[0].add_scalar(0.7)
        });
        gradcheck("mul_scalar", std::slice::from_ref(&a), |v| {
            v[0].mul_scalar(-1.3)
        });
        gradcheck("mul_scalar", &[a], |v| v[0].neg());
    }

    #[test]
    fn unary_ops() {
        let a = random_input(&[2, 3, 5, 7], 6);
        let pos = a.mapv(|x| x.abs() + 0.2);
        let kinked = random_away_from(&[2, 3, 5, 7], 7, 0.0, 0.05);
        gradcheck("exp", std::slice::from_ref(&a), |v| v[0].exp());
        gradcheck("log", std::slice::from_ref(&pos), |v| v[0].log());
        gradcheck("sqrt", std::slice::from_ref(&pos), |v| v[0].sqrt());
        gradcheck("pow_scalar", std::slice::from_ref(&pos), |v| {
            v[0].pow_scalar(1.7)
        });
        gradcheck("abs", std::slice::from_ref(&kinked), |v| v[0].abs());
        gradcheck("relu", std::slice::from_ref(&kinked), |v| v[0].relu());
        gradcheck("leaky_relu", std::slice::from_ref(&kinked), |v| {
            v[0].leaky_relu(0.1)
        });
        gradcheck("sigmoid", std::slice::from_ref(&a), |v| v[0].sigmoid());
        gradcheck("tanh", std::slice::from_ref(&a), |v| v[0].tanh());
        gradcheck("gelu", std::slice::from_ref(&a), |v| v[0].gelu());
        // x + relu(y) = s away from 0 as well: x = s - relu(y)
        let s = random_away_from(&[2, 3, 5, 7], 9, 0.0, 0.05);
        let x = &s - &kinked.mapv(|v| v.max(0.0));
        gradcheck("residual_relu", &[x.clone(), kinked.clone()], |v| {
            v[0].residual_relu(&v[1])
        });
        let (a, b) = (Var::constant(x), Var::constant(kinked.clone()));
        assert_eq!(
            *a.residual_relu(&b).value(),
            *a.add(&b.relu()).relu().value()
        );
        let in_or_out = random_away_from(&[2, 3, 5, 7], 8, 0.5, 0.05);
        gradcheck("clamp", &[in_or_out], |v| v[0].clamp(-0.5, 0.5));
    }

    #[test]
    fn gelu_matches_pytorch_values() {
        // x/2 * (1 + erf(x/sqrt 2)) with Python's math.erf, the definition torch.nn.GELU() uses.
        let x = ndarray::arr1(&[-1.5f64, -0.3, 0.0, 0.8, 2.0]).into_dyn();
        let y = Var::constant(x).gelu();
        let expect = [
            -0.100_210_801_903_287_13,
            -0.114_626_573_343_314_2,
            0.0,
            0.630_515_681_133_282_7,
            1.954_499_736_103_641_6,
        ];
        for (a, b) in y.value().iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
