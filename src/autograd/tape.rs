//! The tape: a plain list of recorded ops, replayed once in reverse by [`Var::backward`].
//!
//! A [`Var`] is a value (an `ndarray` array, shared by `Rc`) plus, when it takes part in a
//! gradient computation, the id of its node on a [`Tape`]. Ops run eagerly; when any input is
//! tracked, the op pushes one node holding its backward closure (which captures exactly what
//! the backward needs). `backward` walks the nodes from the loss down to 0, calls each closure
//! once (`FnOnce`: the captured buffers are freed right after) and accumulates gradients.
//!
//! Inference needs no tape at all: [`Var::constant`] values never record anything, and a tape
//! in no-grad mode ([`Tape::no_grad`]) hands out untracked leaves, so a forward pass keeps no
//! intermediate buffers alive.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

use ndarray::{ArrayD, IxDyn};

use super::Float;

/// Gradient of a node's output -> gradients of its inputs (`None` for inputs that need none).
/// The second argument says which inputs need a gradient, so an op can skip work.
pub type BackwardFn<F> = Box<dyn FnOnce(&ArrayD<F>, &[bool]) -> Vec<Option<ArrayD<F>>>>;

enum Node<F: Float> {
    /// A leaf that asked for a gradient (a parameter or an input under test).
    Leaf,
    /// An op: its name (for messages), its inputs' node ids, and its backward.
    Op {
        name: &'static str,
        inputs: Vec<Option<usize>>,
        backward: Option<BackwardFn<F>>,
    },
}

struct TapeInner<F: Float> {
    nodes: Vec<Node<F>>,
    recording: bool,
}

/// A recording of one forward pass. Cheap to clone (a shared handle).
pub struct Tape<F: Float> {
    inner: Rc<RefCell<TapeInner<F>>>,
}

impl<F: Float> Clone for Tape<F> {
    fn clone(&self) -> Self {
        Tape {
            inner: Rc::clone(&self.inner),
        }
    }
}

impl<F: Float> Default for Tape<F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<F: Float> Tape<F> {
    /// A tape that records every op on tracked values.
    pub fn new() -> Self {
        Tape {
            inner: Rc::new(RefCell::new(TapeInner {
                nodes: Vec::new(),
                recording: true,
            })),
        }
    }

    /// A tape that records nothing: its leaves are plain constants (inference mode).
    pub fn no_grad() -> Self {
        let tape = Self::new();
        tape.inner.borrow_mut().recording = false;
        tape
    }

    /// Whether this tape records ops.
    pub fn is_recording(&self) -> bool {
        self.inner.borrow().recording
    }

    /// Number of recorded nodes (leaves and ops).
    pub fn len(&self) -> usize {
        self.inner.borrow().nodes.len()
    }

    /// True when nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A leaf whose gradient `backward` will return (untracked if the tape does not record).
    pub fn leaf(&self, value: ArrayD<F>) -> Var<F> {
        self.leaf_rc(Rc::new(value))
    }

    /// As [`Tape::leaf`], sharing an existing buffer (parameters are stored as `Rc`).
    pub fn leaf_rc(&self, value: Rc<ArrayD<F>>) -> Var<F> {
        if !self.is_recording() {
            return Var { value, node: None };
        }
        let mut inner = self.inner.borrow_mut();
        inner.nodes.push(Node::Leaf);
        let id = inner.nodes.len() - 1;
        Var {
            value,
            node: Some((self.clone(), id)),
        }
    }
}

/// A value in a computation: an array and, if tracked, its place on a tape.
#[derive(Clone)]
pub struct Var<F: Float> {
    value: Rc<ArrayD<F>>,
    node: Option<(Tape<F>, usize)>,
}

impl<F: Float> std::fmt::Debug for Var<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Var")
            .field("shape", &self.shape())
            .field("node", &self.node.as_ref().map(|(_, id)| *id))
            .finish()
    }
}

impl<F: Float> Var<F> {
    /// An untracked value: no gradient flows into it.
    pub fn constant(value: ArrayD<F>) -> Self {
        Var {
            value: Rc::new(value),
            node: None,
        }
    }

    /// The value.
    pub fn value(&self) -> &ArrayD<F> {
        &self.value
    }

    /// The value as a shared buffer (for backward closures that need it later).
    pub fn value_rc(&self) -> Rc<ArrayD<F>> {
        Rc::clone(&self.value)
    }

