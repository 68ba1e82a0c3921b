//! What a convolution keeps of its input for the backward: the parts of a channel
//! concatenation, each read through an optional relu, joined only when a gradient needs them.
//!
//! A network that writes `conv(cat[h, x])` or `conv(relu(norm(..)))` makes a new tensor per
//! call that only the conv would keep; reading the parts (which their own ops keep anyway)
//! instead takes that tensor off a training step's saved activations at the price of joining
//! them again in the backward, a copy next to the GEMMs.

use std::borrow::Cow;
use std::rc::Rc;

use ndarray::{ArrayD, Zip};
use rayon::prelude::*;

use super::layout::contiguous;
use super::shape::{cat, slice_owned};
use crate::autograd::{Float, Var};

/// The `H x W` planes of an NCHW conv input, read from the parts of a channel concatenation
/// in place, each through an optional relu.
pub(super) struct Planes<'a, F> {
    /// Each part's elements (`[N, C_i, H, W]`, standard layout) and channel count `C_i`.
    parts: Vec<(&'a [F], usize)>,
    plane: usize,
    /// Whether the input is `relu(parts)`.
    pub relu: bool,
}

impl<'a, F: Float> Planes<'a, F> {
    /// One standard-layout `[N, C, H, W]` buffer.
    pub fn contiguous(x: &'a [F], channels: usize, plane: usize) -> Self {
        Planes {
            parts: vec![(x, channels)],
            plane,
            relu: false,
        }
    }

    /// Channel `ci` of image `n` (channels counted across the parts).
    pub fn plane(&self, n: usize, ci: usize) -> &'a [F] {
        let mut ci = ci;
        for &(x, c) in &self.parts {
            if ci < c {
                return &x[(n * c + ci) * self.plane..][..self.plane];
            }
            ci -= c;
        }
        panic!("conv input: channel {ci} past the last part");
    }
}

/// Elements per parallel task of the relu.
const CHUNK: usize = 1 << 16;

/// `x = max(x, 0)` in place, in parallel (the joined input's relu, and `conv2d_relu`'s output).
pub(super) fn relu_in_place<F: Float>(x: &mut [F]) {
    x.par_chunks_mut(CHUNK)
        .for_each(|c| c.iter_mut().for_each(|v| *v = v.max(F::zero())));
}

/// The NCHW input `[relu](cat(parts, 1))` of a conv.
pub(super) struct ConvInput<F: Float> {
    parts: Vec<Rc<ArrayD<F>>>,
    relu: bool,
    shape: Vec<usize>,
}

impl<F: Float> ConvInput<F> {
    /// Keeps `parts` (NCHW, equal N, H, W); `relu` reads them through `max(x, 0)`.
    pub fn new(op: &str, parts: &[&Var<F>], relu: bool) -> Self {
        let first = parts.first().unwrap_or_else(|| panic!("{op}: no input"));
        let mut shape = first.shape().to_vec();
        for p in &parts[1..] {
            let s = p.shape();
            assert!(
                s.len() == 4
                    && shape.len() == 4
                    && (s[0], s[2], s[3]) == (shape[0], shape[2], shape[3]),
                "{op}: inputs {shape:?} and {s:?} cannot be joined along the channels"
            );
            shape[1] += s[1];
        }
        ConvInput {
            parts: parts.iter().map(|p| p.value_rc()).collect(),
            relu,
            shape,
        }
    }

