//! `focusflow infer`: the final upsampled flow of RAFT / RAFT-small / FocusRAFT on one pair
//! (`--img1 --img2 --out F.flo`), or over a sequence of frames (`--frames DIR|GLOB --out DIR`,
//! see [`super::infer_frames`]).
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

use super::infer_frames::{list_frames, run_frames, FramesRun, PairsArg};

use crate::autograd::params::ParamStore;
use crate::autograd::Tape;
use crate::data::io::flo::write_flo;
use crate::data::io::image::{read_rgb, write_png_rgb};
use crate::data::keypoints::detect::Detector;
use crate::nets::cce::FusionType;
use crate::nets::flowformer::{self, EncoderKind, FlowFormer, FlowFormerConfig};
use crate::nets::pwcnet::{estimate, PwcConfig, PwcNet};
use crate::nets::raft::weights::load_weights;
use crate::nets::raft::{Raft, RaftConfig, RaftInput};
use crate::viz::flow_color::flow_to_color;

/// Arguments of `focusflow infer`.
#[derive(Args, Debug)]
pub struct InferArgs {
    /// raft, raft-small, focusraft, focusraft-small (the official FocusRAFT-small),
    /// focusraft-small-narrow, pwcnet, focuspwc, flowformer, flowformer-lite or
    /// focusflowformer-lite.
    #[arg(long)]
    pub model: String,
    /// FocusRAFT fusion type: 1x1conv, 1x1conv-unidirection, concat, SA, CA.
    #[arg(long, default_value = "1x1conv")]
    pub fusion: String,
    /// FocusRAFT with a CCE feature net only.
    #[arg(long)]
    pub fnet_only: bool,
    /// FlowFormer / FocusFlowFormer encoders: basic or twins (the official checkpoints').
    #[arg(long, default_value = "basic")]
    pub encoder: String,
    /// Weights: .safetensors or .pth (official or torchvision names).
    #[arg(long)]
    pub weights: PathBuf,
    /// Frame 1 of the pair.
    #[arg(long, required_unless_present = "frames", conflicts_with = "frames")]
    pub img1: Option<PathBuf>,
    /// Frame 2 of the pair.
    #[arg(long, required_unless_present = "frames", conflicts_with = "frames")]
    pub img2: Option<PathBuf>,
    /// Key-point mask of frame 1 (FocusRAFT).
    #[arg(long, conflicts_with = "frames")]
    pub mask1: Option<PathBuf>,
    /// A sequence: a folder of frames (png, ppm, pgm, jpg), or a pattern such as
    /// `seq/frame_*.png` (`*` and `?` in the file name); sorted by name.
    #[arg(long)]
    pub frames: Option<String>,
    /// With --frames: flow between consecutive frames, or from the first frame to each other.
    #[arg(long, value_enum, default_value = "consecutive", requires = "frames")]
    pub pairs: PairsArg,
    /// With --frames: key-point mask of every frame with this detector, written beside the
    /// flows (`<stem>_<type>.png`) and given to a FocusFlow model as frame 1's mask.
    #[arg(long, value_enum, requires = "frames")]
    pub detector: Option<Detector>,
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
    /// Output .flo file; with --frames, the output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Optional colour-coded PNG of the flow (one pair; --frames always writes them).
    #[arg(long, conflicts_with = "frames")]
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
    /// PWC-Net, or FocusPWC-Net when `focus`.
    Pwc {
        net: Box<PwcNet>,
        focus: bool,
    },
}

/// A loaded network, run on one pair at a time.
pub struct Engine {
    store: ParamStore<f32>,
    net: Net,
    iters: usize,
    /// A FocusFlow model: needs frame 1's key-point mask.
    pub needs_mask: bool,
}

