//! Reductions (`sum`, `mean`, `max` over all elements or over axes, PyTorch's `keepdim`) and
//! the softmax family over one axis, computed the numerically stable way (subtract the max).

use ndarray::{ArrayD, ArrayView1, Axis, IxDyn, Zip};
use rayon::prelude::*;

use crate::autograd::{Float, Var};

/// Sorted, de-duplicated axes; panics naming `op` when an axis is out of range or repeated.
fn checked_axes(op: &str, shape: &[usize], axes: &[usize]) -> Vec<usize> {
    let mut sorted = axes.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    assert!(
        sorted.len() == axes.len() && sorted.iter().all(|&a| a < shape.len()),
        "{op}: axes {axes:?} are invalid for shape {shape:?}"
    );
    sorted
}

/// The shape after reducing `axes`: each reduced axis becomes 1 (`keepdim`) or disappears.
fn reduced_shape(shape: &[usize], axes: &[usize], keepdim: bool) -> Vec<usize> {
    shape
        .iter()
        .enumerate()
        .filter_map(|(i, &d)| match (axes.contains(&i), keepdim) {
            (false, _) => Some(d),
            (true, true) => Some(1),
            (true, false) => None,
        })
        .collect()
}

/// Sum over `axes`, keeping each as a length-1 axis.
fn sum_keepdim<F: Float>(x: &ArrayD<F>, axes: &[usize]) -> ArrayD<F> {
    let mut y: Option<ArrayD<F>> = None;
    for &a in axes {
        let s = match &y {
            None => x.sum_axis(Axis(a)),
            Some(y) => y.sum_axis(Axis(a)),
        };
        y = Some(s.insert_axis(Axis(a)));
    }
    y.unwrap_or_else(|| x.clone())
}

/// Reshapes a gradient of the reduced value to the keepdim shape and broadcasts it back to
/// the input shape, multiplied by `scale` (1 for sum, 1/count for mean).
fn spread<F: Float>(g: &ArrayD<F>, kept: &[usize], shape: &[usize], scale: F) -> ArrayD<F> {
    let g = g
        .to_shape(IxDyn(kept))
        .expect("reduced gradient has the reduced shape");
    g.broadcast(IxDyn(shape))
        .expect("keepdim shape broadcasts to the input shape")
        .mapv(|v| v * scale)
}

impl<F: Float> Var<F> {
    /// Sum of every element, a 0-dimensional value (`x.sum()`).
    pub fn sum_all(&self) -> Var<F> {
        let y = ArrayD::from_elem(IxDyn(&[]), self.value().sum());
        let shape = self.shape().to_vec();
        Var::from_op("sum_all", y, &[self], move |g, _| {
            vec![Some(ArrayD::from_elem(IxDyn(&shape), g.sum()))]
        })
    }

    /// Mean of every element, a 0-dimensional value (`x.mean()`).
    pub fn mean_all(&self) -> Var<F> {
        let n = F::cast(self.value().len() as f64);
        let y = ArrayD::from_elem(IxDyn(&[]), self.value().sum() / n);
        let shape = self.shape().to_vec();
        Var::from_op("mean_all", y, &[self], move |g, _| {
            vec![Some(ArrayD::from_elem(IxDyn(&shape), g.sum() / n))]
        })
    }

    /// `x.sum(dim=axes, keepdim=keepdim)`.
    pub fn sum_axes(&self, axes: &[usize], keepdim: bool) -> Var<F> {
        self.sum_or_mean("sum_axes", axes, keepdim, false)
    }

    /// `x.mean(dim=axes, keepdim=keepdim)`.
    pub fn mean_axes(&self, axes: &[usize], keepdim: bool) -> Var<F> {
        self.sum_or_mean("mean_axes", axes, keepdim, true)
    }

    fn sum_or_mean(&self, op: &'static str, axes: &[usize], keepdim: bool, mean: bool) -> Var<F> {
        let shape = self.shape().to_vec();
        let axes = checked_axes(op, &shape, axes);
        let count: usize = axes.iter().map(|&a| shape[a]).product();
        let scale = if mean {
            F::cast(1.0 / count as f64)
        } else {
            F::one()
        };
        let kept = reduced_shape(&shape, &axes, true);
        let mut y = sum_keepdim(self.value(), &axes);
        if mean {
            y.mapv_inplace(|v| v * scale);
        }
        let y = y
            .into_shape_with_order(IxDyn(&reduced_shape(&shape, &axes, keepdim)))
            .expect("reduction keeps the element count");
        Var::from_op(op, y, &[self], move |g, _| {
            vec![Some(spread(g, &kept, &shape, scale))]
        })
    }

