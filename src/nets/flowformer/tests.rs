//! FlowFormer tests: state-dict names and parameter counts, loading an official-style
//! checkpoint, shapes and input errors, and overfitting one synthetic pair.

use ndarray::{Array3, ArrayD, IxDyn};

use super::*;
use crate::autograd::optim::{AdamW, AdamWConfig, Optimizer};
use crate::autograd::params::{write_safetensors, ParamStore, StoredTensor};
use crate::autograd::Tape;
use crate::data::synthetic::synth_pair;
use crate::losses::sequence::{epe_map, SequenceLoss};
use crate::losses::FlowTarget;
use crate::nets::cce::FusionType;
use crate::nets::encoders::EncoderConfig;
use crate::nets::layers::{BlockKind, NormKind};
use crate::nets::raft::update::{GruKind, UpdateConfig};

/// A FlowFormer small enough for unit tests (every module present, narrow widths).
fn tiny() -> FlowFormerConfig {
    let enc = |out| EncoderConfig {
        in_channels: 3,
        layers: [8, 8, 12, 16, out],
        block: BlockKind::Residual,
        norm: NormKind::Instance,
    };
    FlowFormerConfig {
        encoder: EncoderKind::Basic,
        feature: enc(32),
        context: enc(32),
        cost_latent_input_dim: 8,
        cost_latent_token_num: 2,
        cost_latent_dim: 16,
        query_latent_dim: 8,
        encoder_depth: 1,
        vert_c_dim: 8,
        cost_encoder_res: true,
        num_heads: 2,
        update: UpdateConfig {
            corr_planes: 81 + 8,
            motion_corr_layers: vec![32, 24],
            motion_flow_layers: [16, 8],
            motion_out: 16,
            context_dim: 16,
            hidden: 16,
            gru: GruKind::Separable,
            flow_head_hidden: 32,
            mask_hidden: Some(32),
        },
        gma: true,
        cce: None,
        iters: 4,
    }
}

fn count(store: &ParamStore<f32>, prefix: &str) -> usize {
    store
        .param_names()
        .iter()
        .filter(|n| n.starts_with(prefix))
        .map(|n| store.get(n).map_or(0, |a| a.len()))
        .sum()
}

/// Parameters of an attention layer written out from the official module definitions.
fn attention_params(d: usize, tgt: usize, proj_in: usize) -> usize {
    let lin = |i: usize, o: usize| i * o + o;
    2 * 2 * d + lin(d, d) + 2 * lin(tgt, d) + lin(proj_in, d) + 2 * lin(d, d)
}

