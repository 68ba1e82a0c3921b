//! Tests of [`super`]: the masks each input pattern feeds the two CCE calls, against the
//! official `init_mask` (`ff-raft/FF_RAFT_Core/ff_raft.py`, FlowFormer's `transformer.py`).

use ndarray::{s, Array4};

use super::*;
use crate::autograd::Tape;
use crate::data::keypoints::patterns::ellipse_kernel;

const H: usize = 32;
const W: usize = 40;

fn images() -> (Array4<f32>, Array4<f32>, Array4<f32>) {
    let img = |k: usize| {
        Array4::from_shape_fn((1, 3, H, W), |(_, c, y, x)| {
            ((c * 53 + y * 11 + x * 7 + k * 29 + (x * y) % 13) % 256) as f32
        })
    };
    let mut mask = Array4::zeros((1, 1, H, W));
    for &(y, x) in &[(4, 5), (20, 30), (27, 9)] {
        mask[[0, 0, y, x]] = 255.0;
    }
    (img(0), img(1), mask)
}

fn model(name: &str, modal: &str) -> FlowModel {
    let mut c = Config::default();
    c.model.name = name.into();
    c.model.small = name == "focusraft";
    c.train.mask_modal = modal.into();
    c.train.mask_dilate = 7;
    FlowModel::from_config(&c).unwrap()
}

/// The official `context` mask of frame 1, built directly from its definition:
/// `(conv2d(mask1 / 255, ellipse, padding=d // 2) > 0) * image1`, i.e. image 1 wherever a
/// point lies inside the (symmetric) ellipse around the pixel.
fn official_context_mask1(img1: &Array4<f32>, mask: &Array4<f32>, d: usize) -> Array4<f32> {
    let k = ellipse_kernel(d);
    let r = (d / 2) as isize;
    Array4::from_shape_fn((1, 3, H, W), |(_, c, y, x)| {
        let hit = k.indexed_iter().any(|((i, j), &v)| {
            let (yy, xx) = (y as isize + i as isize - r, x as isize + j as isize - r);
            v > 0.0
                && (0..H as isize).contains(&yy)
                && (0..W as isize).contains(&xx)
                && mask[[0, 0, yy as usize, xx as usize]] > 0.0
        });
        if hit {
            img1[[0, c, y, x]]
        } else {
            0.0
        }
    })
}

#[test]
fn frame2_reference_is_image2_for_context_and_frame() {
    let (i1, i2, m) = images();
    for name in ["focusraft", "focusflowformer-lite"] {
        for modal in ["context", "frame"] {
            let input = model(name, modal).input(&i1, &i2, Some(&m), 3).unwrap();
            assert_eq!(
                input.mask2.as_ref(),
                Some(&i2.clone().into_dyn()),
                "{name} {modal}"
            );
            let want1 = if modal == "frame" {
                i1.clone()
            } else {
                official_context_mask1(&i1, &m, 7)
            };
            assert_eq!(
                input.mask1.as_ref(),
                Some(&want1.into_dyn()),
                "{name} {modal}"
            );
        }
        // the point patterns keep the all-255 reference
        let input = model(name, "point").input(&i1, &i2, Some(&m), 3).unwrap();
        let r = input.mask2.unwrap();
        assert_eq!(r.shape(), [1, 3, H, W]);
        assert!(r.iter().all(|&v| v == 255.0));
    }
    // plain nets take no mask at all
    let input = model("raft", "context")
        .input(&i1, &i2, Some(&m), 3)
        .unwrap();
    assert!(input.mask1.is_none() && input.mask2.is_none());
}

