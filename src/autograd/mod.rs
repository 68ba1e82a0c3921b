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