#[test]
fn flowformer_state_dict_names_and_counts() {
    for (name, cfg) in [
        ("flowformer-lite", FlowFormerConfig::lite()),
        ("flowformer", FlowFormerConfig::official()),
    ] {
        let store = ParamStore::<f32>::new(0);
        FlowFormer::new(&store.root(), cfg.clone());
        let (e, d, k, q) = (
            cfg.cost_latent_input_dim,
            cfg.cost_latent_dim,
            cfg.cost_latent_token_num,
            cfg.query_latent_dim,
        );
        let conv = |i: usize, o: usize, kk: usize| i * o * kk * kk + o;
        let patch = conv(1, e / 4, 6)
            + conv(e / 4, e / 2, 6)
            + conv(e / 2, e, 6)
            + 2 * conv(2 * e, 2 * e, 1)
            + 2 * 2 * e;
        let (vc, cw) = (cfg.vert_c_dim, cfg.context.layers[4]);
        let lin = |i: usize, o: usize| i * o + o;
        // twins blocks: two LayerNorms, the 4x MLP, context / q / k / v / proj projections
        let block = |k_in: usize| {
            2 * 2 * d
                + lin(d, 4 * d)
                + lin(4 * d, d)
                + lin(cw, vc)
                + lin(d + vc, d)
                + lin(k_in, d)
                + 2 * lin(d, d)
        };
        let vertical = block(d + vc) + block(d) + conv(d + vc, d, 4) + conv(d, d, 4) + 2 * d;
        let cpe = patch
            + k * d
            + attention_params(d, 2 * e, d)
            + cfg.encoder_depth * (attention_params(d, d, d) + vertical);
        assert_eq!(
            count(&store, "memory_encoder.cost_perceiver_encoder."),
            cpe,
            "{name}"
        );
        let mut dec =
            conv(81, q, 1) + conv(q, q, 1) + conv(256, 256, 1) + attention_params(q, d, 2 * q);
        if cfg.gma {
            // `att`: `to_qk` (no bias) and the two unused relative position tables
            dec += 128 * 256 + 2 * (2 * 160 - 1) * 128;
            let agg = "memory_decoder.update_block.aggregator.";
            assert_eq!(count(&store, agg), 128 * 128 + 1, "{name}");
            let z = store.get("memory_decoder.update_block.gru.convz1.weight");
            assert_eq!(z.expect("convz1").shape(), [128, 128 * 4, 1, 5]);
        }
        let upd = count(&store, "memory_decoder.update_block.");
        assert_eq!(count(&store, "memory_decoder.") - upd, dec, "{name}");
        let w = store
            .get("memory_decoder.update_block.encoder.convc1.weight")
            .expect("convc1");
        assert_eq!(w.shape(), [256, 81 + q, 1, 1]);
        let c = store
            .get("memory_encoder.channel_convertor.weight")
            .unwrap();
        assert_eq!(c.shape(), [256, 256, 1, 1]);
        assert!(!store.contains("memory_encoder.channel_convertor.bias"));
        assert!(store.contains("context_encoder.layer3.1.conv2.weight"));
        assert!(store.contains("memory_encoder.feat_encoder.conv2.bias"));
        println!("{name}: {} parameters", store.num_params());
    }
    let store = ParamStore::<f32>::new(0);
    let cfg = FlowFormerConfig::by_name("focusflowformer-lite", FusionType::Conv1x1).unwrap();
    FlowFormer::new(&store.root(), cfg);
    assert!(store.contains("context_encoder.mask_conv1.weight"));
    assert!(store.contains("memory_encoder.feat_encoder.mask_conv1.weight"));
    println!("focusflowformer-lite: {} parameters", store.num_params());
}

