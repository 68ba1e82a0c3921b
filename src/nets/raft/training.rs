//! The training modes of the paper's ablation (Sec. "Ablation Study", official
//! `FF_RAFT_FUSION` / `RAFT.load_model` / `freeze_self` / `copy_to_branch`):
//!
//! - from scratch: nothing to do (the store's initialisation);
//! - fine-tune: [`load_raft_weights`] loads a RAFT checkpoint into the FFE, the context FFE and
//!   the updater, leaving the CFE and the fusion units at their initialisation;
//! - branch init (`LOAD_MODULE_TO_BRANCH`): [`copy_ffe_to_cfe`] then copies `conv1`,
//!   `layer1..3`, `conv2` of each FFE into its `mask_*` mirror (as the official
//!   `BasicParallelFusionLayer.copy_to_branch`, five `mask_X.load_state_dict(X.state_dict())`
//!   calls that leave `mask_norm1` alone);
//! - prompt-tune: [`freeze_for_prompt_tuning`]. [`PromptTune::AllRaft`] freezes every RAFT
//!   parameter (the CFE and fusion units train: 2,404,736 parameters for 1x1conv);
//!   [`PromptTune::Official`] reproduces the official `freeze_self`, which freezes the encoders'
//!   FFE, the motion encoder and the GRU but leaves the flow head and the mask head trainable
//!   (3,147,714 parameters). `MODEL.FREEZE_MODULE` uses `Official`
//!   (`train::model::FlowModel::freeze_for_prompt_tuning`).

use std::collections::BTreeMap;

use super::weights::load_state_dict_with;
use super::RaftConfig;
use crate::autograd::params::{LoadReport, ParamError, ParamStore, StoredTensor};
use crate::autograd::Float;

/// The FFE modules of a RAFT-family encoder (their `mask_*` mirrors form the CFE).
const FFE_MODULES: [&str; 6] = ["conv1", "norm1", "layer1", "layer2", "layer3", "conv2"];

/// Loads a RAFT state_dict (official or torchvision names) into a FocusRAFT store, non-strictly:
/// the report's `missing` lists what stays at its initialisation (CFE, fusion units).
pub fn load_raft_weights<F: Float>(
    store: &ParamStore<F>,
    cfg: &RaftConfig,
    tensors: BTreeMap<String, StoredTensor>,
    source: &str,
) -> Result<LoadReport, ParamError> {
    load_state_dict_with(store, cfg, tensors, source, false)
}

/// The modules `copy_to_branch` copies: every FFE module but `norm1`.
pub const BRANCH_MODULES: [&str; 5] = ["conv1", "layer1", "layer2", "layer3", "conv2"];

/// `LOAD_MODULE_TO_BRANCH` for both RAFT encoders: [`copy_modules_to_branch`] of
/// [`BRANCH_MODULES`] under `fnet.` and `cnet.` (the latter only when it has a CFE).
pub fn copy_ffe_to_cfe<F: Float>(store: &ParamStore<F>) -> Result<Vec<String>, ParamError> {
    copy_modules_to_branch(store, &["fnet.", "cnet."], &BRANCH_MODULES)
}

/// `mask_X.load_state_dict(X.state_dict())` for every module `X` of `modules` under each
/// prefix of `encoders` (`fnet.layer1.*` -> `fnet.mask_layer1.*`): parameters and float
/// buffers (BatchNorm running statistics; the integer `num_batches_tracked` is not copied).
/// Returns the names written, in store order. Fails (naming the tensor) when shapes differ,
/// as PyTorch's `load_state_dict` does, e.g. `mask_conv1` of a 1-channel mask.
pub fn copy_modules_to_branch<F: Float>(
    store: &ParamStore<F>,
    encoders: &[&str],
    modules: &[&str],
) -> Result<Vec<String>, ParamError> {
    let mut copied = Vec::new();
    for name in store.names() {
        for enc in encoders {
            let Some(rest) = name.strip_prefix(enc).and_then(|r| r.strip_prefix("mask_")) else {
                continue;
            };
            if !modules.contains(&rest.split('.').next().unwrap_or("")) {
                continue;
            }
            if let Some(v) = store.get(&format!("{enc}{rest}")) {
                store.set(&name, v)?;
                copied.push(name.clone());
            }
        }
    }
    Ok(copied)
}

/// Which parameters prompt-tuning freezes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PromptTune {
    /// Every RAFT parameter (FFEs, updater, heads): only the CFE and the fusion units train.
    AllRaft,
    /// The official `freeze_self(mode='parallel')`: the flow head and mask head stay trainable.
    Official,
}

/// Freezes the parameters of `mode`; returns how many tensors were frozen.
pub fn freeze_for_prompt_tuning<F: Float>(store: &ParamStore<F>, mode: PromptTune) -> usize {
    let mut n = 0;
    for enc in ["fnet", "cnet"] {
        for m in FFE_MODULES {
            n += store.freeze(&format!("{enc}.{m}"));
        }
    }
    let update: &[&str] = match mode {
        PromptTune::AllRaft => &["update_block"],
        PromptTune::Official => &["update_block.encoder", "update_block.gru"],
    };
    for p in update {
        n += store.freeze(p);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::raft::{CceConfig, Raft};

    fn focusraft() -> (ParamStore<f32>, RaftConfig) {
        let cfg = RaftConfig::focusraft(CceConfig::default());
        let store = ParamStore::new(3);
        Raft::new(&store.root(), cfg.clone());
        (store, cfg)
    }

    #[test]
    fn prompt_tuning_trainable_counts() {
        let (store, _) = focusraft();
        freeze_for_prompt_tuning(&store, PromptTune::AllRaft);
        assert_eq!(store.num_trainable(), 2_404_736);
        let (store, _) = focusraft();
        freeze_for_prompt_tuning(&store, PromptTune::Official);
        assert_eq!(store.num_trainable(), 3_147_714);
    }

    #[test]
    fn fine_tune_load_and_branch_copy() {
        let raft = ParamStore::<f32>::new(9);
        Raft::new(&raft.root(), RaftConfig::raft());
        let (store, cfg) = focusraft();
        let report = load_raft_weights(&store, &cfg, raft.state_dict(), "raft").expect("load");
        assert!(
            report.unexpected.is_empty() && report.shape_mismatch.is_empty(),
            "{report}"
        );
        assert!(
            report
                .missing
                .iter()
                .all(|n| n.contains(".mask_") || n.contains(".fusion")),
            "{report}"
        );
        assert_eq!(
            store.get("fnet.conv1.weight"),
            raft.get("fnet.conv1.weight")
        );
        assert_ne!(
            store.get("fnet.mask_layer2.0.conv1.weight"),
            store.get("fnet.layer2.0.conv1.weight")
        );
        let copied = copy_ffe_to_cfe(&store).expect("copy");
        assert!(!copied.is_empty());
        assert_eq!(
            store.get("fnet.mask_layer2.0.conv1.weight"),
            store.get("fnet.layer2.0.conv1.weight")
        );
        assert_eq!(
            store.get("cnet.mask_conv2.bias"),
            store.get("cnet.conv2.bias")
        );
        assert_eq!(
            store.get("cnet.mask_layer3.0.norm3.running_var"),
            raft.get("cnet.layer3.0.norm3.running_var")
        );
    }
}