impl Engine {
    /// Builds the network `args.model` and loads `args.weights` (printing what was loaded).
    pub fn load(args: &InferArgs) -> anyhow::Result<Self> {
        let fusion: FusionType = args.fusion.parse().map_err(anyhow::Error::msg)?;
        let store = ParamStore::<f32>::new(0);
        let needs_mask = args.model.starts_with("focus");
        let net = match args.model.as_str() {
            "pwcnet" | "focuspwc" => {
                let focus = args.model == "focuspwc";
                let convention = args
                    .pwc_convention
                    .as_deref()
                    .map(str::parse)
                    .transpose()
                    .map_err(anyhow::Error::msg)?;
                let warp = args
                    .pwc_warp
                    .as_deref()
                    .map(str::parse)
                    .transpose()
                    .map_err(anyhow::Error::msg)?;
                let cfg = if focus {
                    PwcConfig::focuspwc(fusion)
                } else {
                    PwcConfig::pwcnet()
                };
                let net = PwcNet::new(
                    &store.root(),
                    cfg.with_convention(convention).with_warp(warp),
                );
                report_load(
                    args,
                    crate::nets::pwcnet::weights::load_weights(&store, &args.weights, true),
                )?;
                Net::Pwc {
                    net: Box::new(net),
                    focus,
                }
            }
            m if FlowFormerConfig::is_flowformer(m) => {
                let encoder: EncoderKind = args.encoder.parse().map_err(anyhow::Error::msg)?;
                let cfg = FlowFormerConfig::by_name(m, fusion)
                    .and_then(|c| c.with_encoder(encoder))
                    .map_err(anyhow::Error::msg)?;
                let net = FlowFormer::new(&store.root(), cfg);
                report_load(args, flowformer::load_weights(&store, &args.weights))?;
                Net::FlowFormer(Box::new(net))
            }
            m => {
                let mut cfg =
                    RaftConfig::by_name(m, fusion, !args.fnet_only).map_err(anyhow::Error::msg)?;
                cfg.alternate_corr = args.alternate_corr;
                let net = Raft::new(&store.root(), cfg);
                report_load(args, load_weights(&store, net.config(), &args.weights))?;
                Net::Raft(Box::new(net))
            }
        };
        Ok(Engine {
            store,
            net,
            iters: args.iters,
            needs_mask,
        })
    }

    /// The flow `[H, W, 2]` from `im1` to `im2` (`[H, W, 3]`, one size); `mask1` is frame 1's
    /// key-point mask (`[H, W, C]`, first channel used), for FocusFlow models.
    pub fn flow(
        &self,
        im1: &Array3<u8>,
        im2: &Array3<u8>,
        mask1: Option<&Array3<u8>>,
    ) -> anyhow::Result<Array3<f32>> {
        let (h, w, _) = im1.dim();
        let tape = Tape::no_grad();
        let ctx = self.store.ctx(&tape, false);
        if let Net::Pwc { net, focus } = &self.net {
            // FocusPWC's masks follow the official `point` pattern: frame 1's mask repeated to
            // 3 channels, an all-255 mask for frame 2.
            let masks = match (focus, mask1) {
                (false, _) => None,
                (true, None) => anyhow::bail!("focuspwc needs the key-point mask of frame 1"),
                (true, Some(m)) => {
                    let m1 = to_nchw(m, 1, (0, 0, 0, 0));
                    let m1 = ndarray::concatenate(Axis(1), &[m1.view(), m1.view(), m1.view()])?;
                    let m2 = ArrayD::from_elem(m1.raw_dim(), 255.0f32);
                    Some((m1, m2))
                }
            };
            let i1 = to_nchw(im1, 3, (0, 0, 0, 0));
            let i2 = to_nchw(im2, 3, (0, 0, 0, 0));
            let flow = estimate(net, &ctx, &i1, &i2, masks.as_ref().map(|(a, b)| (a, b)))?;
            return Ok(flow
                .index_axis_move(Axis(0), 0)
                .into_dimensionality::<ndarray::Ix3>()?
                .permuted_axes([1, 2, 0])
                .to_owned());
        }
        let (ph, pw) = ((8 - h % 8) % 8, (8 - w % 8) % 8);
        let pad = (ph / 2, ph - ph / 2, pw / 2, pw - pw / 2);
        let input = RaftInput {
            image1: to_nchw(im1, 3, pad),
            image2: to_nchw(im2, 3, pad),
            mask1: mask1.map(|m| to_nchw(m, 1, pad)),
            mask2: None,
            iters: self.iters,
            flow_init: None,
        };
        let predictions = match &self.net {
            Net::Raft(r) => r.forward_final(&ctx, &input)?.predictions,
            Net::FlowFormer(f) => f.forward(&ctx, &input)?.predictions,
            Net::Pwc { .. } => unreachable!("handled above"),
        };
        let flow = predictions
            .last()
            .context("the network returned no prediction")?
            .value();
        // [1, 2, H', W'] -> crop -> [H, W, 2]
        Ok(flow
            .index_axis(Axis(0), 0)
            .slice(s![.., pad.0..pad.0 + h, pad.2..pad.2 + w])
            .permuted_axes([1, 2, 0])
            .to_owned())
    }
}

