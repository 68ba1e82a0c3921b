//! Differentiable ops, one file per family. Each op is a method on [`Var`](super::Var) that
//! computes its value eagerly and records its backward with `Var::from_op("name", ...)`.
//! Every name recorded on the tape, here or in `nets`, must have a `gradcheck("name", ...)`
//! test (`registry.rs` scans every file under `src`).
//!
//! The conv family reads top-down: `conv` (the `conv2d` ops) and `conv_transpose` call
//! `conv_gemm` (the dispatch and the im2col GEMMs), which hands stride-1 convs to
//! `conv_implicit` and `conv_weight_grad`; below them are their shared pieces: `conv_taps`
//! (tap-major weights), `conv_input` (the kept input, read in place), `conv_tile` (blocks of
//! output rows), `im2col` (the geometry) and `layout` (flat buffers).

mod affine;
mod conv;
mod conv_gemm;
mod conv_implicit;
mod conv_input;
mod conv_kernel;
mod conv_taps;
mod conv_tile;
mod conv_transpose;
mod conv_weight_grad;
mod dropout;
mod elementwise;
mod im2col;
mod lane_sum;
mod layout;
mod linalg;
mod norm;
mod permute;
mod pool;
mod reduce;
pub mod reference;
mod sample;
mod send_ptr;
mod shape;

pub use conv::Conv2dOpts;
pub use conv_transpose::ConvTranspose2dOpts;
pub use sample::{bilinear_taps, resize_bilinear, Tap as BilinearTap};

#[cfg(test)]
mod registry;
