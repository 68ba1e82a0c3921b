//! Twins-SVT encoder tests: names and counts of one encoder, sizes the encoder floors, input
//! errors, and the fusion types a Twins CCE accepts. (Parity with timm and the official
//! wrappers: tests/integration/flowformer_twins_parity.rs.)

use ndarray::{ArrayD, IxDyn};

use super::twins::{TwinsConfig, TwinsSvt};
use super::*;
use crate::autograd::params::ParamStore;
use crate::autograd::Tape;
use crate::nets::cce::FusionType;
use crate::nets::encoders::StagedEncoder;

fn lite_twins() -> FlowFormerConfig {
    FlowFormerConfig::lite()
        .with_encoder(EncoderKind::Twins)
        .unwrap()
}

fn input(n: usize, h: usize, w: usize) -> RaftInput<f32> {
    let img = |s: usize| {
        ArrayD::from_shape_fn(IxDyn(&[n, 3, h, w]), |ix| {
            ((ix[1] * 31 + ix[2] * 7 + ix[3] * 3 + s) % 255) as f32
        })
    };
    RaftInput {
        image1: img(0),
        image2: img(5),
        mask1: None,
        mask2: None,
        iters: 1,
        flow_init: None,
    }
}

/// One truncated `twins_svt_large` has the official wrapper's 4,218,624 parameters (counted
/// by make_flowformer_twins_fixtures.py as `twins-encoder`) under timm's names.
#[test]
fn twins_encoder_names_and_count() {
    let store = ParamStore::<f32>::new(0);
    let svt = TwinsSvt::new(&store.root().pp("svt"), &TwinsConfig::svt_large(3));
    assert_eq!(svt.stage_channels(), [128, 256]);
    assert_eq!(store.num_params(), 4_218_624);
    for (name, shape) in [
        ("svt.patch_embeds.0.proj.weight", vec![128, 3, 4, 4]),
        ("svt.patch_embeds.1.proj.weight", vec![256, 128, 2, 2]),
        ("svt.blocks.0.0.attn.qkv.weight", vec![384, 128]),
        ("svt.blocks.0.1.attn.sr.weight", vec![128, 128, 8, 8]),
        ("svt.blocks.1.1.attn.kv.weight", vec![512, 256]),
        ("svt.blocks.1.0.mlp.fc1.weight", vec![1024, 256]),
        ("svt.pos_block.1.proj.0.weight", vec![256, 1, 3, 3]),
        ("svt.norm.weight", vec![1024]),
    ] {
        let got = store.get(name).unwrap_or_else(|| panic!("no {name}"));
        assert_eq!(got.shape(), shape.as_slice(), "{name}");
    }
    assert!(store.get("svt.blocks.0.0.attn.sr.weight").is_none());
    assert!(store.get("svt.patch_embeds.2.proj.weight").is_none());
    assert_eq!(TwinsConfig::svt_large(3).min_side(), 32);
}

/// Sizes that are not multiples of 8 are floored as timm's convolutions do; too small an
/// image (the GSA sub-sampling needs 8 tokens at 1/4) is an error, not a panic.
#[test]
fn twins_floors_sizes_and_refuses_small_images() {
    let store = ParamStore::<f32>::new(3);
    let net = FlowFormer::new(&store.root(), lite_twins());
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let out = net.forward(&ctx, &input(1, 34, 45)).unwrap();
    assert_eq!(out.context.shape(), [1, 256, 4, 5]);
    assert_eq!(out.predictions[0].shape(), [1, 2, 32, 40]);
    assert!(out.predictions[0].value().iter().all(|v| v.is_finite()));
    assert!(matches!(
        net.forward(&ctx, &input(1, 31, 64)),
        Err(RaftError::TooSmall { min: 32, .. })
    ));
}

#[test]
fn twins_cce_fusion_types() {
    for ty in [FusionType::Concat, FusionType::Sa, FusionType::Ca] {
        let e = FlowFormerConfig::by_name("focusflowformer", ty)
            .unwrap()
            .with_encoder(EncoderKind::Twins)
            .unwrap_err();
        assert!(e.contains("1x1conv-unidirection"), "{e}");
    }
    // the names a Twins focusflowformer-lite of `fusion` registers
    let names_of = |fusion| {
        let store = ParamStore::<f32>::new(0);
        let cfg = FlowFormerConfig::by_name("focusflowformer-lite", fusion)
            .unwrap()
            .with_encoder(EncoderKind::Twins)
            .unwrap();
        FlowFormer::new(&store.root(), cfg);
        store.names()
    };
    let names = names_of(FusionType::Conv1x1Unidirection);
    let has = |n: &str| names.iter().any(|x| x == n);
    assert!(has("context_encoder.fusion_blks.0.mask2img.conv.weight"));
    assert!(!has("context_encoder.fusion_blks.0.img2mask.conv.weight"));
    assert!(has("memory_encoder.feat_encoder.mask_svt.norm.bias"));
    // the official bidirectional first unit
    let names = names_of(FusionType::Conv1x1);
    let has = |n: &str| names.iter().any(|x| x == n);
    assert!(has("context_encoder.fusion_blks.0.img2mask.conv.weight"));
    assert!(!has("context_encoder.fusion_blks.1.img2mask.conv.weight"));
}

#[test]
fn encoder_kind_names() {
    assert_eq!("twins".parse::<EncoderKind>(), Ok(EncoderKind::Twins));
    assert_eq!("basic".parse::<EncoderKind>(), Ok(EncoderKind::Basic));
    assert_eq!(
        "basicencoder".parse::<EncoderKind>(),
        Ok(EncoderKind::Basic)
    );
    assert!("convnext".parse::<EncoderKind>().is_err());
    assert_eq!(EncoderKind::Twins.to_string(), "twins");
}
