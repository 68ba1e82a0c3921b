//! Which names a run's checkpoints carry (`TRAIN.SAVE_LAYOUT`, [`RaftLayout`]): chosen in the
//! config, or (`auto`) the layout the run's weights were loaded in, so that a plain RAFT
//! started from torchvision's or princeton-vl's weights is written back as that model's
//! state_dict. The loaded layout is remembered across `--resume` by the checkpoint's own names:
//! `restore` reads them and detects the same layout again.

use std::sync::Mutex;

use anyhow::{bail, Result};

use crate::nets::raft::layout::RaftLayout;
use crate::nets::raft::RaftConfig;

/// The layout a model's checkpoints are written in.
#[derive(Debug)]
pub struct SaveLayout {
    /// `TRAIN.SAVE_LAYOUT` when not `auto`.
    chosen: Option<RaftLayout>,
    /// Whether the model is plain RAFT (the only one with other layouts than `focusflow`).
    plain_raft: bool,
    /// The layout of the last file loaded (`auto`); `None`: from scratch.
    loaded: Mutex<Option<RaftLayout>>,
}

impl SaveLayout {
    /// `TRAIN.SAVE_LAYOUT = option` for the model `name` (`raft`: its config; `None` for the
    /// other nets). A layout the model has no official module in is an error naming the option.
    pub fn new(option: &str, name: &str, raft: Option<&RaftConfig>) -> Result<SaveLayout> {
        let plain_raft = raft.is_some_and(|c| c.cce.is_none());
        let chosen = match option {
            "auto" => None,
            other => {
                let layout: RaftLayout = other
                    .parse()
                    .map_err(|e| anyhow::anyhow!("TRAIN.SAVE_LAYOUT: {e}, or auto"))?;
                if layout != RaftLayout::FocusFlow && !plain_raft {
                    bail!(
                        "TRAIN.SAVE_LAYOUT = {layout}: {layout}'s RAFT has no module for `{name}` \
                         (that layout is plain RAFT's, MODEL.NAME = raft); use auto or focusflow"
                    );
                }
                Some(layout)
            }
        };
        Ok(SaveLayout {
            chosen,
            plain_raft,
            loaded: Mutex::new(None),
        })
    }

    /// Records the layout of a file just loaded (`None`: a net without layouts). Plain RAFT
    /// only: a FocusRAFT started from RAFT weights is still written as `FF_RAFT_FUSION`.
    pub fn note_loaded(&self, layout: Option<RaftLayout>) {
        if let (true, Some(l)) = (self.plain_raft, layout) {
            *self.loaded.lock().unwrap_or_else(|p| p.into_inner()) = Some(l);
        }
    }

    /// The layout to write: the chosen one, else the loaded one, else `focusflow`.
    pub fn get(&self) -> RaftLayout {
        let loaded = *self.loaded.lock().unwrap_or_else(|p| p.into_inner());
        self.chosen.or(loaded).unwrap_or(RaftLayout::FocusFlow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::raft::CceConfig;

    #[test]
    fn chosen_loaded_and_refused() {
        let raft = RaftConfig::raft();
        let auto = SaveLayout::new("auto", "raft", Some(&raft)).expect("auto");
        assert_eq!(auto.get(), RaftLayout::FocusFlow, "from scratch");
        auto.note_loaded(Some(RaftLayout::Torchvision));
        assert_eq!(auto.get(), RaftLayout::Torchvision);

        let chosen = SaveLayout::new("princeton-vl", "raft", Some(&raft)).expect("valid");
        chosen.note_loaded(Some(RaftLayout::Torchvision));
        assert_eq!(chosen.get(), RaftLayout::PrincetonVl, "the option wins");

        let focus = RaftConfig::focusraft(CceConfig::default());
        let f = SaveLayout::new("auto", "focusraft", Some(&focus)).expect("auto");
        f.note_loaded(Some(RaftLayout::Torchvision));
        assert_eq!(
            f.get(),
            RaftLayout::FocusFlow,
            "FocusRAFT stays FF_RAFT_FUSION"
        );
        assert!(SaveLayout::new("focusflow", "focuspwc", None).is_ok());

        let e = SaveLayout::new("torchvision", "focusraft", Some(&focus)).unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("TRAIN.SAVE_LAYOUT = torchvision") && e.contains("`focusraft`"),
            "{e}"
        );
        let e = SaveLayout::new("princeton-vl", "flowformer", None).unwrap_err();
        assert!(e.to_string().contains("`flowformer`"), "{e}");
        let e = SaveLayout::new("tv", "raft", Some(&raft)).unwrap_err();
        assert!(e.to_string().contains("TRAIN.SAVE_LAYOUT"), "{e}");
    }
}
