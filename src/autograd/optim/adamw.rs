//! `torch.optim.AdamW` (Loshchilov & Hutter), as PyTorch's single-tensor implementation
//! computes it, for step t = 1, 2, ... of each parameter p with gradient g:
//!
//! ```text
//! p   <- p * (1 - lr * weight_decay)            decoupled decay, before the Adam update
//! m   <- m + (1 - beta1) * (g - m)              (exp_avg.lerp_(g, 1 - beta1))
//! v   <- beta2 * v + (1 - beta2) * g * g
//! p   <- p - lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//! ```
//!
//! `amsgrad` and `maximize` are not implemented (neither RAFT nor FocusFlow uses them).

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{ArrayD, IxDyn, Zip};
use serde::{Deserialize, Serialize};

use super::{state, Grads, Optimizer};
use crate::autograd::params::{ParamError, ParamStore, StoredTensor};
use crate::autograd::Float;

/// Hyper-parameters of [`AdamW`]; `Default` is PyTorch's (lr 1e-3, betas (0.9, 0.999),
/// eps 1e-8, weight_decay 1e-2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamWConfig {
    pub lr: f64,
    pub betas: (f64, f64),
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        AdamWConfig {
            lr: 1e-3,
            betas: (0.9, 0.999),
            eps: 1e-8,
            weight_decay: 1e-2,
        }
    }
}

/// Per-parameter state: step count, first and second moments.
#[derive(Debug, Clone)]
struct Moments<F: Float> {
    step: u64,
    exp_avg: ArrayD<F>,
    exp_avg_sq: ArrayD<F>,
}

/// The AdamW optimizer.
#[derive(Debug, Clone)]
pub struct AdamW<F: Float> {
    pub config: AdamWConfig,
    state: BTreeMap<String, Moments<F>>,
}

impl<F: Float> AdamW<F> {
    /// A fresh optimizer (no state yet: moments start at zero on a parameter's first step).
    pub fn new(config: AdamWConfig) -> Self {
        AdamW {
            config,
            state: BTreeMap::new(),
        }
    }

    /// The number of steps taken for parameter `name`.
    pub fn steps_of(&self, name: &str) -> u64 {
        self.state.get(name).map_or(0, |s| s.step)
    }
}

impl<F: Float> Optimizer<F> for AdamW<F> {
    fn step(&mut self, store: &ParamStore<F>, grads: &Grads<F>) {
        let AdamWConfig {
            lr,
            betas: (beta1, beta2),
            eps,
            weight_decay,
        } = self.config;
        for (name, g) in grads {
            let Some(shape) = store.trainable_shape(name) else {
                continue;
            };
            assert_eq!(
                shape,
                g.shape(),
                "AdamW: gradient of `{name}` has shape {:?}, the parameter {shape:?}",
                g.shape()
            );
            let st = self.state.entry(name.clone()).or_insert_with(|| Moments {
                step: 0,
                exp_avg: ArrayD::zeros(IxDyn(&shape)),
                exp_avg_sq: ArrayD::zeros(IxDyn(&shape)),
            });
            st.step += 1;
            let t = st.step as f64;
            let step_size = F::cast(lr / (1.0 - beta1.powf(t)));
            let bc2_sqrt = F::cast((1.0 - beta2.powf(t)).sqrt());
            let decay = F::cast(1.0 - lr * weight_decay);
            let (w1, b2, w2, eps) = (
                F::cast(1.0 - beta1),
                F::cast(beta2),
                F::cast(1.0 - beta2),
                F::cast(eps),
            );
            store.update_param(name, |p| {
                Zip::from(p)
                    .and(g)
                    .and(&mut st.exp_avg)
                    .and(&mut st.exp_avg_sq)
                    .for_each(|p, &g, m, v| {
                        *p *= decay;
                        *m += (g - *m) * w1;
                        *v = *v * b2 + w2 * g * g;
                        let denom = v.sqrt() / bc2_sqrt + eps;
                        *p -= step_size * (*m / denom);
                    });
            });
        }
    }

    fn lr(&self) -> f64 {
        self.config.lr
    }

    fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    fn save_state(&self, path: &Path) -> Result<(), ParamError> {
        let mut fields = BTreeMap::new();
        for (name, s) in &self.state {
            let step = ArrayD::from_elem(IxDyn(&[]), s.step as i64);
            fields.insert(format!("{name}.step"), StoredTensor::I64(step));
            fields.insert(
                format!("{name}.exp_avg"),
                StoredTensor::from_float(&s.exp_avg),
            );
            fields.insert(
                format!("{name}.exp_avg_sq"),
                StoredTensor::from_float(&s.exp_avg_sq),
            );
        }
        state::save(path, "AdamW", &self.config, fields)
    }

    fn load_state(&mut self, path: &Path, store: &ParamStore<F>) -> Result<(), ParamError> {
        let loaded = state::load::<AdamWConfig, F>(path, "AdamW", store)?;
        let mut new_state = BTreeMap::new();
        for (name, fields) in &loaded.params {
            let moments = Moments {
                step: state::step_field(path, name, fields)?,
                exp_avg: state::float_field(path, name, fields, "exp_avg")?,
                exp_avg_sq: state::float_field(path, name, fields, "exp_avg_sq")?,
            };
            new_state.insert(name.clone(), moments);
        }
        self.config = loaded.config;
        self.state = new_state;
        Ok(())
    }
}