    /// `x.amax(dim=axes, keepdim=keepdim)`; the gradient goes to the first maximum of each
    /// reduced group (in row-major order), as `torch.max(x, dim)` does for ties.
    pub fn max_axes(&self, axes: &[usize], keepdim: bool) -> Var<F> {
        let shape = self.shape().to_vec();
        let axes = checked_axes("max_axes", &shape, axes);
        // Move the reduced axes last, so that each output element owns one contiguous row.
        let perm: Vec<usize> = (0..shape.len())
            .filter(|i| !axes.contains(i))
            .chain(axes.iter().copied())
            .collect();
        let xp = self.value().view().permuted_axes(perm.clone());
        let xp = xp.as_standard_layout();
        let permuted_shape = xp.shape().to_vec();
        let k: usize = axes.iter().map(|&a| shape[a]).product();
        assert!(k > 0, "max_axes: reducing an empty axis of shape {shape:?}");
        let rows = xp.as_slice().expect("standard layout").chunks(k);
        let (values, argmax): (Vec<F>, Vec<usize>) = rows
            .map(|row| {
                let mut best = 0;
                for (j, &v) in row.iter().enumerate() {
                    if v > row[best] {
                        best = j;
                    }
                }
                (row[best], best)
            })
            .unzip();
        let y = ArrayD::from_shape_vec(IxDyn(&reduced_shape(&shape, &axes, keepdim)), values)
            .expect("one maximum per output element");
        Var::from_op("max_axes", y, &[self], move |g, _| {
            let g = g.as_standard_layout();
            let mut gp = vec![F::zero(); argmax.len() * k];
            for (row, (&j, &gi)) in argmax.iter().zip(g.iter()).enumerate() {
                gp[row * k + j] = gi;
            }
            let gp = ArrayD::from_shape_vec(IxDyn(&permuted_shape), gp).expect("permuted shape");
            let mut inverse = vec![0; perm.len()];
            for (i, &p) in perm.iter().enumerate() {
                inverse[p] = i;
            }
            let gx = gp.permuted_axes(inverse).as_standard_layout().into_owned();
            vec![Some(gx)]
        })
    }

    /// `softmax(x, dim=axis)`: `exp(x - max) / sum(exp(x - max))`.
    /// Backward: `dx = y * (g - sum(g * y))` along the axis.
    pub fn softmax(&self, axis: usize) -> Var<F> {
        checked_axes("softmax", self.shape(), &[axis]);
        let mut y = self.value().as_standard_layout().into_owned();
        let n = y.shape()[axis];
        if axis + 1 == y.ndim() && n > 0 {
            // The last axis (attention): rows of a slice, their `exp` the vectorized slice
            // kernel (libm's scalar `expf` per element made the forward 3x the backward).
            let rows = y.as_slice_mut().expect("standard layout");
            rows.par_chunks_mut(n)
                .for_each_init(Vec::new, |shifted: &mut Vec<F>, row| {
                    let m = row.iter().fold(F::neg_infinity(), |m, &v| m.max(v));
                    shifted.clear();
                    shifted.extend(row.iter().map(|&v| v - m));
                    F::exp_into(shifted, row);
                    let s = ArrayView1::from(&*row).sum();
                    row.iter_mut().for_each(|v| *v /= s);
                });
        } else {
            Zip::from(y.lanes_mut(Axis(axis))).par_for_each(|mut lane| {
                let m = lane.fold(F::neg_infinity(), |m, &v| m.max(v));
                lane.mapv_inplace(|v| (v - m).exp());
                let s = lane.sum();
                lane.mapv_inplace(|v| v / s);
            });
        }
        let y = std::rc::Rc::new(y);
        let kept = std::rc::Rc::clone(&y);
        Var::from_op_shared("softmax", y, &[self], move |g, _| {
            let mut gx = g.as_standard_layout().into_owned();
            Zip::from(gx.lanes_mut(Axis(axis)))
                .and(kept.lanes(Axis(axis)))
                .par_for_each(|mut gl, yl| {
                    let dot: F = gl.iter().zip(yl.iter()).map(|(&a, &b)| a * b).sum();
                    Zip::from(&mut gl)
                        .and(&yl)
                        .for_each(|g, &y| *g = y * (*g - dot));
                });
            vec![Some(gx)]
        })
    }

    /// `log_softmax(x, dim=axis)`: `x - max - ln(sum(exp(x - max)))`.
    /// Backward: `dx = g - softmax(x) * sum(g)` along the axis.
    pub fn log_softmax(&self, axis: usize) -> Var<F> {
        checked_axes("log_softmax", self.shape(), &[axis]);
        let mut y = self.value().as_standard_layout().into_owned();
        Zip::from(y.lanes_mut(Axis(axis))).par_for_each(|mut lane| {
            let m = lane.fold(F::neg_infinity(), |m, &v| m.max(v));
            let log_sum = lane.fold(F::zero(), |s, &v| s + (v - m).exp()).ln();
            lane.mapv_inplace(|v| v - m - log_sum);
        });
        let y = std::rc::Rc::new(y);
        let kept = std::rc::Rc::clone(&y);
        Var::from_op_shared("log_softmax", y, &[self], move |g, _| {
            let mut gx = g.as_standard_layout().into_owned();
            Zip::from(gx.lanes_mut(Axis(axis)))
                .and(kept.lanes(Axis(axis)))
                .par_for_each(|mut gl, yl| {
                    let total: F = gl.sum();
                    Zip::from(&mut gl)
                        .and(&yl)
                        .for_each(|g, &y| *g -= y.exp() * total);
                });
            vec![Some(gx)]
        })
    }
}

