//! Structure tests: exact parameter counts of the reference modules and a forward pass.

use super::*;
use crate::autograd::params::ParamStore;
use crate::autograd::Tape;
use crate::nets::cce::FusionType;

/// `sum(p.numel() for p in Network().parameters())` of sniklaus/pytorch-pwc `run.py`.
const PWC_PARAMS: usize = 9_374_274;

#[test]
fn pwc_parameter_count_and_names_match_reference() {
    let store = ParamStore::<f32>::new(0);
    PwcNet::new(&store.root(), PwcConfig::pwcnet());
    assert_eq!(store.num_params(), PWC_PARAMS);
    let names = store.names();
    assert_eq!(names.len(), 126);
    for n in [
        "netExtractor.netOne.0.weight",
        "netExtractor.netSix.4.bias",
        "netSix.netOne.0.weight",
        "netFiv.netUpfeat.weight",
        "netTwo.netSix.0.weight",
        "netRefiner.netMain.12.weight",
    ] {
        assert!(names.iter().any(|x| x == n), "missing {n}");
    }
    assert_eq!(
        store.get("netFiv.netUpfeat.weight").unwrap().shape(),
        &[529, 2, 4, 4]
    );
}

#[test]
fn pwc_forward_64x64_runs_with_five_levels() {
    let store = ParamStore::<f32>::new(1);
    let net = PwcNet::new(&store.root(), PwcConfig::pwcnet());
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let img = |seed| {
        Var::constant(
            crate::autograd::gradcheck::random_input(&[1, 3, 64, 64], seed).mapv(|v| v as f32),
        )
    };
    let out = net.forward(&ctx, &img(2), &img(3), None).unwrap();
    let sizes: Vec<usize> = out.flows.iter().map(|f| f.shape()[2]).collect();
    assert_eq!(sizes, [16, 8, 4, 2, 1]);
    assert!(out
        .flows
        .iter()
        .all(|f| f.value().iter().all(|v| v.is_finite())));
    assert!(matches!(
        net.forward(
            &ctx,
            &img(2),
            &Var::constant(ArrayD::zeros(ndarray::IxDyn(&[1, 3, 60, 64]))),
            None
        ),
        Err(PwcError::BadShape { .. })
    ));
}

/// PWC-Net + the mirrored `mask_netOne..Six` + the
/// 1x1-conv FusionUnits (bidirectional x 5, one-way at level six), counted from the official
/// `ff_pwcnet.py` / `parallel_fusion.py` module structure (paper: 11.14M).
const FOCUS_PWC_PARAMS: usize = 11_141_314;

#[test]
fn focuspwc_parameter_count_and_fusion_names() {
    let store = ParamStore::<f32>::new(0);
    PwcNet::new(&store.root(), PwcConfig::focuspwc(FusionType::Conv1x1));
    assert_eq!(store.num_params(), FOCUS_PWC_PARAMS);
    for n in [
        "netExtractor.mask_netOne.0.weight",
        "netExtractor.mask_netSix.4.bias",
        "netExtractor.fusion1.img2mask.conv.weight",
        "netExtractor.fusion6.mask2img.conv.weight",
    ] {
        assert!(store.contains(n), "missing {n}");
    }
    assert!(!store.contains("netExtractor.fusion6.img2mask.conv.weight"));
}

#[test]
fn focuspwc_forward_uses_the_mask() {
    let store = ParamStore::<f32>::new(4);
    let net = PwcNet::new(&store.root(), PwcConfig::focuspwc(FusionType::Conv1x1));
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let arr =
        |seed| crate::autograd::gradcheck::random_input(&[1, 3, 64, 64], seed).mapv(|v| v as f32);
    let (i1, i2) = (Var::constant(arr(5)), Var::constant(arr(6)));
    let full = Var::constant(ArrayD::from_elem(ndarray::IxDyn(&[1, 3, 64, 64]), 255.0f32));
    let m1 = Var::constant(arr(7).mapv(|v| if v > 0.5 { 255.0 } else { 0.0 }));
    let a = net.forward(&ctx, &i1, &i2, Some((&m1, &full))).unwrap();
    let b = net.forward(&ctx, &i1, &i2, Some((&full, &full))).unwrap();
    let diff = (a.flows[0].value() - b.flows[0].value())
        .mapv(f32::abs)
        .sum();
    assert!(diff > 0.0, "the mask must change the flow");
    assert_eq!(
        net.forward(&ctx, &i1, &i2, None).err(),
        Some(PwcError::MaskMismatch)
    );
}