/// A checkpoint as the official code saves it (`module.` prefixes, GMA's integer
/// `pos_emb.rel_ind` buffer) loads strictly; a missing tensor is an error naming it.
#[test]
fn flowformer_loads_official_style_checkpoint() {
    let store = ParamStore::<f32>::new(1);
    FlowFormer::new(&store.root(), tiny());
    let mut sd: std::collections::BTreeMap<String, StoredTensor> = store
        .state_dict()
        .into_iter()
        .map(|(n, t)| (format!("module.{n}"), t))
        .collect();
    let rel_ind = ArrayD::from_shape_fn(IxDyn(&[160, 160]), |i| i[1] as i64 - i[0] as i64 + 159);
    sd.insert(
        "module.memory_decoder.att.pos_emb.rel_ind".into(),
        StoredTensor::I64(rel_ind),
    );
    let dir = std::env::temp_dir().join(format!("ff_ckpt_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("official.safetensors");
    write_safetensors(&path, &sd, &Default::default()).unwrap();
    let fresh = ParamStore::<f32>::new(2);
    FlowFormer::new(&fresh.root(), tiny());
    let report = load_weights(&fresh, &path).expect("strict load");
    assert_eq!(report.loaded, store.names().len());
    let gamma = "memory_decoder.update_block.aggregator.gamma";
    assert_eq!(fresh.get(gamma), store.get(gamma));
    sd.remove(&format!("module.{gamma}"));
    write_safetensors(&path, &sd, &Default::default()).unwrap();
    let err = load_weights(&fresh, &path)
        .expect_err("gamma missing")
        .to_string();
    assert!(err.contains(gamma), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn input(n: usize, h: usize, w: usize, iters: usize) -> RaftInput<f32> {
    let img = |s: u64| {
        ArrayD::from_shape_fn(IxDyn(&[n, 3, h, w]), |ix| {
            ((ix[1] * 31 + ix[2] * 7 + ix[3] * 3 + s as usize) % 255) as f32
        })
    };
    RaftInput {
        image1: img(0),
        image2: img(5),
        mask1: None,
        mask2: None,
        iters,
        flow_init: None,
    }
}

#[test]
fn flowformer_shapes_and_input_errors() {
    let store = ParamStore::<f32>::new(1);
    let net = FlowFormer::new(&store.root(), tiny());
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let out = net.forward(&ctx, &input(2, 24, 40, 3)).unwrap();
    assert_eq!(out.predictions.len(), 3);
    assert_eq!(out.predictions[2].shape(), [2, 2, 24, 40]);
    assert_eq!(out.lowres[0].shape(), [2, 2, 3, 5]);
    assert_eq!(out.memory.shape(), [2 * 15, 2, 16]);
    assert!(out.predictions[2].value().iter().all(|v| v.is_finite()));
    assert!(matches!(
        net.forward(&ctx, &input(1, 20, 40, 2)),
        Err(RaftError::NotDivisibleBy8 { .. })
    ));
    assert!(matches!(
        net.forward(&ctx, &input(1, 16, 16, 0)),
        Err(RaftError::NoIterations)
    ));
    let mut with_mask = input(1, 16, 16, 1);
    with_mask.mask1 = Some(ArrayD::zeros(IxDyn(&[1, 1, 16, 16])));
    assert!(matches!(
        net.forward(&ctx, &with_mask),
        Err(RaftError::Mask(_))
    ));

    let fstore = ParamStore::<f32>::new(2);
    let cce = FlowFormerConfig::by_name("focusflowformer-lite", FusionType::Conv1x1).unwrap();
    let focus = FlowFormer::new(
        &fstore.root(),
        FlowFormerConfig {
            cce: cce.cce,
            ..tiny()
        },
    );
    let fctx = fstore.ctx(&tape, false);
    assert!(matches!(
        focus.forward(&fctx, &input(1, 16, 16, 1)),
        Err(RaftError::Mask(_))
    ));
    let out = focus.forward(&fctx, &with_mask).unwrap();
    assert_eq!(out.predictions[0].shape(), [1, 2, 16, 16]);
}

fn nchw(img: &Array3<u8>) -> ArrayD<f32> {
    let (h, w, c) = img.dim();
    ArrayD::from_shape_fn(IxDyn(&[1, c, h, w]), |ix| img[[ix[2], ix[3], ix[1]]] as f32)
}

/// A tiny FlowFormer-lite fits one 32x32 synthetic pair: the final prediction's mean EPE
/// falls below 0.5 px within 300 AdamW steps (the loss is RAFT's sequence loss).
#[test]
fn flowformer_lite_overfits_one_pair() {
    let (a, b, flow) = synth_pair(32, 32, 7, 0);
    let gt = ArrayD::from_shape_fn(IxDyn(&[1, 2, 32, 32]), |ix| flow[[ix[2], ix[3], ix[1]]]);
    let target = FlowTarget::new(gt.clone(), ArrayD::ones(IxDyn(&[1, 32, 32]))).unwrap();
    let inp = RaftInput {
        image1: nchw(&a),
        image2: nchw(&b),
        mask1: None,
        mask2: None,
        iters: 3,
        flow_init: None,
    };
    let store = ParamStore::<f32>::new(3);
    let net = FlowFormer::new(&store.root(), tiny());
    let mut opt = AdamW::new(AdamWConfig {
        lr: 2e-3,
        weight_decay: 0.0,
        ..AdamWConfig::default()
    });
    let epe = |p: &Var<f32>| {
        let m = epe_map(p.value(), &gt);
        m.sum() / m.len() as f32
    };
    let mut first = None;
    let mut last = f32::INFINITY;
    for step in 0..300 {
        let tape = Tape::new();
        let ctx = store.ctx(&tape, true);
        let out = net.forward(&ctx, &inp).unwrap();
        last = epe(out.predictions.last().unwrap());
        first.get_or_insert(last);
        if last < 0.5 {
            println!("EPE {last:.3} after {step} steps");
            break;
        }
        let loss = SequenceLoss::default().loss(&out.predictions, &target);
        let grads = ctx.into_gradients(loss.backward());
        opt.step(&store, &grads);
    }
    assert!(last < 0.5, "EPE {first:?} -> {last} after 300 steps");
}
