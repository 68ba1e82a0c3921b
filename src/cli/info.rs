//! `focusflow info`: the architecture summary and parameter count of a model.

use clap::Args;

use crate::autograd::params::ParamStore;
use crate::nets::cce::FusionType;
use crate::nets::pwcnet::PwcNet;
use crate::nets::raft::{Raft, RaftConfig};

/// Arguments of `focusflow info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// raft, raft-small, focusraft, pwcnet or focuspwc.
    #[arg(long)]
    pub model: String,
    /// FocusRAFT fusion type: 1x1conv, 1x1conv-unidirection, concat, SA, CA.
    #[arg(long, default_value = "1x1conv")]
    pub fusion: String,
    /// FocusRAFT with a CCE feature net only (plain context net).
    #[arg(long)]
    pub fnet_only: bool,
}

/// Builds the model (randomly initialised) and prints its summary and `params: N`.
pub fn run(args: &InfoArgs) -> anyhow::Result<()> {
    let fusion: FusionType = args.fusion.parse().map_err(anyhow::Error::msg)?;
    if let Some(focus) = match args.model.as_str() {
        "pwcnet" => Some(None),
        "focuspwc" => Some(Some(fusion)),
        _ => None,
    } {
        return pwc_info(&args.model, focus);
    }
    let cfg =
        RaftConfig::by_name(&args.model, fusion, !args.fnet_only).map_err(anyhow::Error::msg)?;
    let store = ParamStore::<f32>::new(0);
    Raft::new(&store.root(), cfg.clone());
    println!("model: {}", args.model);
    print!("{}", cfg.summary());
    for part in ["fnet", "cnet", "update_block"] {
        let n: usize = store
            .param_names()
            .iter()
            .filter(|n| n.starts_with(&format!("{part}.")))
            .map(|n| store.get(n).map_or(0, |a| a.len()))
            .sum();
        println!("  {part}: {n}");
    }
    println!("params: {}", store.num_params());
    Ok(())
}

/// PWC-Net / FocusPWC-Net: parameters per top-level module (`netExtractor`, `netSix`, ...).
fn pwc_info(model: &str, fusion: Option<FusionType>) -> anyhow::Result<()> {
    let store = ParamStore::<f32>::new(0);
    PwcNet::new(&store.root(), fusion);
    println!("model: {model}");
    if let Some(f) = fusion {
        println!("  fusion: {f}");
    }
    let parts = [
        "netExtractor",
        "netSix",
        "netFiv",
        "netFou",
        "netThr",
        "netTwo",
        "netRefiner",
    ];
    for part in parts {
        let n: usize = store
            .param_names()
            .iter()
            .filter(|n| n.starts_with(&format!("{part}.")))
            .map(|n| store.get(n).map_or(0, |a| a.len()))
            .sum();
        println!("  {part}: {n}");
    }
    println!("params: {}", store.num_params());
    Ok(())
}
