//! Loading published PWC-Net / FocusPWC-Net weights under one name normalisation, used by
//! `infer`, `train` (`LOAD_MODULE`) and `eval` alike.
//!
//! - sniklaus/pytorch-pwc's `network-default.pytorch`: a bare state_dict in the legacy
//!   torch.save format whose names predate the reference's renaming (`moduleExtractor.
//!   moduleOne.0.weight`, ...); `run.py` loads it with `strKey.replace('module', 'net')`.
//! - the official FocusFlow `ff-pwcnet/train.py`: `FF_PWCNET.state_dict()` (already `net*`
//!   names, plus `netExtractor.mask_net*` and `fusion*`), trained under DDP so every name may
//!   carry a `module.` prefix, and its `.pth.tar` checkpoints nest the state_dict under
//!   `model` next to the optimizer and scheduler (the `.pth` reader unwraps that).
//! - our own safetensors checkpoints, whose names are already ours.

use std::path::Path;

use crate::autograd::params::{LoadReport, ParamError, ParamStore};
use crate::autograd::Float;

/// A checkpoint's tensor name as ours: a DataParallel / DDP `module.` prefix dropped, then
/// the reference's `module` -> `net` (every occurrence, as `str.replace`).
pub fn normalise_name(name: &str) -> String {
    name.strip_prefix("module.")
        .unwrap_or(name)
        .replace("module", "net")
}

/// Loads a PWC-Net / FocusPWC-Net checkpoint (`.safetensors`, else a torch.save file of
/// either format) with [`normalise_name`]. `strict` demands every tensor with its shape (a
/// model's own weights); otherwise what matches is loaded and the report lists the rest.
pub fn load_weights<F: Float>(
    store: &ParamStore<F>,
    path: &Path,
    strict: bool,
) -> Result<LoadReport, ParamError> {
    let map = |n: &str| Some(normalise_name(n));
    if path.extension().is_some_and(|e| e == "safetensors") {
        store.load_safetensors_mapped(path, strict, map)
    } else {
        store.load_pth_mapped(path, strict, map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pwc_names_of_every_published_layout_become_ours() {
        for (file, ours) in [
            (
                "moduleExtractor.moduleOne.0.weight",
                "netExtractor.netOne.0.weight",
            ),
            ("moduleSix.moduleUpflow.bias", "netSix.netUpflow.bias"),
            (
                "moduleRefiner.moduleMain.12.weight",
                "netRefiner.netMain.12.weight",
            ),
            (
                "module.netExtractor.mask_netTwo.2.bias",
                "netExtractor.mask_netTwo.2.bias",
            ),
            (
                "module.netExtractor.fusion6.mask2img.conv.weight",
                "netExtractor.fusion6.mask2img.conv.weight",
            ),
            ("netTwo.netSix.0.weight", "netTwo.netSix.0.weight"),
        ] {
            assert_eq!(normalise_name(file), ours, "{file}");
        }
    }
}
