//! Optimizers and learning-rate schedules with PyTorch's semantics, step for step.
//!
//! - [`AdamW`], `torch.optim.AdamW` (decoupled weight decay, bias correction, eps after the
//!   square root).
//! - [`Sgd`], `torch.optim.SGD` (momentum buffer, dampening, Nesterov, L2 weight decay).
//! - [`OneCycleLr`], `torch.optim.lr_scheduler.OneCycleLR`, as RAFT trains with it.
//! - [`clip_grad_norm()`], `torch.nn.utils.clip_grad_norm_`.
//!
//! Gradients arrive by parameter name (from [`Ctx::gradients`](crate::autograd::params::Ctx));
//! frozen parameters and names without a gradient are skipped, as PyTorch skips
//! `p.grad is None`. Optimizer state saves to and loads from a safetensors file, so training
//! resumes exactly.

mod adamw;
mod onecycle;
mod sgd;
mod state;

pub use adamw::{AdamW, AdamWConfig};
pub use onecycle::{Anneal, OneCycleLr, ScheduleError};
pub use sgd::{Sgd, SgdConfig};

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::ArrayD;

use crate::autograd::params::{ParamError, ParamStore};
use crate::autograd::Float;

/// Gradients by parameter name.
pub type Grads<F> = BTreeMap<String, ArrayD<F>>;

/// What a training loop needs from an optimizer.
pub trait Optimizer<F: Float> {
    /// One update of every trainable parameter that has a gradient.
    fn step(&mut self, store: &ParamStore<F>, grads: &Grads<F>);
    /// The current learning rate.
    fn lr(&self) -> f64;
    /// Sets the learning rate (a schedule calls this before each step).
    fn set_lr(&mut self, lr: f64);
    /// Writes the state (moments, step counts, hyper-parameters) to a safetensors file.
    fn save_state(&self, path: &Path) -> Result<(), ParamError>;
    /// Restores a state written by `save_state`, checked against the parameters of `store`.
    fn load_state(&mut self, path: &Path, store: &ParamStore<F>) -> Result<(), ParamError>;
}

/// Scales all gradients so that their joint L2 norm is at most `max_norm`, as
/// `torch.nn.utils.clip_grad_norm_`: with the total norm `n`, every gradient is multiplied by
/// `max_norm / (n + 1e-6)` when that is below 1. Returns `n` (before clipping), computed in f64;
/// a non-finite `n` is returned as is and the gradients are left alone.
pub fn clip_grad_norm<F: Float>(grads: &mut Grads<F>, max_norm: f64) -> f64 {
    let total = grads
        .values()
        .flat_map(|g| g.iter())
        .map(|x| x.as_f64() * x.as_f64())
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (total + 1e-6);
    if total.is_finite() && coef < 1.0 {
        let c = F::cast(coef);
        for g in grads.values_mut() {
            g.mapv_inplace(|x| x * c);
        }
    }
    total
}

#[cfg(test)]
mod tests;