    /// The shape (NCHW for images).
    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }

    /// Number of dimensions.
    pub fn ndim(&self) -> usize {
        self.value.ndim()
    }

    /// Whether a gradient flows through this value.
    pub fn is_tracked(&self) -> bool {
        self.node.is_some()
    }

    /// The same value cut off from the tape (PyTorch's `detach`).
    pub fn detach(&self) -> Self {
        Var {
            value: Rc::clone(&self.value),
            node: None,
        }
    }

    /// The tape this value is recorded on, if any.
    pub fn tape(&self) -> Option<&Tape<F>> {
        self.node.as_ref().map(|(t, _)| t)
    }

    /// Records the result of an op. `backward` receives the gradient of `value` and returns one
    /// entry per input (same order as `inputs`). When no input is tracked the result is a
    /// constant and `backward` is dropped unused.
    pub fn from_op(
        name: &'static str,
        value: ArrayD<F>,
        inputs: &[&Var<F>],
        backward: impl FnOnce(&ArrayD<F>, &[bool]) -> Vec<Option<ArrayD<F>>> + 'static,
    ) -> Var<F> {
        Self::from_op_shared(name, Rc::new(value), inputs, backward)
    }

    /// As [`Var::from_op`], for an output buffer the backward closure also keeps.
    pub fn from_op_shared(
        name: &'static str,
        value: Rc<ArrayD<F>>,
        inputs: &[&Var<F>],
        backward: impl FnOnce(&ArrayD<F>, &[bool]) -> Vec<Option<ArrayD<F>>> + 'static,
    ) -> Var<F> {
        super::profile::forward_done(name);
        let tape = inputs.iter().find_map(|v| v.tape()).cloned();
        let Some(tape) = tape else {
            return Var { value, node: None };
        };
        let ids: Vec<Option<usize>> = inputs
            .iter()
            .map(|v| {
                v.node.as_ref().map(|(t, id)| {
                    assert!(
                        Rc::ptr_eq(&t.inner, &tape.inner),
                        "{name}: inputs are recorded on different tapes"
                    );
                    *id
                })
            })
            .collect();
        let mut inner = tape.inner.borrow_mut();
        inner.nodes.push(Node::Op {
            name,
            inputs: ids,
            backward: Some(Box::new(backward)),
        });
        let id = inner.nodes.len() - 1;
        drop(inner);
        Var {
            value,
            node: Some((tape, id)),
        }
    }

    /// Backpropagates from this scalar (any shape with one element): d(self)/d(leaf) for every
    /// tracked leaf that contributed.
    pub fn backward(&self) -> Gradients<F> {
        assert_eq!(
            self.value.len(),
            1,
            "backward: the loss must have one element, got shape {:?}",
            self.shape()
        );
        self.backward_with(ArrayD::from_elem(self.value.raw_dim(), F::one()))
    }

    /// Backpropagates a given output gradient (the vector in a vector-Jacobian product).
    /// Consumes the recorded ops up to this node: a tape is walked once.
    pub fn backward_with(&self, seed: ArrayD<F>) -> Gradients<F> {
        assert_eq!(
            seed.shape(),
            self.shape(),
            "backward_with: seed shape {:?} does not match value shape {:?}",
            seed.shape(),
            self.shape()
        );
        let Some((tape, root)) = &self.node else {
            return Gradients::default();
        };
        let mut inner = tape.inner.borrow_mut();
        let mut grads: Vec<Option<ArrayD<F>>> = (0..=*root).map(|_| None).collect();
        grads[*root] = Some(seed);
        let mut leaves = HashMap::new();
        for id in (0..=*root).rev() {
            let Some(grad) = grads[id].take() else {
                continue;
            };
            match &mut inner.nodes[id] {
                Node::Leaf => {
                    leaves.insert(id, grad);
                }
                Node::Op {
                    name,
                    inputs,
                    backward,
                } => {
                    let backward = backward.take().unwrap_or_else(|| {
                        panic!("backward: op `{name}` (node {id}) was already backpropagated")
                    });
                    let needs: Vec<bool> = inputs.iter().map(Option::is_some).collect();
                    let input_grads = super::profile::backward(name, || backward(&grad, &needs));
                    assert_eq!(input_grads.len(), inputs.len(), "{name}: backward arity");
                    for (input, g) in inputs.iter().zip(input_grads) {
                        if let (Some(input), Some(g)) = (input, g) {
                            accumulate(&mut grads[*input], g);
                        }
                    }
                }
            }
        }
        Gradients { by_node: leaves }
    }
}

fn accumulate<F: Float>(slot: &mut Option<ArrayD<F>>, g: ArrayD<F>) {
    match slot {
        Some(acc) => {
            assert_eq!(acc.shape(), g.shape(), "gradient shape mismatch");
            super::tensor::add_assign(acc, &g);
        }
        None => *slot = Some(g),
    }
}

/// The gradients of the tracked leaves, looked up by their [`Var`].
pub struct Gradients<F: Float> {
    by_node: HashMap<usize, ArrayD<F>>,
}

impl<F: Float> Default for Gradients<F> {
    fn default() -> Self {
        Gradients {
            by_node: HashMap::new(),
        }
    }
}

impl<F: Float> Gradients<F> {
    /// The gradient of `leaf`, or `None` if the loss does not depend on it.
    pub fn get(&self, leaf: &Var<F>) -> Option<&ArrayD<F>> {
        leaf.node.as_ref().and_then(|(_, id)| self.by_node.get(id))
    }

    /// Takes the gradient of `leaf` out (no copy).
    pub fn remove(&mut self, leaf: &Var<F>) -> Option<ArrayD<F>> {
        leaf.node
            .as_ref()
            .and_then(|(_, id)| self.by_node.remove(id))
    }

    /// The gradient of `leaf`, zeros if the loss does not depend on it.
    pub fn get_or_zeros(&self, leaf: &Var<F>) -> ArrayD<F> {
        self.get(leaf)
            .cloned()
            .unwrap_or_else(|| ArrayD::zeros(IxDyn(leaf.shape())))
    }
}