/// Runs the model and writes the flow.
pub fn run(args: &InferArgs) -> anyhow::Result<()> {
    if let Some(frames) = &args.frames {
        return run_sequence(args, frames);
    }
    let (Some(img1), Some(img2)) = (&args.img1, &args.img2) else {
        anyhow::bail!("give --img1 and --img2, or --frames DIR|GLOB");
    };
    let engine = Engine::load(args)?;
    let (im1, im2) = read_pair(img1, img2)?;
    let (h, w, _) = im1.dim();
    let mask1 = args
        .mask1
        .as_ref()
        .map(|p| read_mask(p, h, w))
        .transpose()?;
    if engine.needs_mask && mask1.is_none() {
        anyhow::bail!(
            "{} needs --mask1 (the key-point mask of frame 1)",
            args.model
        );
    }
    let flow = engine.flow(&im1, &im2, mask1.as_ref())?;
    write_flo(&args.out, &flow.view())?;
    if let Some(v) = &args.viz {
        write_png_rgb(v, &flow_to_color(&flow.view(), None, None).view())?;
    }
    Ok(())
}

/// `--frames`: lists the frames (a wrong folder or pattern fails before the weights load),
/// loads the network, and runs it over the sequence.
fn run_sequence(args: &InferArgs, spec: &str) -> anyhow::Result<()> {
    let frames = list_frames(spec)?;
    let engine = Engine::load(args)?;
    if engine.needs_mask && args.detector.is_none() {
        anyhow::bail!(
            "{} needs frame 1's key-point mask; fix: add --detector orb|sift|gftt",
            args.model
        );
    }
    let run = FramesRun {
        pairs: args.pairs,
        detector: args.detector,
        needs_mask: engine.needs_mask,
        out: &args.out,
    };
    run_frames(&frames, &run, |im1, im2, mask1| {
        engine.flow(im1, im2, mask1)
    })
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

/// Names the model and the file on a load error, each once (the loaders' errors already name
/// the file they read); prints what was loaded otherwise.
fn report_load<R: std::fmt::Display, E: Into<anyhow::Error>>(
    args: &InferArgs,
    loaded: Result<R, E>,
) -> anyhow::Result<()> {
    let path = args.weights.display().to_string();
    let report = loaded.map_err(|e| {
        let cause = super::error_line(&e.into());
        if cause.contains(&path) {
            anyhow::anyhow!("loading {} weights: {cause}", args.model)
        } else {
            anyhow::anyhow!("loading {} weights from {path}: {cause}", args.model)
        }
    })?;
    eprintln!("{path}: {report}");
    Ok(())
}

/// Reads two frames, which must have one size.
pub fn read_pair(
    img1: &std::path::Path,
    img2: &std::path::Path,
) -> anyhow::Result<(Array3<u8>, Array3<u8>)> {
    let im1 = read_rgb(img1)?;
    let im2 = read_rgb(img2)?;
    if im1.dim() != im2.dim() {
        anyhow::bail!(
            "{} is {:?} but {} is {:?} (H, W, C): the pair must have one size",
            img1.display(),
            im1.dim(),
            img2.display(),
            im2.dim()
        );
    }
    Ok((im1, im2))
}
