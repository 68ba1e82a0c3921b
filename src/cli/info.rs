//! `focusflow info`: the architecture summary and parameter count of a model.

use clap::Args;

use crate::autograd::params::ParamStore;
use crate::nets::cce::FusionType;
use crate::nets::flowformer::{EncoderKind, FlowFormer, FlowFormerConfig};
use crate::nets::pwcnet::{PwcConfig, PwcNet};
use crate::nets::raft::{Raft, RaftConfig};

/// Arguments of `focusflow info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// raft, raft-small, focusraft, focusraft-small (the official FocusRAFT-small),
    /// focusraft-small-narrow, pwcnet, focuspwc, flowformer, flowformer-lite or
    /// focusflowformer-lite.
    #[arg(long)]
    pub model: String,
    /// FocusRAFT fusion type: 1x1conv, 1x1conv-unidirection, concat, SA, CA.
    #[arg(long, default_value = "1x1conv")]
    pub fusion: String,
    /// FocusRAFT with a CCE feature net only (plain context net).
    #[arg(long)]
    pub fnet_only: bool,
    /// FlowFormer / FocusFlowFormer encoders: basic or twins (the official configs').
    #[arg(long, default_value = "basic")]
    pub encoder: String,
}

/// Builds the model (randomly initialised) and prints its summary and `params: N`.
pub fn run(args: &InfoArgs) -> anyhow::Result<()> {
    let fusion: FusionType = args.fusion.parse().map_err(anyhow::Error::msg)?;
    anyhow::ensure!(
        args.encoder == "basic" || FlowFormerConfig::is_flowformer(&args.model),
        "--encoder {}: only FlowFormer and FocusFlowFormer have other encoders than basic",
        args.encoder
    );
    if FlowFormerConfig::is_flowformer(&args.model) {
        let encoder: EncoderKind = args.encoder.parse().map_err(anyhow::Error::msg)?;
        let cfg = FlowFormerConfig::by_name(&args.model, fusion)
            .and_then(|c| c.with_encoder(encoder))
            .map_err(anyhow::Error::msg)?;
        let store = ParamStore::<f32>::new(0);
        FlowFormer::new(&store.root(), cfg.clone());
        println!("model: {} (encoder {encoder})", args.model);
        print!("{}", cfg.summary());
        print_parts(
            &store,
            &["context_encoder", "memory_encoder", "memory_decoder"],
        );
        return Ok(());
    }
    if let Some(focus) = match args.model.as_str() {
        "pwcnet" => Some(None),
        "focuspwc" => Some(Some(fusion)),
        _ => None,
    } {
        let store = ParamStore::<f32>::new(0);
        PwcNet::new(
            &store.root(),
            focus.map_or(PwcConfig::pwcnet(), PwcConfig::focuspwc),
        );
        println!("model: {}", args.model);
        if let Some(f) = focus {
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
        print_parts(&store, &parts);
        return Ok(());
    }
    let cfg =
        RaftConfig::by_name(&args.model, fusion, !args.fnet_only).map_err(anyhow::Error::msg)?;
    let store = ParamStore::<f32>::new(0);
    Raft::new(&store.root(), cfg.clone());
    println!("model: {}", args.model);
    print!("{}", cfg.summary());
    print_parts(&store, &["fnet", "cnet", "update_block"]);
    Ok(())
}

/// Prints the parameter count of every top-level module in `parts`, then the total.
fn print_parts(store: &ParamStore<f32>, parts: &[&str]) {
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
}
