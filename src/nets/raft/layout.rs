//! The three state_dict layouts plain RAFT is written in, so that PyTorch's
//! `load_state_dict(strict=True)` takes a checkpoint into the model the weights came from:
//!
//! - `focusflow`: FocusFlow_official's `FF_RAFT_FUSION` (`ff-raft/FF_RAFT_Core/ff_raft.py`),
//!   which holds the network as `self.flow_net`: every name prefixed by `flow_net.`, each
//!   residual / bottleneck block's shortcut norm under both of its names (`self.norm3` and
//!   `self.downsample = nn.Sequential(conv, self.norm3)` register one module twice, so the
//!   state_dict lists `norm3` and `downsample.1`). The only layout of FocusRAFT, FocusPWC and
//!   the FlowFormers, and plain RAFT's from scratch.
//! - `princeton-vl`: princeton-vl/RAFT's `core/raft.py` `RAFT` as its `train.py` saves it,
//!   `nn.DataParallel(RAFT(args)).state_dict()`: the same names as `flow_net.`'s minus that
//!   prefix, under DataParallel's `module.` (its `evaluate.py` and `demo.py` load the file into
//!   `nn.DataParallel(RAFT(args))`); the blocks are the same (`core/extractor.py`), so the
//!   shortcut norms are listed twice as well.
//! - `torchvision`: `torchvision.models.optical_flow.raft_large` / `raft_small`, whose names
//!   [`to_torchvision`] gives; its blocks hold the shortcut norm once, as `downsample.1`.
//!
//! [`RaftLayout::detect`] tells a file's layout by its names: torchvision's (a
//! `feature_encoder.`, `context_encoder.` or `mask_predictor.` name), FocusFlow's (a
//! `flow_net.` name), else princeton-vl's. The `.pth` reader strips DataParallel's `module.`,
//! so princeton-vl's `raft-things.pth` reads as the bare names; a focusflow checkpoint older
//! than the `flow_net.` names is princeton-vl's names too, and is taken as such.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use super::torchvision_names::{is_torchvision, strip_wrappers, to_torchvision};
use super::weights::official_state_dict;
use super::RaftConfig;
use crate::autograd::params::{ParamStore, StoredTensor};
use crate::autograd::Float;

/// A RAFT state_dict layout (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RaftLayout {
    /// `FF_RAFT_FUSION`: `flow_net.` names, shortcut norms twice.
    FocusFlow,
    /// torchvision's `raft_large` / `raft_small`.
    Torchvision,
    /// princeton-vl's `RAFT` in `nn.DataParallel`: `module.` names, shortcut norms twice.
    PrincetonVl,
}

impl RaftLayout {
    /// Every layout, by its option spelling.
    pub const ALL: [RaftLayout; 3] = [
        RaftLayout::FocusFlow,
        RaftLayout::Torchvision,
        RaftLayout::PrincetonVl,
    ];

    /// The option spelling (`focusflow`, `torchvision`, `princeton-vl`).
    pub fn name(self) -> &'static str {
        match self {
            RaftLayout::FocusFlow => "focusflow",
            RaftLayout::Torchvision => "torchvision",
            RaftLayout::PrincetonVl => "princeton-vl",
        }
    }

    /// The layout of a state_dict's names.
    pub fn detect<'a>(names: impl IntoIterator<Item = &'a str> + Clone) -> RaftLayout {
        if is_torchvision(names.clone()) {
            return RaftLayout::Torchvision;
        }
        let wrapped = |n: &str| {
            let inner = strip_wrappers(n);
            n[..n.len() - inner.len()].contains("flow_net.")
        };
        if names.into_iter().any(wrapped) {
            RaftLayout::FocusFlow
        } else {
            RaftLayout::PrincetonVl
        }
    }

    /// Whether the layout has a module for the network of `cfg`: torchvision's and
    /// princeton-vl's RAFT have no key-point branch, so they take plain RAFT only.
    pub fn fits(self, cfg: &RaftConfig) -> bool {
        self == RaftLayout::FocusFlow || cfg.cce.is_none()
    }

    /// The store's tensors under this layout's names (the same tensor under both names of a
    /// shortcut norm where the layout lists it twice).
    pub fn state_dict<F: Float>(
        self,
        store: &ParamStore<F>,
        cfg: &RaftConfig,
    ) -> BTreeMap<String, StoredTensor> {
        let prefixed = |prefix: &str| {
            official_state_dict(store, cfg)
                .into_iter()
                .map(|(k, v)| (format!("{prefix}{k}"), v))
                .collect()
        };
        match self {
            RaftLayout::FocusFlow => prefixed("flow_net."),
            RaftLayout::PrincetonVl => prefixed("module."),
            RaftLayout::Torchvision => store
                .state_dict()
                .into_iter()
                .map(|(k, v)| (to_torchvision(cfg, &k), v))
                .collect(),
        }
    }
}

impl fmt::Display for RaftLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RaftLayout {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        RaftLayout::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                let all: Vec<&str> = RaftLayout::ALL.iter().map(|l| l.name()).collect();
                format!("unknown layout `{s}` (one of {})", all.join(", "))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::raft::torchvision_names::store_name;
    use crate::nets::raft::{CceConfig, Raft};

    /// Every layout's names read back to the store's own (the loader's mapping inverts the
    /// writer's), and each is detected as itself.
    #[test]
    fn layouts_round_trip_and_are_detected() {
        for cfg in [RaftConfig::raft(), RaftConfig::raft_small()] {
            let store = ParamStore::<f32>::new(3);
            Raft::new(&store.root(), cfg.clone());
            let own = store.state_dict();
            for layout in RaftLayout::ALL {
                let written = layout.state_dict(&store, &cfg);
                let keys = written.keys().map(String::as_str);
                assert_eq!(RaftLayout::detect(keys), layout);
                let tv = layout == RaftLayout::Torchvision;
                let mut back = BTreeMap::new();
                for (k, v) in &written {
                    let prev = back.insert(store_name(&cfg, k, tv), v.clone());
                    assert!(prev.is_none_or(|p| &p == v), "{layout}: {k} differs");
                }
                assert_eq!(back, own, "{layout}");
                if tv {
                    assert_eq!(written.len(), own.len(), "torchvision: each tensor once");
                }
            }
        }
        let bare = ["fnet.conv1.weight", "module.cnet.conv1.bias"];
        assert_eq!(RaftLayout::detect(bare), RaftLayout::PrincetonVl);
        let ff = ["module.flow_net.fnet.conv1.weight"];
        assert_eq!(RaftLayout::detect(ff), RaftLayout::FocusFlow);
    }

    #[test]
    fn options_and_fit() {
        for l in RaftLayout::ALL {
            assert_eq!(l.name().parse::<RaftLayout>(), Ok(l));
        }
        let e = "pytorch".parse::<RaftLayout>().unwrap_err();
        assert!(e.contains("`pytorch`") && e.contains("princeton-vl"), "{e}");
        let focus = RaftConfig::focusraft(CceConfig::default());
        assert!(RaftLayout::FocusFlow.fits(&focus));
        assert!(!RaftLayout::Torchvision.fits(&focus));
        assert!(!RaftLayout::PrincetonVl.fits(&focus));
        assert!(RaftLayout::Torchvision.fits(&RaftConfig::raft_small()));
    }
}
