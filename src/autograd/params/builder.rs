//! [`VarBuilder`]: registers tensors under a dotted prefix, so that network code names them
//! exactly as the PyTorch module tree does (`vb.pp("fnet").pp("layer1").pp(0)` is the prefix
//! `fnet.layer1.0`).

use ndarray::{ArrayD, IxDyn};

use super::store::{ParamStore, Slot};
use crate::autograd::init::Init;
use crate::autograd::Float;

/// A position in the module tree of a [`ParamStore`].
#[derive(Clone)]
pub struct VarBuilder<'s, F: Float> {
    store: &'s ParamStore<F>,
    prefix: String,
}

impl<'s, F: Float> VarBuilder<'s, F> {
    pub(crate) fn new(store: &'s ParamStore<F>, prefix: String) -> Self {
        VarBuilder { store, prefix }
    }

    /// The builder of a child module (`pp` = "push prefix"); accepts names and indices.
    pub fn pp(&self, child: impl ToString) -> VarBuilder<'s, F> {
        VarBuilder::new(self.store, self.name(&child.to_string()))
    }

    /// The dotted prefix of this module (`""` at the root).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The store this builder registers into.
    pub fn store(&self) -> &'s ParamStore<F> {
        self.store
    }

    /// The full name of `leaf` under this prefix.
    pub fn name(&self, leaf: &str) -> String {
        if self.prefix.is_empty() {
            leaf.to_string()
        } else {
            format!("{}.{}", self.prefix, leaf)
        }
    }

    /// Registers a trainable parameter (`nn.Parameter`) and returns its full name.
    pub fn param(&self, leaf: &str, shape: &[usize], init: Init) -> String {
        self.store.register_param(self.name(leaf), shape, init)
    }

    /// Registers a float buffer (`register_buffer`) and returns its full name.
    pub fn buffer(&self, leaf: &str, shape: &[usize], init: Init) -> String {
        self.store.register_buffer(self.name(leaf), shape, init)
    }

    /// Registers a scalar integer buffer starting at 0 (BatchNorm's `num_batches_tracked`).
    pub fn int_buffer(&self, leaf: &str) -> String {
        let zero = ArrayD::zeros(IxDyn(&[]));
        self.store.register(self.name(leaf), Slot::IntBuffer(zero))
    }
}