    /// The shape of the joined input.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The input's planes read from the parts in place, if every part is in standard layout
    /// (what the implicit GEMM's forward reads: no joined copy, the relu applied as it reads).
    pub fn planes(&self) -> Option<Planes<'_, F>> {
        let plane = self.shape[2] * self.shape[3];
        let parts = self
            .parts
            .iter()
            .map(|p| Some((p.as_slice()?, p.shape()[1])));
        Some(Planes {
            parts: parts.collect::<Option<_>>()?,
            plane,
            relu: self.relu,
        })
    }

    /// The joined input as one standard-layout buffer (borrowed for one part and no relu).
    pub fn joined(&self) -> Cow<'_, [F]> {
        let joined = match &self.parts[..] {
            [one] => contiguous(one),
            parts => {
                let views: Vec<_> = parts.iter().map(|p| p.view()).collect();
                Cow::Owned(cat(&views, 1).into_raw_vec_and_offset().0)
            }
        };
        if !self.relu {
            return joined;
        }
        let mut x = joined.into_owned();
        relu_in_place(&mut x);
        Cow::Owned(x)
    }

    /// The gradient `dx` of the joined input (standard layout) as the gradients of the parts
    /// that `need` one (through the relu's mask `x > 0`).
    pub fn part_grads(&self, dx: Vec<F>, need: &[bool]) -> Vec<Option<ArrayD<F>>> {
        let mask = |mut g: ArrayD<F>, x: &ArrayD<F>| {
            if self.relu {
                // d relu = [x > 0], as `Var::relu`'s.
                Zip::from(&mut g).and(x).par_for_each(|g, &x| {
                    *g = if x > F::zero() { *g } else { F::zero() };
                });
            }
            g
        };
        let dx = ArrayD::from_shape_vec(self.shape.clone(), dx).expect("input gradient size");
        if let [one] = &self.parts[..] {
            return vec![need[0].then(|| mask(dx, one))];
        }
        let mut start = 0;
        self.parts
            .iter()
            .zip(need)
            .map(|(x, &n)| {
                let len = x.shape()[1];
                start += len;
                n.then(|| mask(slice_owned(&dx, 1, start - len, len), x))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::ops::Conv2dOpts;
    use crate::autograd::{Tape, Var};

    #[test]
    fn conv2d_cat_is_the_conv_of_the_concatenation() {
        let o = Conv2dOpts::new().padding2((1, 2));
        let x: Vec<_> = [2, 1, 3]
            .iter()
            .zip(20..)
            .map(|(&c, seed)| random_input(&[2, c, 5, 6], seed))
            .collect();
        let (w, b) = (random_input(&[4, 6, 3, 5], 23), random_input(&[4], 24));
        let inputs = [x.clone(), vec![w.clone(), b.clone()]].concat();
        gradcheck("conv2d_cat", &inputs, |v| {
            Var::conv2d_cat(&[&v[0], &v[1], &v[2]], &v[3], Some(&v[4]), o)
        });
        // Same values as conv2d(cat(parts)), and a constant part gets no gradient while the
        // others get theirs.
        let tape = Tape::new();
        let parts = [
            tape.leaf(x[0].clone()),
            Var::constant(x[1].clone()),
            tape.leaf(x[2].clone()),
        ];
        let (w, b) = (tape.leaf(w), Var::constant(b));
        let y = Var::conv2d_cat(&[&parts[0], &parts[1], &parts[2]], &w, Some(&b), o);
        let joined = Var::concat(&[&parts[0], &parts[1], &parts[2]], 1);
        let want = joined.conv2d(&w, Some(&b), o);
        assert_eq!(y.value(), want.value());
        let seed = random_input(y.shape(), 25);
        let (got, want) = (y.backward_with(seed.clone()), want.backward_with(seed));
        for p in [&parts[0], &parts[2], &w] {
            assert_eq!(got.get(p), want.get(p));
        }
        assert!(got.get(&parts[0]).is_some() && got.get(&parts[1]).is_none());
    }

    #[test]
    fn conv2d_relu_input_is_the_conv_of_the_relu() {
        let o = Conv2dOpts::new().padding(1);
        let inputs = [
            random_input(&[2, 3, 6, 5], 30),
            random_input(&[4, 3, 3, 3], 31),
            random_input(&[4], 32),
        ];
        gradcheck("conv2d", &inputs, |v| {
            v[0].conv2d_relu_input(&v[1], Some(&v[2]), o)
        });
        let tape = Tape::new();
        let [x, w, b] = inputs.map(|a| tape.leaf(a));
        let y = x.conv2d_relu_input(&w, Some(&b), o);
        let want = x.relu().conv2d(&w, Some(&b), o);
        assert_eq!(y.value(), want.value());
        let seed = random_input(y.shape(), 33);
        let (got, want) = (y.backward_with(seed.clone()), want.backward_with(seed));
        for p in [&x, &w, &b] {
            assert_eq!(got.get(p), want.get(p));
        }
    }

    /// With 8 or more input channels the forward is an implicit GEMM that reads the parts and
    /// the relu in place ([`Planes`]): the same values as joining them first.
    #[test]
    fn implicit_forward_reads_parts_and_relu_in_place() {
        let o = Conv2dOpts::new().padding(1);
        let parts = [
            random_input(&[2, 5, 6, 7], 40),
            random_input(&[2, 4, 6, 7], 41),
        ];
        let (w, b) = (random_input(&[3, 9, 3, 3], 42), random_input(&[3], 43));
        let geom =
            super::super::conv::geometry("t", &[2, 9, 6, 7], w.shape(), (1, 1), (1, 1), (1, 1), 1);
        assert!(super::super::conv_implicit::applies(&geom));
        let [p0, p1, w, b] = [&parts[0], &parts[1], &w, &b].map(|a| Var::constant(a.clone()));
        let joined = Var::concat(&[&p0, &p1], 1);
        let want = joined.conv2d(&w, Some(&b), o);
        let got = Var::conv2d_cat(&[&p0, &p1], &w, Some(&b), o);
        assert_eq!(got.value(), want.value());
        let want = joined.relu().conv2d(&w, Some(&b), o);
        assert_eq!(
            joined.conv2d_relu_input(&w, Some(&b), o).value(),
            want.value()
        );
    }
}
