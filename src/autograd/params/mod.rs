//! Named parameters, buffers and their files: the Rust side of a PyTorch `state_dict`.
//!
//! - [`ParamStore`], every tensor of a network under its dotted PyTorch name
//!   (`fnet.layer1.0.conv1.weight`): trainable parameters (which can be frozen), float buffers
//!   (BatchNorm `running_mean` / `running_var`) and integer buffers (`num_batches_tracked`).
//! - [`VarBuilder`], the prefix builder network code registers its tensors with, so names
//!   follow the module tree by construction (`vb.pp("fnet").pp("conv1").param("weight", ..)`).
//! - [`Ctx`], what a forward pass sees: one tape leaf per parameter, buffer reads and writes,
//!   and the gradients of the parameters it used, by name.
//! - safetensors load / save with a [`LoadReport`] (missing, unexpected, mismatched tensors).
//!
//! The store uses interior mutability, so `&ParamStore` is all a network or an optimizer needs.

mod builder;
mod ctx;
mod safetensors_io;
mod store;

pub use crate::autograd::stored::StoredTensor;
pub use builder::VarBuilder;
pub use ctx::Ctx;
pub use safetensors_io::{read_safetensors, write_safetensors, SafetensorsFile};
pub use store::ParamStore;

use std::fmt;
use std::path::PathBuf;

/// What loading a state_dict into a [`ParamStore`] found, by tensor name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Names in the store that the source does not have (left at their current value).
    pub missing: Vec<String>,
    /// Names in the source, as the source spells them, that the store does not have (ignored).
    pub unexpected: Vec<String>,
    /// Names present on both sides with different shapes (left at their current value).
    pub shape_mismatch: Vec<ShapeMismatch>,
    /// Names present on both sides where one is a float and the other an integer tensor.
    pub dtype_mismatch: Vec<String>,
    /// Number of tensors copied into the store.
    pub loaded: usize,
}

/// One tensor whose shape differs between the store and the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeMismatch {
    pub name: String,
    pub expected: Vec<usize>,
    pub found: Vec<usize>,
}

impl LoadReport {
    /// True when every tensor matched: what strict loading requires.
    pub fn is_clean(&self) -> bool {
        self.missing.is_empty()
            && self.unexpected.is_empty()
            && self.shape_mismatch.is_empty()
            && self.dtype_mismatch.is_empty()
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} tensors loaded", self.loaded)?;
        if !self.missing.is_empty() {
            write!(f, "; missing: {}", self.missing.join(", "))?;
        }
        if !self.unexpected.is_empty() {
            write!(f, "; unexpected: {}", self.unexpected.join(", "))?;
        }
        for m in &self.shape_mismatch {
            write!(
                f,
                "; shape mismatch for {}: expected {:?}, found {:?}",
                m.name, m.expected, m.found
            )?;
        }
        if !self.dtype_mismatch.is_empty() {
            write!(
                f,
                "; float/integer mismatch: {}",
                self.dtype_mismatch.join(", ")
            )?;
        }
        Ok(())
    }
}

/// Errors of the parameter store and its files. Each names the file or the tensor. A cause
/// is said in the message, so no variant also returns it as a `source` (which would print it
/// twice in an error chain).
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a valid safetensors file: {error}")]
    Safetensors {
        path: PathBuf,
        error: safetensors::SafeTensorError,
    },
    #[error("{path}: tensor `{name}` has unsupported dtype {dtype}")]
    UnsupportedDtype {
        path: PathBuf,
        name: String,
        dtype: String,
    },
    #[error("{source_name}: state_dict does not match the model (strict): {report}")]
    Mismatch {
        source_name: String,
        report: Box<LoadReport>,
    },
    #[error("{path}: {message}")]
    BadState { path: PathBuf, message: String },
    #[error("no tensor named `{0}`")]
    UnknownName(String),
    #[error("`{name}`: expected shape {expected:?}, got {found:?}")]
    Shape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error(transparent)]
    Pth(#[from] crate::autograd::pth::PthError),
}

#[cfg(test)]
mod tests;