/// `predict` with `context` / `frame` equals the net called with the official inputs built by
/// hand, and differs from the old all-255 reference (so the reference reaches the CFE).
#[test]
fn predict_with_context_and_frame_equals_official_inputs() {
    let (i1, i2, m) = images();
    let tape = Tape::no_grad();
    for name in ["focusraft", "focusflowformer-lite"] {
        for modal in ["context", "frame"] {
            let fm = model(name, modal);
            let ctx = fm.store.ctx(&tape, false);
            let got = fm.predict(&ctx, &i1, &i2, Some(&m), 2).unwrap();
            let got = got.flows.last().unwrap().value().clone();
            let mask1 = match modal {
                "frame" => i1.clone(),
                _ => official_context_mask1(&i1, &m, 7),
            };
            let run = |mask2: Option<Array4<f32>>| {
                let input = RaftInput {
                    image1: i1.clone().into_dyn(),
                    image2: i2.clone().into_dyn(),
                    mask1: Some(mask1.clone().into_dyn()),
                    mask2: mask2.map(|a| a.into_dyn()),
                    iters: 2,
                    flow_init: None,
                };
                let out = match &fm.net {
                    Net::Raft(r) => r.forward_final(&ctx, &input).unwrap().predictions,
                    Net::FlowFormer(f) => f.forward(&ctx, &input).unwrap().predictions,
                    Net::Pwc(_) => unreachable!("not tested here"),
                };
                out.last().unwrap().value().clone()
            };
            assert_eq!(got, run(Some(i2.clone())), "{name} {modal}");
            let all_255 = run(None);
            let diff = (&got - &all_255)
                .mapv(f32::abs)
                .fold(0.0f32, |a, &b| a.max(b));
            assert!(
                diff > 1e-6,
                "{name} {modal}: the reference made no difference"
            );
        }
    }
}

#[test]
fn mask2_of_wrong_shape_is_an_error() {
    let (i1, i2, m) = images();
    let fm = model("focusraft", "frame");
    let mut input = fm.input(&i1, &i2, Some(&m), 2).unwrap();
    input.mask2 = Some(i2.slice(s![.., .., ..16, ..]).to_owned().into_dyn());
    let tape = Tape::no_grad();
    let ctx = fm.store.ctx(&tape, false);
    let Net::Raft(r) = &fm.net else {
        panic!("focusraft is a RAFT")
    };
    let e = r.forward_final(&ctx, &input).err().unwrap().to_string();
    assert!(e.contains("mask2"), "{e}");
}

/// Parameters of the official layers, as PyTorch counts them.
fn conv(cin: usize, cout: usize, k: usize) -> usize {
    cin * cout * k * k + cout
}

/// RAFT's `ResidualBlock(cin, cout, norm, stride)`: two 3x3 convs, a 1x1 downsample when
/// `stride != 1`, and `norm1..3` with `2 C` parameters each for BatchNorm (none for instance).
fn residual(cin: usize, cout: usize, stride: usize, batch_norm: bool) -> usize {
    let norms = if stride == 1 { 2 } else { 3 };
    let down = if stride == 1 { 0 } else { conv(cin, cout, 1) };
    conv(cin, cout, 3) + conv(cout, cout, 3) + down + usize::from(batch_norm) * norms * 2 * cout
}

/// `BasicEncoder`'s conv1, norm1, layer1..3, conv2 (the official `_make_layer`: two blocks per
/// layer at 64, 96, 128 channels) for `cin` input channels; also the size of the `mask_*` CFE.
fn basic_encoder(cin: usize, out: usize, batch_norm: bool) -> usize {
    let mut n = conv(cin, 64, 7) + usize::from(batch_norm) * 128;
    let mut c = 64;
    for (dim, stride) in [(64, 1), (96, 2), (128, 2)] {
        n += residual(c, dim, stride, batch_norm) + residual(dim, dim, 1, batch_norm);
        c = dim;
    }
    n + conv(128, out, 1)
}

/// The official `FusionUnit`s of a `BasicParallelFusionLayer` with `concat` fusion
/// (`Concat(c) = Conv2d(2c, c, 1)`; fusion1..4 bidirectional, fusion5 one-way).
fn concat_fusion(out: usize) -> usize {
    let cat = |c: usize| conv(2 * c, c, 1);
    2 * (cat(64) + cat(64) + cat(96) + cat(128)) + cat(out)
}

