//! `focusflow infer`: the final upsampled flow of RAFT / RAFT-small / FocusRAFT on one pair.
//!
//! Weights: safetensors or PyTorch `.pth`, with official (princeton-vl / FocusFlow) or
//! torchvision names, detected automatically. Images whose sides are not multiples of 8 are
//! padded by edge replication, centred (RAFT's `InputPadder`, "sintel" mode), and the flow is
//! cropped back. The mask (`--mask1`, FocusRAFT only) is the key-point mask of frame 1 with
//! the input pattern already applied, read as its first channel (0..255).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use ndarray::{s, Array3, ArrayD, Axis, IxDyn};

use crate::autograd::params::ParamStore;
use crate::autograd::Tape;
use crate::data::io::flo::write_flo;
use crate::data::io::image::{read_rgb, write_png_rgb};
use crate::nets::cce::FusionType;
use crate::nets::flowformer::{self, FlowFormer, FlowFormerConfig};
use crate::nets::pwcnet::{estimate, PwcConfig, PwcNet};
use crate::nets::raft::weights::load_weights;
use crate::nets::raft::{Raft, RaftConfig, RaftInput};
use crate::viz::flow_color::flow_to_color;

/// Arguments of `focusflow infer`.
#[derive(Args, Debug)]
pub struct InferArgs {
    /// raft, raft-small, focusraft, pwcnet, focuspwc, flowformer, flowformer-lite or
    /// focusflowformer-lite.
    #[arg(long)]
    pub model: String,
    /// FocusRAFT fusion type: 1x1conv, 1x1conv-unidirection, concat, SA, CA.
    #[arg(long, default_value = "1x1conv")]
    pub fusion: String,
    /// FocusRAFT with a CCE feature net only.
    #[arg(long)]
    pub fnet_only: bool,
    /// Weights: .safetensors or .pth (official or torchvision names).
    #[arg(long)]
    pub weights: PathBuf,
    #[arg(long)]
    pub img1: PathBuf,
    #[arg(long)]
    pub img2: PathBuf,
    /// Key-point mask of frame 1 (FocusRAFT).
    #[arg(long)]
    pub mask1: Option<PathBuf>,
    #[arg(long, default_value_t = 12)]
    pub iters: usize,
    /// Use the memory-light on-the-fly correlation.
    #[arg(long)]
    pub alternate_corr: bool,
    /// PWC-Net / FocusPWC: `sniklaus` (BGR / 255, flow x 20) or `official` (RGB 0..255,
    /// pixels); default: the model's own (pwcnet: sniklaus, focuspwc: official).
    #[arg(long)]
    pub pwc_convention: Option<String>,
    /// PWC-Net / FocusPWC feature warp: `exact` (x + flow, NVlabs) or `focusflow`
    /// (x + flow W / (W - 1), the official FocusPWC code); default: the model's own
    /// (pwcnet: exact, focuspwc: focusflow).
    #[arg(long)]
    pub pwc_warp: Option<String>,
    /// Output .flo file.
    #[arg(long)]
    pub out: PathBuf,
    /// Optional colour-coded PNG of the flow.
    #[arg(long)]
    pub viz: Option<PathBuf>,
}

/// `[H, W, C]` u8 -> `[1, C, H + ph, W + pw]` f32, edge-replicated by `(top, bottom, left, right)`.
fn to_nchw(img: &Array3<u8>, channels: usize, pad: (usize, usize, usize, usize)) -> ArrayD<f32> {
    let (h, w, _) = img.dim();
    let (t, b, l, r) = pad;
    ArrayD::from_shape_fn(IxDyn(&[1, channels, h + t + b, w + l + r]), |ix| {
        let y = (ix[2] as isize - t as isize).clamp(0, h as isize - 1) as usize;
        let x = (ix[3] as isize - l as isize).clamp(0, w as isize - 1) as usize;
        img[[y, x, ix[1]]] as f32
    })
}

/// The network being run.
enum Net {
    Raft(Box<Raft>),
    FlowFormer(Box<FlowFormer>),
}

/// Runs the model and writes the flow.
pub fn run(args: &InferArgs) -> anyhow::Result<()> {
    let fusion: FusionType = args.fusion.parse().map_err(anyhow::Error::msg)?;
    match args.model.as_str() {
        "pwcnet" => return run_pwc(args, None),
        "focuspwc" => return run_pwc(args, Some(fusion)),
        _ => {}
    }
    let store = ParamStore::<f32>::new(0);
    let net = if FlowFormerConfig::is_flowformer(&args.model) {
        let cfg = FlowFormerConfig::by_name(&args.model, fusion).map_err(anyhow::Error::msg)?;
        Net::FlowFormer(Box::new(FlowFormer::new(&store.root(), cfg)))
    } else {
        let mut cfg = RaftConfig::by_name(&args.model, fusion, !args.fnet_only)
            .map_err(anyhow::Error::msg)?;
        cfg.alternate_corr = args.alternate_corr;
        Net::Raft(Box::new(Raft::new(&store.root(), cfg)))
    };
    report_load(
        args,
        match &net {
            Net::Raft(r) => load_weights(&store, r.config(), &args.weights),
            Net::FlowFormer(_) => flowformer::load_weights(&store, &args.weights),
        },
    )?;

    let (im1, im2) = read_pair(args)?;
    let (h, w, _) = im1.dim();
    let (ph, pw) = ((8 - h % 8) % 8, (8 - w % 8) % 8);
    let pad = (ph / 2, ph - ph / 2, pw / 2, pw - pw / 2);
    let mask1 = match &args.mask1 {
        Some(p) => {
            let m = read_mask(p, h, w)?;
            Some(to_nchw(&m, 1, pad))
        }
        None => None,
    };
    let input = RaftInput {
        image1: to_nchw(&im1, 3, pad),
        image2: to_nchw(&im2, 3, pad),
        mask1,
        mask2: None,
        iters: args.iters,
        flow_init: None,
    };
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let predictions = match &net {
        Net::Raft(r) => r.forward_final(&ctx, &input)?.predictions,
        Net::FlowFormer(f) => f.forward(&ctx, &input)?.predictions,
    };
    let flow = predictions.last().expect("iters >= 1").value();
    // [1, 2, H', W'] -> crop -> [H, W, 2]
    let flow = flow
        .index_axis(Axis(0), 0)
        .slice(s![.., pad.0..pad.0 + h, pad.2..pad.2 + w])
        .permuted_axes([1, 2, 0])
        .to_owned();
    write_flo(&args.out, &flow.view())?;
    if let Some(v) = &args.viz {
        write_png_rgb(v, &flow_to_color(&flow.view(), None, None).view())?;
    }
    Ok(())
}

