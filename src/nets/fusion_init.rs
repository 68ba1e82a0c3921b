//! `MODEL.FUSION_INIT = zero`: a ControlNet-style start for the Condition Control Encoder
//! (Zhang et al. 2023, "zero convolutions"; ours: the official code initializes the fusion
//! convs' weights Kaiming-normal, fan-out, as every conv of `BasicParallelFusionLayer`).
//!
//! Every FusionUnit's CFE-to-FFE path (`fusion{i}.mask2img`) starts as the identity on the frame
//! features: the conv that reads the mask features is zero, so `img_out = img`:
//!
//! | fusion | `mask2img(q, v)` | zeroed |
//! |---|---|---|
//! | `1x1conv`, `1x1conv-unidirection` | `q + conv(v)` | `conv` weight and bias |
//! | `concat` | `conv(cat[q, v])` | bias and the `v` half of the weight; the `q` half is the identity |
//! | `SA` | `q + s(q, v) * conv_v(v)` | `conv_v` |
//! | `CA` | `q + c(q, v) * conv_v(v)` | `conv_v` weight and bias |
//!
//! The FFE then computes the host encoder's features whatever the mask, so a FocusRAFT whose
//! FFE, context FFE and updater are loaded from RAFT predicts exactly RAFT's flow, and
//! fine-tuning starts from the host network instead of from random features added to it. The
//! zeroed convs still receive gradients (`d out / d W = grad ⊗ v`), so the mask path is learnt.
//! `img2mask` (FFE to CFE) keeps its initialization: it changes only the CFE's features.

use ndarray::{ArrayD, IxDyn};

use crate::autograd::params::{ParamError, ParamStore};
use crate::autograd::Float;

/// Sets every `*.mask2img.*` tensor of `store` as the table above; returns the names changed.
pub fn zero_init_fusions<F: Float>(store: &ParamStore<F>) -> Result<Vec<String>, ParamError> {
    let mut changed = Vec::new();
    for name in store.names() {
        let Some((_, rest)) = name.split_once(".mask2img.") else {
            continue;
        };
        let Some(value) = store.get(&name) else {
            continue;
        };
        let new = match rest {
            "conv.weight" if is_concat_weight(value.shape()) => concat_identity(value.shape()),
            "conv.weight" | "conv.bias" | "conv_v.0.weight" | "conv_v.0.bias" => {
                ArrayD::zeros(value.raw_dim())
            }
            _ => continue,
        };
        store.set(&name, new)?;
        changed.push(name);
    }
    Ok(changed)
}

/// A `concat` fusion conv: `[C, 2C, 1, 1]`.
fn is_concat_weight(shape: &[usize]) -> bool {
    shape.len() == 4 && shape[1] == 2 * shape[0] && shape[2] == 1 && shape[3] == 1
}

/// `[C, 2C, 1, 1]` weights with `W[c, c] = 1` (the frame half passed through) and zero
/// elsewhere (the mask half).
fn concat_identity<F: Float>(shape: &[usize]) -> ArrayD<F> {
    let mut w = ArrayD::zeros(IxDyn(shape));
    for c in 0..shape[0] {
        w[[c, c, 0, 0]] = F::one();
    }
    w
}
