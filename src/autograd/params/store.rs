//! [`ParamStore`]: the state_dict of a network, by dotted PyTorch name.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::rc::Rc;

use ndarray::ArrayD;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{Ctx, LoadReport, ParamError, ShapeMismatch, StoredTensor, VarBuilder};
use crate::autograd::init::Init;
use crate::autograd::{Float, Tape};

/// One named tensor of the store.
pub(crate) enum Slot<F: Float> {
    /// A parameter (`nn.Parameter`); frozen ones get no gradient and are not updated.
    Param { value: Rc<ArrayD<F>>, frozen: bool },
    /// A float buffer (`register_buffer`, e.g. BatchNorm running statistics).
    Buffer(ArrayD<F>),
    /// An integer buffer (`num_batches_tracked`).
    IntBuffer(ArrayD<i64>),
}

struct Inner<F: Float> {
    /// In registration order, as PyTorch's `state_dict()` lists them.
    slots: Vec<(String, Slot<F>)>,
    index: HashMap<String, usize>,
}

/// Named parameters and buffers of a network.
///
/// Initial values are drawn from a ChaCha8 generator keyed by the store's seed and the
/// tensor's name (its stream number is a hash of the name), so a tensor's initial value depends
/// only on `(seed, name, shape, init)`: adding a layer does not change the others, and two
/// networks that share names (RAFT and FocusRAFT) start from the same values for them.
pub struct ParamStore<F: Float> {
    seed: u64,
    inner: RefCell<Inner<F>>,
}

/// 64-bit FNV-1a: a fixed, platform-independent hash of a tensor name.
fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Whether `name` lies under the dotted `prefix` (`""` covers everything).
pub(crate) fn under_prefix(name: &str, prefix: &str) -> bool {
    prefix.is_empty()
        || name == prefix
        || (name.starts_with(prefix) && name[prefix.len()..].starts_with('.'))
}

impl<F: Float> ParamStore<F> {
    /// An empty store whose initialisation is seeded by `seed`.
    pub fn new(seed: u64) -> Self {
        ParamStore {
            seed,
            inner: RefCell::new(Inner {
                slots: Vec::new(),
                index: HashMap::new(),
            }),
        }
    }