/// Reads the key-point mask `p` and checks it has the images' size `h x w`.
fn read_mask(p: &std::path::Path, h: usize, w: usize) -> anyhow::Result<Array3<u8>> {
    let m = read_rgb(p)?;
    if m.dim().0 != h || m.dim().1 != w {
        anyhow::bail!(
            "{}: mask is {}x{}, images are {w}x{h}",
            p.display(),
            m.dim().1,
            m.dim().0
        );
    }
    Ok(m)
}

/// Names the file on a load error; prints what was loaded otherwise.
fn report_load<R: std::fmt::Display, E>(
    args: &InferArgs,
    loaded: Result<R, E>,
) -> anyhow::Result<()>
where
    Result<R, E>: Context<R, E>,
{
    let report = loaded.with_context(|| {
        format!(
            "loading {} weights from {}",
            args.model,
            args.weights.display()
        )
    })?;
    eprintln!("{}: {report}", args.weights.display());
    Ok(())
}

/// PWC-Net / FocusPWC-Net: [`estimate`] in the net's input convention and warp (sniklaus
/// and exact for `pwcnet`, the official FocusFlow ones for `focuspwc`). Checkpoint names as
/// [`crate::nets::pwcnet::weights`]. FocusPWC's masks follow the official `point` pattern:
/// frame 1's mask (first channel, 0..255) repeated to 3 channels, an all-255 mask for
/// frame 2.
fn run_pwc(args: &InferArgs, fusion: Option<FusionType>) -> anyhow::Result<()> {
    let store = ParamStore::<f32>::new(0);
    let convention = args.pwc_convention.as_deref().map(str::parse).transpose();
    let warp = args.pwc_warp.as_deref().map(str::parse).transpose();
    let net = PwcNet::new(
        &store.root(),
        fusion
            .map_or(PwcConfig::pwcnet(), PwcConfig::focuspwc)
            .with_convention(convention.map_err(anyhow::Error::msg)?)
            .with_warp(warp.map_err(anyhow::Error::msg)?),
    );
    report_load(
        args,
        crate::nets::pwcnet::weights::load_weights(&store, &args.weights, true),
    )?;
    let (im1, im2) = read_pair(args)?;
    let (h, w, _) = im1.dim();
    let masks = match (fusion, &args.mask1) {
        (None, _) => None,
        (Some(_), None) => anyhow::bail!("focuspwc needs --mask1 (the key-point mask of frame 1)"),
        (Some(_), Some(p)) => {
            let m = read_mask(p, h, w)?;
            let m1 = to_nchw(&m, 1, (0, 0, 0, 0));
            let m1 = ndarray::concatenate(Axis(1), &[m1.view(), m1.view(), m1.view()])?;
            let m2 = ArrayD::from_elem(m1.raw_dim(), 255.0f32);
            Some((m1, m2))
        }
    };
    let i1 = to_nchw(&im1, 3, (0, 0, 0, 0));
    let i2 = to_nchw(&im2, 3, (0, 0, 0, 0));
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let flow = estimate(&net, &ctx, &i1, &i2, masks.as_ref().map(|(a, b)| (a, b)))?;
    let flow = flow
        .index_axis_move(Axis(0), 0)
        .into_dimensionality::<ndarray::Ix3>()?
        .permuted_axes([1, 2, 0])
        .to_owned();
    write_flo(&args.out, &flow.view())?;
    if let Some(v) = &args.viz {
        write_png_rgb(v, &flow_to_color(&flow.view(), None, None).view())?;
    }
    Ok(())
}

/// Reads `--img1` and `--img2`, which must have one size.
fn read_pair(args: &InferArgs) -> anyhow::Result<(Array3<u8>, Array3<u8>)> {
    let im1 = read_rgb(&args.img1)?;
    let im2 = read_rgb(&args.img2)?;
    if im1.dim() != im2.dim() {
        anyhow::bail!(
            "{} is {:?} but {} is {:?} (H, W, C): the pair must have one size",
            args.img1.display(),
            im1.dim(),
            args.img2.display(),
            im2.dim()
        );
    }
    Ok((im1, im2))
}
