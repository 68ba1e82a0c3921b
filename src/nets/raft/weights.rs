//! Loading RAFT-family weights: official or torchvision names (detected), from safetensors or
//! PyTorch `.pth` files; and the store's tensors under the official names.

use std::collections::BTreeMap;
use std::path::Path;

use super::torchvision_names::{is_torchvision, official_state_dict_names, store_name};
use super::RaftConfig;
use crate::autograd::params::{read_safetensors, LoadReport, ParamError, ParamStore, StoredTensor};
use crate::autograd::Float;

/// Loads a state_dict (official or torchvision names) into `store`. Strict: every tensor of the
/// model must be present with the right shape and no unknown tensor may remain, else the
/// error names them and the store is left unchanged.
pub fn load_state_dict<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
    tensors: BTreeMap<String, StoredTensor>,
    source: &str,
) -> Result<LoadReport, ParamError> {
    load_state_dict_with(store, cfg, tensors, source, true)
}

/// [`load_state_dict`] with PyTorch's `strict` flag: non-strict loads the tensors that match
/// (e.g. RAFT weights into a FocusRAFT) and reports the rest as missing / unexpected.
pub fn load_state_dict_with<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
    tensors: BTreeMap<String, StoredTensor>,
    source: &str,
    strict: bool,
) -> Result<LoadReport, ParamError> {
    let tv = is_torchvision(tensors.keys().map(String::as_str));
    // the official checkpoints hold each shortcut norm twice (`norm3` and `downsample.1`): keep
    // one copy when both are equal; differing copies stay and are reported as unexpected
    let duplicate = {
        let mut first: BTreeMap<String, &StoredTensor> = BTreeMap::new();
        let mut duplicate = std::collections::BTreeSet::new();
        for (n, t) in &tensors {
            let s = store_name(cfg, n, tv);
            match first.get(&s) {
                Some(&prev) if prev == t => {
                    duplicate.insert(n.clone());
                }
                Some(_) => {}
                None => {
                    first.insert(s, t);
                }
            }
        }
        duplicate
    };
    store.load_tensors(tensors, strict, source, |n| {
        (!duplicate.contains(n)).then(|| store_name(cfg, n, tv))
    })
}

/// Reads `path` (`.pth` / `.pt` / `.tar` as a PyTorch checkpoint, anything else as
/// safetensors) and loads it strictly with [`load_state_dict`].
///
/// Building a network registers its tensors in a [`ParamStore`] (randomly initialised, as
/// PyTorch's constructors); loading then overwrites them. Here the weights come from a file
/// the example writes itself: the official `raft-small.pth` or `raft-things.pth` (or their
/// torchvision counterparts) load the same way.
///
/// ```
/// use focusflow::autograd::params::ParamStore;
/// use focusflow::nets::raft::weights::{load_weights, load_weights_with};
/// use focusflow::nets::raft::{CceConfig, Raft, RaftConfig};
///
/// let dir = tempfile::tempdir().unwrap();
/// let file = dir.path().join("raft.safetensors");
///
/// // RAFT with random weights, saved.
/// let trained = ParamStore::<f32>::new(1);
/// let cfg = RaftConfig::raft();
/// let _ = Raft::new(&trained.root(), cfg.clone());
/// trained.save_safetensors(&file).unwrap();
///
/// // A fresh RAFT (another seed) loads them strictly: every tensor, nothing left over.
/// let store = ParamStore::<f32>::new(2);
/// let raft = Raft::new(&store.root(), cfg.clone());
/// let report = load_weights(&store, raft.config(), &file).unwrap();
/// assert_eq!(report.loaded, trained.names().len());
/// let name = "fnet.conv1.weight";
/// assert_eq!(store.get(name), trained.get(name));
///
/// // FocusRAFT starts from RAFT's weights (non-strict): its mask encoders and fusion layers
/// // keep their initialisation and are reported missing.
/// let focus = ParamStore::<f32>::new(3);
/// let focusraft = Raft::new(&focus.root(), RaftConfig::focusraft(CceConfig::default()));
/// let report = load_weights_with(&focus, focusraft.config(), &file, false).unwrap();
/// assert_eq!(report.loaded, trained.names().len());
/// assert!(report.unexpected.is_empty());
/// assert!(report.missing.iter().any(|n| n.starts_with("fnet.mask_")));
/// assert_eq!(focus.get(name), trained.get(name));
///
/// // A missing file is an error naming it, never a panic.
/// let err = load_weights(&store, &cfg, &dir.path().join("none.safetensors")).unwrap_err();
/// assert!(err.to_string().contains("none.safetensors"));
/// ```
pub fn load_weights<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
    path: &Path,
) -> Result<LoadReport, ParamError> {
    load_weights_with(store, cfg, path, true)
}

/// [`load_weights`] with PyTorch's `strict` flag ([`load_state_dict_with`]).
pub fn load_weights_with<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
    path: &Path,
    strict: bool,
) -> Result<LoadReport, ParamError> {
    let tensors = read_weights(path)?;
    load_state_dict_with(store, cfg, tensors, &path.display().to_string(), strict)
}

/// The tensors of `path`: a PyTorch checkpoint's state_dict (`.pth` / `.pt` / `.tar`) or a
/// safetensors file's.
pub fn read_weights(path: &Path) -> Result<BTreeMap<String, StoredTensor>, ParamError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    Ok(if ["pth", "pt", "tar"].contains(&ext) {
        crate::autograd::pth::read_pth_tensors(path)?
    } else {
        read_safetensors(path)?.tensors
    })
}

/// The store's tensors under every official state_dict name (shortcut norms twice), ready
/// for `model.load_state_dict(..., strict=True)` in the official code.
pub fn official_state_dict<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
) -> BTreeMap<String, StoredTensor> {
    let mut out = BTreeMap::new();
    for (name, t) in store.state_dict() {
        for alias in official_state_dict_names(cfg, &name) {
            out.insert(alias, t.clone());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::raft::Raft;
    use ndarray::{ArrayD, IxDyn};

    #[test]
    fn mismatched_weights_name_the_key_and_aliases_load() {
        let cfg = RaftConfig::raft();
        let src = ParamStore::<f32>::new(4);
        Raft::new(&src.root(), cfg.clone());
        // official layout: shortcut norms twice, DataParallel prefix
        let official: BTreeMap<String, StoredTensor> = official_state_dict(&src, &cfg)
            .into_iter()
            .map(|(k, v)| (format!("module.{k}"), v))
            .collect();
        assert!(official.contains_key("module.cnet.layer2.0.downsample.1.running_var"));
        let dst = ParamStore::<f32>::new(5);
        Raft::new(&dst.root(), cfg.clone());
        let report = load_state_dict(&dst, &cfg, official.clone(), "ok.pth").expect("loads");
        assert!(report.is_clean(), "{report}");
        assert_eq!(
            dst.get("cnet.layer2.0.norm3.weight"),
            src.get("cnet.layer2.0.norm3.weight")
        );

        let mut bad = official;
        bad.remove("module.update_block.gru.convz1.weight");
        bad.insert(
            "module.fnet.conv1.bias".into(),
            StoredTensor::F32(ArrayD::zeros(IxDyn(&[63]))),
        );
        let e = load_state_dict(&dst, &cfg, bad, "bad.pth")
            .expect_err("must fail")
            .to_string();
        assert!(
            e.contains("bad.pth") && e.contains("update_block.gru.convz1.weight"),
            "{e}"
        );
        assert!(e.contains("fnet.conv1.bias"), "{e}");
    }
}
