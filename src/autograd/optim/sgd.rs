//! `torch.optim.SGD`, for a parameter p with gradient g:
//!
//! ```text
//! d   <- g + weight_decay * p                                  (L2 decay, if non-zero)
//! buf <- d on the first step, else momentum * buf + (1 - dampening) * d
//! d   <- d + momentum * buf  (Nesterov)   or   buf  (plain momentum)
//! p   <- p - lr * d
//! ```
//! With `momentum == 0` there is no buffer and `d` is used directly.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{ArrayD, Zip};
use serde::{Deserialize, Serialize};

use super::{state, Grads, Optimizer};
use crate::autograd::params::{ParamError, ParamStore, StoredTensor};
use crate::autograd::Float;

/// Hyper-parameters of [`Sgd`] (PyTorch's defaults apart from `lr`, which PyTorch requires).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SgdConfig {
    pub lr: f64,
    pub momentum: f64,
    pub dampening: f64,
    pub weight_decay: f64,
    pub nesterov: bool,
}

impl SgdConfig {
    /// Plain SGD with learning rate `lr` and momentum `momentum`.
    pub fn new(lr: f64, momentum: f64) -> Self {
        SgdConfig {
            lr,
            momentum,
            dampening: 0.0,
            weight_decay: 0.0,
            nesterov: false,
        }
    }
}

/// Stochastic gradient descent with momentum.
#[derive(Debug, Clone)]
pub struct Sgd<F: Float> {
    pub config: SgdConfig,
    momentum_buffer: BTreeMap<String, ArrayD<F>>,
}

impl<F: Float> Sgd<F> {
    /// A fresh optimizer.
    pub fn new(config: SgdConfig) -> Self {
        Sgd {
            config,
            momentum_buffer: BTreeMap::new(),
        }
    }
}

impl<F: Float> Optimizer<F> for Sgd<F> {
    fn step(&mut self, store: &ParamStore<F>, grads: &Grads<F>) {
        let c = self.config;
        let (lr, wd, mom, damp) = (
            F::cast(c.lr),
            F::cast(c.weight_decay),
            F::cast(c.momentum),
            F::cast(1.0 - c.dampening),
        );
        for (name, g) in grads {
            let Some(shape) = store.trainable_shape(name) else {
                continue;
            };
            assert_eq!(
                shape,
                g.shape(),
                "Sgd: gradient of `{name}` has the wrong shape"
            );
            let buffers = &mut self.momentum_buffer;
            store.update_param(name, |p| {
                let mut d = g.clone();
                if c.weight_decay != 0.0 {
                    Zip::from(&mut d).and(&*p).for_each(|d, &p| *d += wd * p);
                }
                if c.momentum != 0.0 {
                    let buf = match buffers.get_mut(name) {
                        Some(buf) => {
                            Zip::from(&mut *buf)
                                .and(&d)
                                .for_each(|b, &d| *b = *b * mom + damp * d);
                            buf
                        }
                        None => buffers.entry(name.clone()).or_insert_with(|| d.clone()),
                    };
                    if c.nesterov {
                        Zip::from(&mut d).and(&*buf).for_each(|d, &b| *d += mom * b);
                    } else {
                        d.assign(buf);
                    }
                }
                Zip::from(p).and(&d).for_each(|p, &d| *p -= lr * d);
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
        let fields = self
            .momentum_buffer
            .iter()
            .map(|(n, b)| (format!("{n}.momentum_buffer"), StoredTensor::from_float(b)))
            .collect();
        state::save(path, "SGD", &self.config, fields)
    }

    fn load_state(&mut self, path: &Path, store: &ParamStore<F>) -> Result<(), ParamError> {
        let loaded = state::load::<SgdConfig, F>(path, "SGD", store)?;
        let mut buffers = BTreeMap::new();
        for (name, fields) in &loaded.params {
            buffers.insert(
                name.clone(),
                state::float_field(path, name, fields, "momentum_buffer")?,
            );
        }
        self.config = loaded.config;
        self.momentum_buffer = buffers;
        Ok(())
    }
}
