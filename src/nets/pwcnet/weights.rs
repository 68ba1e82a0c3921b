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
//! - NVlabs/PWC-Net `PyTorch/pwc_net.pth.tar` (`PWCDCNet` of `PyTorch/models/PWCNet.py`,
//!   the same network with its own names, nested under `state_dict`): renamed by
//!   [`nvlabs_name`]; its unused `deconv2` is skipped.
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

/// Level names of the pyramid and the decoders, level 1 first.
const LEVELS: [&str; 6] = ["One", "Two", "Thr", "Fou", "Fiv", "Six"];

/// An NVlabs `PWCDCNet` tensor name as ours, `Some(None)` for the unused `deconv2`, `None`
/// for a name that is not NVlabs's. Extractor `conv{l}a`, `conv{l}aa`, `conv{l}b` are the
/// `Sequential` indices 0, 2, 4 of `netExtractor.net{l}` (level 6 runs `conv6aa` (stride 2),
/// `conv6a`, `conv6b`); the decoder's `conv{l}_{k}` are `net{l}.net{k + 1}`, `predict_flow{l}`
/// `net{l}.netSix`; `deconv{l}` and `upfeat{l}` upsample level `l`'s flow and features for
/// level `l - 1`, whose decoder holds them (`net{l - 1}.netUpflow`, `.netUpfeat`); the
/// refiner's `dc_conv1` ... `dc_conv7` are `netRefiner.netMain.0` ... `.12`.
pub fn nvlabs_name(name: &str) -> Option<Option<String>> {
    let (module, param) = name.rsplit_once('.')?;
    let module = module.strip_suffix(".0").unwrap_or(module);
    let level = |d: &str| -> Option<usize> {
        let l: usize = d.parse().ok()?;
        (1..=6).contains(&l).then_some(l)
    };
    let ours = if let Some(rest) = module.strip_prefix("dc_conv") {
        let i: usize = rest.parse().ok()?;
        if !(1..=7).contains(&i) {
            return None;
        }
        format!("netRefiner.netMain.{}", 2 * (i - 1))
    } else if let Some(l) = module.strip_prefix("predict_flow").and_then(level) {
        format!("net{}.netSix.0", LEVELS[l - 1])
    } else if let Some(rest) = module
        .strip_prefix("deconv")
        .or(module.strip_prefix("upfeat"))
    {
        let l = level(rest).filter(|&l| l >= 2)?;
        if l == 2 {
            // `deconv2` exists in PWCDCNet but is never run (and `upfeat2` does not exist).
            return module.starts_with("deconv").then_some(None);
        }
        let what = if module.starts_with("deconv") {
            "Upflow"
        } else {
            "Upfeat"
        };
        format!("net{}.net{what}", LEVELS[l - 2])
    } else if let Some((l, k)) = module.strip_prefix("conv").and_then(|r| r.split_once('_')) {
        let (l, k): (usize, usize) = (level(l)?, k.parse().ok()?);
        if l < 2 || k > 4 {
            return None;
        }
        format!("net{}.net{}.0", LEVELS[l - 1], LEVELS[k])
    } else {
        let rest = module.strip_prefix("conv")?;
        let l = level(rest.get(..1)?)?;
        let index = match (rest.get(1..)?, l) {
            ("aa", 6) | ("a", 1..=5) => 0,
            ("a", 6) | ("aa", 1..=5) => 2,
            ("b", _) => 4,
            _ => return None,
        };
        format!("netExtractor.net{}.{index}", LEVELS[l - 1])
    };
    Some(Some(format!("{ours}.{param}")))
}

/// Loads a PWC-Net / FocusPWC-Net checkpoint (`.safetensors`, else a torch.save file of
/// either format) with [`nvlabs_name`], else [`normalise_name`]. `strict` demands every tensor with its shape (a
/// model's own weights); otherwise what matches is loaded and the report lists the rest.
pub fn load_weights<F: Float>(
    store: &ParamStore<F>,
    path: &Path,
    strict: bool,
) -> Result<LoadReport, ParamError> {
    let map = |n: &str| {
        let n = n.strip_prefix("module.").unwrap_or(n);
        nvlabs_name(n).unwrap_or_else(|| Some(normalise_name(n)))
    };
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
            assert_eq!(nvlabs_name(file), None, "{file}");
        }
    }

    #[test]
    fn nvlabs_pwcdcnet_names_become_ours() {
        for (file, ours) in [
            ("conv1a.0.weight", "netExtractor.netOne.0.weight"),
            ("conv1aa.0.bias", "netExtractor.netOne.2.bias"),
            ("conv5b.0.weight", "netExtractor.netFiv.4.weight"),
            ("conv6aa.0.weight", "netExtractor.netSix.0.weight"),
            ("conv6a.0.weight", "netExtractor.netSix.2.weight"),
            ("conv6b.0.bias", "netExtractor.netSix.4.bias"),
            ("conv6_0.0.weight", "netSix.netOne.0.weight"),
            ("conv2_4.0.bias", "netTwo.netFiv.0.bias"),
            ("predict_flow3.weight", "netThr.netSix.0.weight"),
            ("deconv6.weight", "netFiv.netUpflow.weight"),
            ("upfeat3.bias", "netTwo.netUpfeat.bias"),
            ("dc_conv1.0.weight", "netRefiner.netMain.0.weight"),
            ("dc_conv7.bias", "netRefiner.netMain.12.bias"),
        ] {
            assert_eq!(nvlabs_name(file), Some(Some(ours.to_string())), "{file}");
        }
        assert_eq!(nvlabs_name("deconv2.weight"), Some(None));
        for other in [
            "conv7a.0.weight",
            "conv1c.0.weight",
            "conv6_5.0.weight",
            "dc_conv8.bias",
            "conv.weight",
            "convé.weight",
        ] {
            assert_eq!(nvlabs_name(other), None, "{other}");
        }
    }
}
