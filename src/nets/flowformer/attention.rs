//! FlowFormer's attention pieces (`LatentCostFormer/attention.py`, `encoder.py`): `nn.Linear`,
//! `nn.LayerNorm`, the two-layer GELU feed-forward, multi-head scaled dot-product attention
//! batched into two big matmuls, `SelfAttentionLayer`, and `LinearPositionEmbeddingSine`.

use ndarray::{ArrayD, IxDyn};

use crate::autograd::init::Init;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};

/// `nn.Linear(cin, cout)`: `weight` `[cout, cin]`, `bias` `[cout]`, PyTorch's default init.
#[derive(Clone, Debug)]
pub struct Linear {
    weight: String,
    bias: String,
}

impl Linear {
    pub fn new<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize) -> Self {
        let (w, b) = (
            Init::KaimingUniform { fan_in: cin },
            Init::default_bias(cin),
        );
        Self::with_init(vb, cin, cout, w, b)
    }

    /// As [`Linear::new`] with other initial weights and bias.
    pub fn with_init<F: Float>(
        vb: &VarBuilder<F>,
        cin: usize,
        cout: usize,
        weight: Init,
        bias: Init,
    ) -> Self {
        Linear {
            weight: vb.param("weight", &[cout, cin], weight),
            bias: vb.param("bias", &[cout], bias),
        }
    }

    /// `x W^T + b` over the last dim.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        x.linear(&ctx.param(&self.weight), Some(&ctx.param(&self.bias)))
    }
}

/// `nn.LayerNorm(dim)` (eps 1e-5 unless [`LayerNorm::with_eps`], affine): `weight` ones,
/// `bias` zeros.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: String,
    bias: String,
    eps: f64,
}

impl LayerNorm {
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize) -> Self {
        Self::with_eps(vb, dim, 1e-5)
    }

    /// `nn.LayerNorm(dim, eps=eps)`.
    pub fn with_eps<F: Float>(vb: &VarBuilder<F>, dim: usize, eps: f64) -> Self {
        LayerNorm {
            weight: vb.param("weight", &[dim], Init::Const(1.0)),
            bias: vb.param("bias", &[dim], Init::Const(0.0)),
            eps,
        }
    }

    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let (w, b) = (ctx.param(&self.weight), ctx.param(&self.bias));
        x.layer_norm(Some(&w), Some(&b), self.eps)
    }
}

/// `ffn = Sequential(Linear(d, d), GELU(), Dropout, Linear(d, d), Dropout)` (dropout 0):
/// parameters `ffn.0.*` and `ffn.3.*`.
#[derive(Clone, Debug)]
pub struct FeedForward {
    fc1: Linear,
    fc2: Linear,
}

impl FeedForward {
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize) -> Self {
        FeedForward {
            fc1: Linear::new(&vb.pp(0), dim, dim),
            fc2: Linear::new(&vb.pp(3), dim, dim),
        }
    }

    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        self.fc2.forward(ctx, &self.fc1.forward(ctx, x).gelu())
    }
}

/// `[B, N, heads * d]` -> `[B, heads, N, d]`.
fn split_heads<F: Float>(x: &Var<F>, heads: usize) -> Var<F> {
    let s = x.shape().to_vec();
    let (b, n, c) = (s[0], s[1], s[2]);
    assert!(
        c % heads == 0,
        "attention: width {c} is not divisible by {heads} heads"
    );
    x.reshape(&[b, n, heads, c / heads]).permute(&[0, 2, 1, 3])
}

/// `MultiHeadAttention` / `BroadMultiHeadAttention`: `softmax(Q K^T (C/heads)^-1/2) V` per
/// head, for `Q` `[B, N, C]` (or `[1, N, C]`, shared by the batch), `K` `[B, M, C]`,
/// `V` `[B, M, Cv]`; result `[B, N, Cv]`. The scale uses the query width `C` as the
/// official code. All heads and all batch entries go through one batched matmul each.
pub fn multi_head_attention<F: Float>(q: &Var<F>, k: &Var<F>, v: &Var<F>, heads: usize) -> Var<F> {
    let (b, m) = (k.shape()[0], k.shape()[1]);
    let (n, c) = (q.shape()[1], q.shape()[2]);
    let q = if q.shape()[0] == b {
        q.clone()
    } else {
        q.broadcast_to(&[b, n, c])
    };
    let qh = split_heads(&q, heads);
    let kt = k.reshape(&[b, m, heads, c / heads]).permute(&[0, 2, 3, 1]);
    let scale = (c as f64 / heads as f64).powf(-0.5);
    let attn = qh.matmul(&kt).mul_scalar(scale).softmax(3);
    let out = attn.matmul(&split_heads(v, heads));
    let dv = v.shape()[2];
    out.permute(&[0, 2, 1, 3]).reshape(&[b, n, dv])
}

/// The official code's rounded pi.
#[allow(clippy::approx_constant)]
const OFFICIAL_PI: f64 = 3.14;