    /// The seed of the initialisation.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The builder at the root of the module tree (empty prefix).
    pub fn root(&self) -> VarBuilder<'_, F> {
        VarBuilder::new(self, String::new())
    }

    /// The view of the store that one forward pass uses.
    pub fn ctx(&self, tape: &Tape<F>, training: bool) -> Ctx<'_, F> {
        Ctx::new(self, tape.clone(), training)
    }

    /// The generator that initialises `name`.
    fn rng_for(&self, name: &str) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(fnv1a(name));
        rng
    }

    /// Registers a tensor. Registering one name twice is a bug in the network code.
    pub(crate) fn register(&self, name: String, slot: Slot<F>) -> String {
        let mut inner = self.inner.borrow_mut();
        assert!(
            !inner.index.contains_key(&name),
            "ParamStore: `{name}` is registered twice"
        );
        let i = inner.slots.len();
        inner.index.insert(name.clone(), i);
        inner.slots.push((name.clone(), slot));
        name
    }

    /// Registers a trainable parameter initialised by `init`.
    pub(crate) fn register_param(&self, name: String, shape: &[usize], init: Init) -> String {
        let value = init.sample(shape, &mut self.rng_for(&name));
        self.register(
            name,
            Slot::Param {
                value: Rc::new(value),
                frozen: false,
            },
        )
    }

    /// Registers a float buffer initialised by `init`.
    pub(crate) fn register_buffer(&self, name: String, shape: &[usize], init: Init) -> String {
        let value = init.sample(shape, &mut self.rng_for(&name));
        self.register(name, Slot::Buffer(value))
    }

    /// Runs `f` on the slot of `name`, if there is one.
    pub(crate) fn with_slot<R>(&self, name: &str, f: impl FnOnce(&mut Slot<F>) -> R) -> Option<R> {
        let mut inner = self.inner.borrow_mut();
        let i = *inner.index.get(name)?;
        Some(f(&mut inner.slots[i].1))
    }

    /// Every name (parameters and buffers) in registration order, as `state_dict().keys()`.
    pub fn names(&self) -> Vec<String> {
        let inner = self.inner.borrow();
        inner.slots.iter().map(|(n, _)| n.clone()).collect()
    }

    /// The names of the parameters (frozen included), as `named_parameters()`.
    pub fn param_names(&self) -> Vec<String> {
        let inner = self.inner.borrow();
        inner
            .slots
            .iter()
            .filter(|(_, s)| matches!(s, Slot::Param { .. }))
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// Whether `name` is registered.
    pub fn contains(&self, name: &str) -> bool {
        self.inner.borrow().index.contains_key(name)
    }

    fn count(&self, keep: impl Fn(bool) -> bool) -> usize {
        let inner = self.inner.borrow();
        inner
            .slots
            .iter()
            .map(|(_, s)| match s {
                Slot::Param { value, frozen } if keep(*frozen) => value.len(),
                _ => 0,
            })
            .sum()
    }

    /// Number of parameter elements, as `sum(p.numel() for p in model.parameters())`.
    pub fn num_params(&self) -> usize {
        self.count(|_| true)
    }

    /// Number of parameter elements that are not frozen.
    pub fn num_trainable(&self) -> usize {
        self.count(|frozen| !frozen)
    }

    /// Freezes every parameter under the dotted `prefix` (`""`: all); returns how many.
    pub fn freeze(&self, prefix: &str) -> usize {
        self.set_frozen(prefix, true)
    }

    /// Unfreezes every parameter under `prefix`; returns how many.
    pub fn unfreeze(&self, prefix: &str) -> usize {
        self.set_frozen(prefix, false)
    }

    fn set_frozen(&self, prefix: &str, to: bool) -> usize {
        let mut inner = self.inner.borrow_mut();
        let mut n = 0;
        for (name, slot) in inner.slots.iter_mut() {
            if let Slot::Param { frozen, .. } = slot {
                if under_prefix(name, prefix) {
                    *frozen = to;
                    n += 1;
                }
            }
        }
        n
    }

    /// Whether `name` is a frozen parameter.
    pub fn is_frozen(&self, name: &str) -> bool {
        self.with_slot(name, |s| matches!(s, Slot::Param { frozen: true, .. }))
            .unwrap_or(false)
    }

    /// A copy of the float parameter or buffer `name`.
    pub fn get(&self, name: &str) -> Option<ArrayD<F>> {
        self.with_slot(name, |s| match s {
            Slot::Param { value, .. } => Some((**value).clone()),
            Slot::Buffer(b) => Some(b.clone()),
            Slot::IntBuffer(_) => None,
        })
        .flatten()
    }

    /// A copy of the integer buffer `name`.
    pub fn get_int(&self, name: &str) -> Option<ArrayD<i64>> {
        self.with_slot(name, |s| match s {
            Slot::IntBuffer(b) => Some(b.clone()),
            _ => None,
        })
        .flatten()
    }

    /// Replaces the float parameter or buffer `name` (same shape required).
    pub fn set(&self, name: &str, value: ArrayD<F>) -> Result<(), ParamError> {
        let value = value.as_standard_layout().into_owned();
        self.with_slot(name, |s| {
            let target_shape = match s {
                Slot::Param { value: v, .. } => v.shape().to_vec(),
                Slot::Buffer(b) => b.shape().to_vec(),
                Slot::IntBuffer(_) => return Err(ParamError::UnknownName(name.to_string())),
            };
            if target_shape != value.shape() {
                return Err(ParamError::Shape {
                    name: name.to_string(),
                    expected: target_shape,
                    found: value.shape().to_vec(),
                });
            }
            match s {
                Slot::Param { value: v, .. } => *v = Rc::new(value),
                Slot::Buffer(b) => *b = value,
                Slot::IntBuffer(_) => {}
            }
            Ok(())
        })
        .unwrap_or_else(|| Err(ParamError::UnknownName(name.to_string())))
    }

    /// Replaces the integer buffer `name` (same shape required).
    pub fn set_int(&self, name: &str, value: ArrayD<i64>) -> Result<(), ParamError> {
        self.with_slot(name, |s| match s {
            Slot::IntBuffer(b) if b.shape() == value.shape() => {
                *b = value;
                Ok(())
            }
            Slot::IntBuffer(b) => Err(ParamError::Shape {
                name: name.to_string(),
                expected: b.shape().to_vec(),
                found: value.shape().to_vec(),
            }),
            _ => Err(ParamError::UnknownName(name.to_string())),
        })
        .unwrap_or_else(|| Err(ParamError::UnknownName(name.to_string())))
    }

    /// Updates the parameter `name` in place (optimizers). Returns `false` for unknown or
    /// frozen names, which are left alone.
    pub(crate) fn update_param(&self, name: &str, f: impl FnOnce(&mut ArrayD<F>)) -> bool {
        self.with_slot(name, |s| match s {
            Slot::Param {
                value,
                frozen: false,
            } => {
                f(Rc::make_mut(value));
                true
            }
            _ => false,
        })
        .unwrap_or(false)
    }

    /// The shape of the parameter `name` if it is trainable (not frozen).
    pub(crate) fn trainable_shape(&self, name: &str) -> Option<Vec<usize>> {
        self.with_slot(name, |s| match s {
            Slot::Param {
                value,
                frozen: false,
            } => Some(value.shape().to_vec()),
            _ => None,
        })
        .flatten()
    }

    /// Every tensor, as a state_dict to save.
    pub fn state_dict(&self) -> BTreeMap<String, StoredTensor> {
        let inner = self.inner.borrow();
        inner
            .slots
            .iter()
            .map(|(name, s)| {
                let t = match s {
                    Slot::Param { value, .. } => StoredTensor::from_float(value),
                    Slot::Buffer(b) => StoredTensor::from_float(b),
                    Slot::IntBuffer(b) => StoredTensor::I64(b.clone()),
                };
                (name.clone(), t)
            })
            .collect()
    }

    /// Loads a state_dict, as `load_state_dict`: `map` renames each source name to a store
    /// name (`None` drops the tensor on purpose); tensors whose name, kind (float / integer)
    /// and shape match are copied (floats converted to `F`), the rest are reported. In
    /// `strict` mode a report that is not clean is an error and nothing is changed. `source`
    /// names the origin (a file) in errors.
    pub fn load_tensors(
        &self,
        tensors: BTreeMap<String, StoredTensor>,
        strict: bool,
        source: &str,
        map: impl Fn(&str) -> Option<String>,
    ) -> Result<LoadReport, ParamError> {
        let mut report = LoadReport::default();
        let mut accepted: Vec<(String, StoredTensor)> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (file_name, t) in tensors {
            let Some(name) = map(&file_name) else {
                continue;
            };
            let expected = self.with_slot(&name, |s| match s {
                Slot::Param { value, .. } => (value.shape().to_vec(), false),
                Slot::Buffer(b) => (b.shape().to_vec(), false),
                Slot::IntBuffer(b) => (b.shape().to_vec(), true),
            });
            // Unknown names, and a second source tensor mapped onto an already matched name.
            let Some((shape, is_int)) = expected.filter(|_| !seen.contains(&name)) else {
                report.unexpected.push(file_name);
                continue;
            };
            seen.insert(name.clone());
            if is_int != matches!(t, StoredTensor::I64(_)) {
                report.dtype_mismatch.push(name);
            } else if shape != t.shape() {
                report.shape_mismatch.push(ShapeMismatch {
                    name,
                    expected: shape,
                    found: t.shape().to_vec(),
                });
            } else {
                accepted.push((name, t));
            }
        }
        report.missing = self
            .names()
            .into_iter()
            .filter(|n| !seen.contains(n))
            .collect();
        if strict && !report.is_clean() {
            return Err(ParamError::Mismatch {
                source_name: source.to_string(),
                report: Box::new(report),
            });
        }
        for (name, t) in accepted {
            match t {
                StoredTensor::I64(a) => self.set_int(&name, a)?,
                t => self.set(&name, t.to_float().expect("float tensor"))?,
            }
            report.loaded += 1;
        }
        Ok(report)
    }
}