/// The official prompt-tuning ablation (`config/ablation/train/ffraft_prompt_tune.yaml`:
/// FocusRAFT, FUSE_CNET, `concat`, 3-channel `context` masks). After `freeze_self` what trains
/// is both CFEs (`mask_conv1`, `mask_norm1`, `mask_layer1..3`, `mask_conv2`), both encoders'
/// fusion units, the flow head and the upsampling-mask head (`update.py`: only `encoder` and
/// `gru` are frozen).
#[test]
fn prompt_tuning_trains_what_the_official_freeze_self_leaves() {
    let mut c = Config::default();
    c.model.name = "focusraft".into();
    c.model.fusion_type = "concat".into();
    c.model.freeze_module = true;
    c.train.mask_modal = "context".into();
    let fm = FlowModel::from_config(&c).unwrap();
    let all = fm.store.num_trainable();
    let frozen = fm.freeze_for_prompt_tuning().unwrap();
    assert!(frozen > 0);
    let fnet_cfe = basic_encoder(3, 256, false) + concat_fusion(256);
    let cnet_cfe = basic_encoder(3, 256, true) + concat_fusion(256);
    let flow_head = conv(128, 256, 3) + conv(256, 2, 3);
    let mask_head = conv(128, 256, 3) + conv(256, 64 * 9, 1);
    let official = fnet_cfe + cnet_cfe + flow_head + mask_head;
    assert_eq!(official, 3_413_954);
    assert_eq!(fm.store.num_trainable(), official);
    // and what it freezes is the host: both FFEs, the motion encoder and the GRU
    let motion = conv(4 * 81, 256, 1) + conv(256, 192, 3) + conv(2, 128, 7) + conv(128, 64, 3);
    let motion = motion + conv(256, 126, 3);
    let gru = 6 * ((128 + 256) * 128 * 5 + 128);
    let host = basic_encoder(3, 256, false) + basic_encoder(3, 256, true) + motion + gru;
    assert_eq!(all - official, host);
    for (name, frozen) in [
        ("fnet.layer2.0.conv1.weight", true),
        ("cnet.norm1.weight", true),
        ("update_block.gru.convq2.bias", true),
        ("update_block.encoder.convc1.weight", true),
        ("update_block.flow_head.conv2.weight", false),
        ("update_block.mask.2.weight", false),
        ("cnet.mask_norm1.weight", false),
        ("fnet.mask_conv1.weight", false),
    ] {
        assert!(fm.store.names().iter().any(|n| n == name), "{name}");
        assert_eq!(fm.store.is_frozen(name), frozen, "{name}");
    }
}

#[test]
fn prompt_tuning_elsewhere_is_an_error_or_the_same_rule() {
    // RAFT-small: the official SmallUpdateBlock has no freeze_self; the same rule applies
    let fm = model("focusraft", "point");
    fm.freeze_for_prompt_tuning().unwrap();
    assert!(fm.store.is_frozen("update_block.gru.convz.weight"));
    assert!(!fm.store.is_frozen("update_block.flow_head.conv1.weight"));
    for name in ["raft", "focuspwc", "focusflowformer-lite"] {
        let e = model(name, "point").freeze_for_prompt_tuning().unwrap_err();
        assert!(e.to_string().contains("FREEZE_MODULE"), "{name}: {e}");
    }
}

#[test]
fn model_encoder_twins_only_for_flowformer() {
    let mut c = Config::default();
    c.model.encoder = "twins".into();
    let e = FlowModel::from_config(&c).err().expect("twins on RAFT");
    assert!(e.to_string().contains("MODEL.ENCODER"), "{e}");
    c.model.encoder = "resnet".into();
    c.model.name = "flowformer-lite".into();
    let e = FlowModel::from_config(&c).err().expect("unknown encoder");
    assert!(e.to_string().contains("unknown encoder"), "{e}");
    c.model.encoder = "twins".into();
    let m = FlowModel::from_config(&c).unwrap();
    assert!(m
        .store
        .names()
        .iter()
        .any(|n| n == "context_encoder.svt.pos_block.0.proj.0.weight"));
}