#[cfg(test)]
mod tests {
    use ndarray::{arr1, ArrayD, IxDyn};

    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    /// Distinct values in shuffled order, so that no reduced group has a tie.
    fn without_ties(shape: &[usize], seed: u64) -> ArrayD<f64> {
        let r = random_input(shape, seed);
        let mut order: Vec<usize> = (0..r.len()).collect();
        order.sort_by(|&a, &b| r.as_slice().unwrap()[a].total_cmp(&r.as_slice().unwrap()[b]));
        let mut x = vec![0.0; r.len()];
        for (rank, &i) in order.iter().enumerate() {
            x[i] = rank as f64 / r.len() as f64 - 0.5;
        }
        ArrayD::from_shape_vec(IxDyn(shape), x).unwrap()
    }

    #[test]
    fn sums_and_means() {
        let x = random_input(&[2, 3, 5, 7], 11);
        gradcheck("sum_all", std::slice::from_ref(&x), |v| v[0].sum_all());
        gradcheck("mean_all", std::slice::from_ref(&x), |v| v[0].mean_all());
        for (axes, keepdim) in [
            (&[1usize, 3][..], true),
            (&[0, 2][..], false),
            (&[3][..], false),
        ] {
            gradcheck("sum_axes", std::slice::from_ref(&x), |v| {
                v[0].sum_axes(axes, keepdim)
            });
            gradcheck("mean_axes", std::slice::from_ref(&x), |v| {
                v[0].mean_axes(axes, keepdim)
            });
        }
    }

    #[test]
    fn reduced_values_and_shapes() {
        let x = Var::constant(
            ArrayD::from_shape_vec(IxDyn(&[2, 3]), vec![1.0, 5.0, 3.0, 4.0, 2.0, 6.0]).unwrap(),
        );
        assert_eq!(x.sum_axes(&[1], true).shape(), &[2, 1]);
        assert_eq!(
            x.sum_axes(&[0], false).value(),
            &arr1(&[5.0, 7.0, 9.0]).into_dyn()
        );
        assert_eq!(
            x.mean_axes(&[1], false).value(),
            &arr1(&[3.0, 4.0]).into_dyn()
        );
        assert_eq!(
            x.max_axes(&[1], false).value(),
            &arr1(&[5.0, 6.0]).into_dyn()
        );
        assert_eq!(x.max_axes(&[0, 1], false).value()[[]], 6.0);
        assert_eq!(x.mean_all().value()[[]], 3.5);
    }

    #[test]
    fn max_over_axes() {
        let x = without_ties(&[2, 3, 5, 7], 12);
        for (axes, keepdim) in [
            (&[1usize][..], true),
            (&[0, 2][..], false),
            (&[1, 3][..], true),
        ] {
            gradcheck("max_axes", std::slice::from_ref(&x), |v| {
                v[0].max_axes(axes, keepdim)
            });
        }
    }

    #[test]
    fn max_ties_send_the_gradient_to_the_first() {
        let tape = crate::autograd::Tape::new();
        let x = tape.leaf(arr1(&[1.0, 3.0, 3.0, 0.0]).into_dyn());
        let grads = x.max_axes(&[0], false).backward();
        assert_eq!(
            grads.get(&x).unwrap(),
            &arr1(&[0.0, 1.0, 0.0, 0.0]).into_dyn()
        );
    }

    #[test]
    fn softmax_family() {
        let x = random_input(&[2, 3, 5, 7], 13).mapv(|v| 3.0 * v);
        for axis in [1, 3] {
            gradcheck("softmax", std::slice::from_ref(&x), |v| v[0].softmax(axis));
            gradcheck("log_softmax", std::slice::from_ref(&x), |v| {
                v[0].log_softmax(axis)
            });
        }
    }

    /// The last axis's row path (vectorized `exp` for f32) against the definition in f64.
    #[test]
    fn last_axis_softmax_matches_the_definition() {
        let x = random_input(&[3, 4, 37], 14).mapv(|v| (5.0 * v) as f32);
        let y = Var::constant(x.clone()).softmax(2);
        for (xr, yr) in x.rows().into_iter().zip(y.value().rows()) {
            let m = xr.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
            let s: f64 = xr.iter().map(|&v| (v as f64 - m).exp()).sum();
            for (&v, &got) in xr.iter().zip(yr) {
                let want = (v as f64 - m).exp() / s;
                assert!(
                    (got as f64 - want).abs() <= 1e-6 * want.max(1e-3),
                    "{got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn softmax_is_stable_for_large_inputs() {
        let x = Var::constant(arr1(&[1000.0f32, 1001.0, 999.0]).into_dyn());
        let y = x.softmax(0);
        let e = [(-1.0f64).exp(), 1.0, (-2.0f64).exp()];
        let s: f64 = e.iter().sum();
        for (a, b) in y.value().iter().zip(e) {
            assert!((*a as f64 - b / s).abs() < 1e-6, "{a} vs {}", b / s);
        }
        let l = x.log_softmax(0);
        assert!((l.value()[[1]] as f64 - (1.0 / s).ln()).abs() < 1e-5);
    }
}
