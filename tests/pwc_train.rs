//! The trainer's PWC branch: a `pwcnet` FlowModel predicts the five multi-scale flows plus a
//! full-resolution flow in pixels, and the multi-scale loss backpropagates to every module.

use focusflow::autograd::Tape;
use focusflow::losses::FlowTarget;
use focusflow::train::config::Config;
use focusflow::train::model::FlowModel;
use focusflow::train::trainer::pwc_training_loss;
use ndarray::{Array4, ArrayD, IxDyn};

#[test]
fn pwc_training_step_reaches_every_module() {
    let mut config = Config::default();
    config.model.name = "pwcnet".into();
    config.train.loss_type = "EPELoss".into();
    let model = FlowModel::from_config(&config).expect("pwcnet builds");
    assert!(!model.uses_mask());
    let img = |k: usize| {
        Array4::from_shape_fn((1, 3, 64, 64), |(_, c, y, x)| {
            ((x * 7 + y * 3 + c * 11 + k) % 256) as f32
        })
    };
    let tape = Tape::new();
    let ctx = model.store.ctx(&tape, true);
    let pred = model
        .predict(&ctx, &img(0), &img(5), None, 1)
        .expect("forward");
    assert_eq!(pred.flows.len(), 1);
    assert_eq!(pred.flows[0].shape(), &[1, 2, 64, 64]);
    let sizes: Vec<usize> = pred.multiscale.iter().map(|f| f.shape()[3]).collect();
    assert_eq!(sizes, [16, 8, 4, 2, 1]);
    let target = FlowTarget::new(
        ArrayD::from_elem(IxDyn(&[1, 2, 64, 64]), 3.0f32),
        ArrayD::from_elem(IxDyn(&[1, 64, 64]), 1.0f32),
    )
    .expect("target shapes");
    let loss = pwc_training_loss(&config, &pred.multiscale, &target, None).expect("loss");
    assert!(loss.value().sum().is_finite() && loss.value().sum() > 0.0);
    let grads = ctx.into_gradients(loss.backward());
    for name in [
        "netExtractor.netOne.0.weight",
        "netSix.netOne.0.weight",
        "netTwo.netUpfeat.weight",
        "netRefiner.netMain.12.bias",
    ] {
        let g = grads
            .get(name)
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert!(
            g.iter().all(|v| v.is_finite()) && g.iter().any(|v| *v != 0.0),
            "{name}"
        );
    }
}