/// `LinearPositionEmbeddingSine(x, dim)` for points `[N, 2]` (x, y): per point
/// `[sin(3.14 x f / 200), cos(3.14 x f / 200), sin(3.14 y f / 200), cos(3.14 y f / 200)]`
/// with `f = 0..dim/4`; result `[N, 4 (dim / 4)]`. (3.14, not pi, as the official code.)
pub fn linear_position_embedding<F: Float>(points: &[(f64, f64)], dim: usize) -> ArrayD<F> {
    let q = dim / 4;
    ArrayD::from_shape_fn(IxDyn(&[points.len(), 4 * q]), |ix| {
        let (x, y) = points[ix[0]];
        let (part, f) = (ix[1] / q, (ix[1] % q) as f64);
        let coord = if part < 2 { x } else { y };
        let a = OFFICIAL_PI * coord * f / 200.0;
        F::cast(if part % 2 == 0 { a.sin() } else { a.cos() })
    })
}

/// The weights every FlowFormer attention layer has, under the official names (`norm1`,
/// `norm2`, `q`, `k`, `v`, `proj`, `ffn` in `SelfAttentionLayer`, `CrossAttentionLayer` and
/// `MemoryDecoderLayer`): `k` and `v` read `kv_dim` channels, `proj` reads `proj_in`.
#[derive(Clone, Debug)]
pub struct AttentionWeights {
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub proj: Linear,
    pub ffn: FeedForward,
}

impl AttentionWeights {
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize, kv_dim: usize, proj_in: usize) -> Self {
        AttentionWeights {
            norm1: LayerNorm::new(&vb.pp("norm1"), dim),
            norm2: LayerNorm::new(&vb.pp("norm2"), dim),
            q: Linear::new(&vb.pp("q"), dim, dim),
            k: Linear::new(&vb.pp("k"), kv_dim, dim),
            v: Linear::new(&vb.pp("v"), kv_dim, dim),
            proj: Linear::new(&vb.pp("proj"), proj_in, dim),
            ffn: FeedForward::new(&vb.pp("ffn"), dim),
        }
    }

    /// The closing residual of every layer: `x + ffn(norm2(x))`.
    pub fn feed_forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        x.add(&self.ffn.forward(ctx, &self.norm2.forward(ctx, x)))
    }
}

/// `SelfAttentionLayer` (`encoder.py`): pre-norm multi-head self-attention with output
/// projection and residual, then a pre-norm feed-forward with residual; on `[B, N, dim]`.
#[derive(Clone, Debug)]
pub struct SelfAttentionLayer {
    w: AttentionWeights,
    heads: usize,
}

impl SelfAttentionLayer {
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize, heads: usize) -> Self {
        SelfAttentionLayer {
            w: AttentionWeights::new(vb, dim, dim, dim),
            heads,
        }
    }

    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let w = &self.w;
        let h = w.norm1.forward(ctx, x);
        let (q, k, v) = (
            w.q.forward(ctx, &h),
            w.k.forward(ctx, &h),
            w.v.forward(ctx, &h),
        );
        let a = multi_head_attention(&q, &k, &v, self.heads);
        w.feed_forward(ctx, &x.add(&w.proj.forward(ctx, &a)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};

    /// The batched attention equals a direct per-row softmax(q.k * scale) v, head by head.
    #[test]
    fn flowformer_attention_matches_direct_formula() {
        let (b, n, m, c, heads) = (2, 3, 5, 8, 2);
        let q = random_input(&[1, n, c], 1);
        let k = random_input(&[b, m, c], 2);
        let v = random_input(&[b, m, 6], 3);
        let out = multi_head_attention(
            &Var::constant(q.clone()),
            &Var::constant(k.clone()),
            &Var::constant(v.clone()),
            heads,
        );
        let (d, dv) = (c / heads, 6 / heads);
        let scale = 1.0 / (d as f64).sqrt();
        for bi in 0..b {
            for h in 0..heads {
                for i in 0..n {
                    let logits: Vec<f64> = (0..m)
                        .map(|j| {
                            (0..d)
                                .map(|e| q[[0, i, h * d + e]] * k[[bi, j, h * d + e]])
                                .sum::<f64>()
                                * scale
                        })
                        .collect();
                    let mx = logits.iter().cloned().fold(f64::MIN, f64::max);
                    let z: f64 = logits.iter().map(|l| (l - mx).exp()).sum();
                    for e in 0..dv {
                        let want: f64 = (0..m)
                            .map(|j| (logits[j] - mx).exp() / z * v[[bi, j, h * dv + e]])
                            .sum();
                        let got = out.value()[[bi, i, h * dv + e]];
                        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
                    }
                }
            }
        }
    }

    /// The composite attention's gradient to Q, K and V matches finite differences.
    #[test]
    fn flowformer_attention_gradient() {
        let q = random_input(&[2, 3, 4], 4);
        let k = random_input(&[2, 5, 4], 5);
        let v = random_input(&[2, 5, 6], 6);
        gradcheck("multi_head_attention", &[q, k, v], |x| {
            multi_head_attention(&x[0], &x[1], &x[2], 2)
        });
    }

    #[test]
    fn flowformer_position_embedding_values() {
        let e = linear_position_embedding::<f64>(&[(4.0, 12.0)], 8);
        let a = |c: f64, f: f64| OFFICIAL_PI * c * f / 200.0;
        let want = [
            0.0,
            a(4.0, 1.0).sin(),
            1.0,
            a(4.0, 1.0).cos(),
            0.0,
            a(12.0, 1.0).sin(),
            1.0,
            a(12.0, 1.0).cos(),
        ];
        for (i, w) in want.iter().enumerate() {
            assert!((e[[0, i]] - w).abs() < 1e-15, "{i}: {} vs {w}", e[[0, i]]);
        }
    }
}
