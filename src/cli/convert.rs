//! `focusflow convert IN.pth OUT.safetensors`: a PyTorch checkpoint's state_dict (nested
//! checkpoints and DataParallel's `module.` prefix handled, see
//! [`crate::autograd::pth`]) written as safetensors, dtypes kept (f32, f64, i64; f16 / bf16
//! widened to f32).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::autograd::params::{write_safetensors, StoredTensor};
use crate::autograd::pth::read_pth_tensors_with;

/// Arguments of `focusflow convert`.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The PyTorch checkpoint to read (`torch.save`, zip or legacy format).
    pub input: PathBuf,
    /// The safetensors file to write.
    pub output: PathBuf,
    /// Read past objects of classes outside the tensor-rebuilding allow-list (kept as inert
    /// placeholders, never constructed) instead of refusing the file.
    #[arg(long)]
    pub lenient: bool,
}

/// Converts the checkpoint and prints how many tensors and values were written.
pub fn run(args: &ConvertArgs) -> anyhow::Result<()> {
    let tensors = read_pth_tensors_with(&args.input, args.lenient)?;
    let values: usize = tensors
        .values()
        .map(|t| t.shape().iter().product::<usize>())
        .sum();
    let meta = BTreeMap::from([(
        "converted_from".to_string(),
        args.input.display().to_string(),
    )]);
    write_safetensors(&args.output, &tensors, &meta)
        .with_context(|| format!("writing {}", args.output.display()))?;
    let ints = tensors
        .values()
        .filter(|t| matches!(t, StoredTensor::I64(_)))
        .count();
    println!(
        "{}: {} tensors ({} integer), {} values -> {}",
        args.input.display(),
        tensors.len(),
        ints,
        values,
        args.output.display()
    );
    Ok(())
}
