//! [`Ctx`]: the store as one forward pass sees it.
//!
//! Each parameter becomes one tape leaf the first time it is asked for (shared by every later
//! use in the same pass, so gradients of a weight used twice add up); frozen parameters and
//! parameters read under a no-grad tape are untracked constants. After `backward`,
//! [`Ctx::gradients`] returns d(loss)/d(parameter) by name, ready for an optimizer.

use std::cell::RefCell;
use std::collections::BTreeMap;

use ndarray::ArrayD;

use super::store::{ParamStore, Slot};
use crate::autograd::{Float, Gradients, Tape, Var};

/// One forward pass's view of a [`ParamStore`].
pub struct Ctx<'s, F: Float> {
    store: &'s ParamStore<F>,
    tape: Tape<F>,
    /// Hands out untracked leaves (frozen parameters).
    constants: Tape<F>,
    training: bool,
    used: RefCell<BTreeMap<String, Var<F>>>,
    derived: RefCell<BTreeMap<String, Var<F>>>,
}

impl<'s, F: Float> Ctx<'s, F> {
    pub(crate) fn new(store: &'s ParamStore<F>, tape: Tape<F>, training: bool) -> Self {
        Ctx {
            store,
            tape,
            constants: Tape::no_grad(),
            training,
            used: RefCell::new(BTreeMap::new()),
            derived: RefCell::new(BTreeMap::new()),
        }
    }

    /// A value computed from parameters, made by `make` the first time `key` is asked for in
    /// this pass and shared by every later use (as parameters are), e.g. two convs' weights
    /// stacked into one (`Conv2d::forward_stacked`): its gradient then flows back into the
    /// parameters once per pass.
    pub fn derived(&self, key: &str, make: impl FnOnce() -> Var<F>) -> Var<F> {
        if let Some(v) = self.derived.borrow().get(key) {
            return v.clone();
        }
        let v = make();
        self.derived.borrow_mut().insert(key.to_string(), v.clone());
        v
    }

    /// Training mode (BatchNorm uses batch statistics, dropout drops) or evaluation mode.
    pub fn is_training(&self) -> bool {
        self.training
    }

    /// The tape of this pass.
    pub fn tape(&self) -> &Tape<F> {
        &self.tape
    }

    /// The store behind this pass.
    pub fn store(&self) -> &'s ParamStore<F> {
        self.store
    }

    /// The parameter `name` as a leaf of this pass's tape (untracked if frozen).
    ///
    /// Panics if `name` is not a parameter: names come from the network's own registration,
    /// so an unknown name is a bug in the network code, not bad input.
    pub fn param(&self, name: &str) -> Var<F> {
        if let Some(v) = self.used.borrow().get(name) {
            return v.clone();
        }
        let found = self.store.with_slot(name, |s| match s {
            Slot::Param { value, frozen } => Some((value.clone(), *frozen)),
            _ => None,
        });
        let Some(Some((value, frozen))) = found else {
            panic!("Ctx::param: `{name}` is not a registered parameter");
        };
        let var = if frozen {
            self.constants.leaf_rc(value)
        } else {
            self.tape.leaf_rc(value)
        };
        self.used.borrow_mut().insert(name.to_string(), var.clone());
        var
    }

    /// A copy of the float buffer `name` (panics if there is none: a network-code bug).
    pub fn buffer(&self, name: &str) -> ArrayD<F> {
        self.store
            .with_slot(name, |s| match s {
                Slot::Buffer(b) => Some(b.clone()),
                _ => None,
            })
            .flatten()
            .unwrap_or_else(|| panic!("Ctx::buffer: `{name}` is not a registered buffer"))
    }

    /// Overwrites the float buffer `name` (BatchNorm's running statistics in training).
    pub fn set_buffer(&self, name: &str, value: ArrayD<F>) {
        if let Err(e) = self.store.set(name, value) {
            panic!("Ctx::set_buffer: {e}");
        }
    }

    /// The integer buffer `name`.
    pub fn int_buffer(&self, name: &str) -> ArrayD<i64> {
        self.store
            .get_int(name)
            .unwrap_or_else(|| panic!("Ctx::int_buffer: `{name}` is not an integer buffer"))
    }

    /// Adds one to every element of the integer buffer `name` (`num_batches_tracked += 1`).
    pub fn increment_int_buffer(&self, name: &str) {
        let b = self.int_buffer(name);
        let next = b.mapv(|x| x + 1);
        if let Err(e) = self.store.set_int(name, next) {
            panic!("Ctx::increment_int_buffer: {e}");
        }
    }

    /// The gradient of every trainable parameter this pass used and the loss depends on.
    pub fn gradients(&self, grads: &Gradients<F>) -> BTreeMap<String, ArrayD<F>> {
        self.used
            .borrow()
            .iter()
            .filter_map(|(name, v)| grads.get(v).map(|g| (name.clone(), g.clone())))
            .collect()
    }

    /// As [`Ctx::gradients`], moving the arrays out of `grads` instead of copying them.
    pub fn into_gradients(&self, mut grads: Gradients<F>) -> BTreeMap<String, ArrayD<F>> {
        self.used
            .borrow()
            .iter()
            .filter_map(|(name, v)| grads.remove(v).map(|g| (name.clone(), g)))
            .collect()
    }
}
