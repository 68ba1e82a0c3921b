//! RAFT's convolutional GRU cell (`ConvGRU` / each half of `SepConvGRU`, `core/update.py`):
//!
//! ```text
//! z = sigmoid(convz(cat[h, x]))    r = sigmoid(convr(cat[h, x]))
//! q = tanh(convq(cat[r * h, x]))   h' = (1 - z) * h + z * q
//! ```
//!
//! Written for a small training footprint: the concatenations are never kept (the convs read
//! their parts, [`Var::conv2d_cat`]) and the last line is one op that keeps only `h`, `z` and
//! `q`, which are kept anyway. Same values as the reference, op for op.

use ndarray::Zip;

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::Conv2d;

/// One GRU cell: `convz`, `convr`, `convq` over `hidden + input` channels.
#[derive(Clone, Debug)]
pub(super) struct GruCell {
    convz: Conv2d,
    convr: Conv2d,
    convq: Conv2d,
}

impl GruCell {
    /// Registers `convz{suffix}`, `convr{suffix}`, `convq{suffix}` under `vb`.
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        suffix: &str,
        hidden: usize,
        input: usize,
        k: (usize, usize),
    ) -> Self {
        let c = |n: &str| Conv2d::same(&vb.pp(format!("{n}{suffix}")), hidden + input, hidden, k);
        GruCell {
            convz: c("convz"),
            convr: c("convr"),
            convq: c("convq"),
        }
    }

    /// `h'` from the hidden state `h` and the input `x` given as the parts of its channel
    /// concatenation.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, h: &Var<F>, x: &[&Var<F>]) -> Var<F> {
        let hx = [&[h], x].concat();
        // convz and convr read the same input: one conv of both (same values, fewer passes).
        let gates = Conv2d::forward_stacked(ctx, &hx, &[&self.convz, &self.convr]);
        let (z, r) = (gates[0].sigmoid(), gates[1].sigmoid());
        let rh = r.mul(h);
        let q = self.convq.forward_cat(ctx, &[&[&rh], x].concat()).tanh();
        blend(h, &z, &q)
    }
}

/// `(1 - z) * h + z * q`, the GRU's convex blend of the old state and the candidate, as one
/// op. Backward: `dh = (1 - z) g`, `dz = (q - h) g`, `dq = z g`.
pub(super) fn blend<F: Float>(h: &Var<F>, z: &Var<F>, q: &Var<F>) -> Var<F> {
    assert!(
        h.shape() == z.shape() && h.shape() == q.shape(),
        "gru blend: shapes {:?}, {:?} and {:?} differ",
        h.shape(),
        z.shape(),
        q.shape()
    );
    let one = F::one();
    let y = Zip::from(h.value())
        .and(z.value())
        .and(q.value())
        .par_map_collect(|&h, &z, &q| (one - z) * h + z * q);
    let (hv, zv, qv) = (h.value_rc(), z.value_rc(), q.value_rc());
    Var::from_op("gru_blend", y, &[h, z, q], move |g, need| {
        // One closure per gradient, each reading only what it needs: through a shared helper
        // taking `fn(h, z, q)` pointers, every element was an indirect call and no loop
        // vectorized (the backward took 6x the forward's time).
        let (h, z, q) = (&*hv, &*zv, &*qv);
        vec![
            need[0].then(|| Zip::from(g).and(z).par_map_collect(|&g, &z| g * (one - z))),
            need[1].then(|| {
                Zip::from(g)
                    .and(h)
                    .and(q)
                    .par_map_collect(|&g, &h, &q| g * (q - h))
            }),
            need[2].then(|| Zip::from(g).and(z).par_map_collect(|&g, &z| g * z)),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};

    #[test]
    fn blend_is_the_gru_update_and_has_its_gradient() {
        let shape = [2, 3, 4, 5];
        let inputs: Vec<_> = (40..43).map(|s| random_input(&shape, s)).collect();
        gradcheck("gru_blend", &inputs, |v| blend(&v[0], &v[1], &v[2]));
        let [h, z, q] = [0, 1, 2].map(|i| Var::constant(inputs[i].clone()));
        let want = z.neg().add_scalar(1.0).mul(&h).add(&z.mul(&q));
        assert_eq!(blend(&h, &z, &q).value(), want.value());
    }
}
