//! A small tape-based reverse-mode automatic differentiation over `ndarray`.
//!
//! - [`Var`], a value plus its place on a [`Tape`]; every op is a method on `Var` whose
//!   backward is written right beside its forward (see `ops/`).
//! - [`gradcheck`], the finite-difference checker that every op's test calls.
//!
//! Shapes are checked by every op; a mismatch panics with the op's name and both shapes.
//! Shapes inside a network are fixed by the network's code, and user input (image sizes,
//! weights) is validated where it enters the library, so such a panic is a bug in focusflow,
//! never the result of bad input.
//!
//! One training step on the tape, with its gradient checked: parameters live in a
//! [`ParamStore`](params::ParamStore) (by name, as a PyTorch state_dict); a forward pass sees
//! them through a [`Ctx`](params::Ctx), which hands each one out as a tape leaf; `backward`
//! from the loss gives every gradient, and an optimizer updates the store.
//!
//! ```
//! use focusflow::autograd::gradcheck::{gradcheck, random_input};
//! use focusflow::autograd::ops::Conv2dOpts;
//! use focusflow::autograd::optim::{Optimizer, Sgd, SgdConfig};
//! use focusflow::autograd::params::ParamStore;
//! use focusflow::autograd::{Tape, Var};
//! use focusflow::nets::layers::{Conv2d, ConvInit};
//!
//! // A 3x3 conv (2 -> 1 channels) fitting a target map with the mean squared error.
//! let store = ParamStore::<f64>::new(0);
//! let conv = Conv2d::square(&store.root().pp("conv"), 2, 1, 3, 1, ConvInit::Default);
//! let x = random_input(&[1, 2, 8, 8], 1);
//! let target = random_input(&[1, 1, 8, 8], 2);
//! let loss_on = |tape: &Tape<f64>| {
//!     let ctx = store.ctx(tape, true);
//!     let y = conv.forward(&ctx, &Var::constant(x.clone()));
//!     let loss = y.sub(&Var::constant(target.clone())).pow_scalar(2.0).mean_all();
//!     let value = loss.value().sum();
//!     (ctx, loss, value)
//! };
//!
//! let tape = Tape::new();
//! let (ctx, loss, before) = loss_on(&tape);
//! let grads = ctx.gradients(&loss.backward()); // by parameter name
//! assert_eq!(grads.len(), 2); // conv.weight and conv.bias
//!
//! // The weight's gradient against a central difference of the loss.
//! let (name, h) = ("conv.weight", 1e-5);
//! let w = store.get(name).unwrap();
//! let nudged = |d: f64| {
//!     let mut v = w.clone();
//!     v[[0, 1, 2, 0]] += d;
//!     store.set(name, v).unwrap();
//!     loss_on(&Tape::no_grad()).2
//! };
//! let numeric = (nudged(h) - nudged(-h)) / (2.0 * h);
//! store.set(name, w).unwrap();
//! assert!((grads[name][[0, 1, 2, 0]] - numeric).abs() < 1e-8);
//! // The same check over every element, as each op's own test runs it.
//! let weight = random_input(&[1, 2, 3, 3], 3);
//! gradcheck("conv2d", &[x.clone(), weight], |v| {
//!     v[0].conv2d(&v[1], None, Conv2dOpts::new().padding(1))
//! });
//!
//! // One SGD step downhill lowers the loss.
//! let mut sgd = Sgd::new(SgdConfig::new(0.1, 0.0));
//! sgd.step(&store, &grads);
//! let (_, _, after) = loss_on(&Tape::no_grad());
//! assert!(after < before, "{after} >= {before}");
//! ```

mod float;
pub mod gemm;
pub mod gradcheck;
pub mod ops;
pub(crate) mod ordered;
pub mod profile;
mod tape;
pub mod tensor;
pub mod vmath;

pub use float::Float;
pub use tape::{BackwardFn, Gradients, Tape, Var};
pub mod init;
pub mod optim;
pub mod params;
pub mod pth;
pub mod stored;
