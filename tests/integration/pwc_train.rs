//! The trainer's PWC branch: a `pwcnet` FlowModel predicts the five multi-scale flows plus a
//! full-resolution flow in pixels, and the multi-scale loss backpropagates to every module.

use focusflow::autograd::Tape;
use focusflow::losses::FlowTarget;
use focusflow::train::config::Config;
use focusflow::train::model::FlowModel;
use focusflow::train::pwc_loss::pwc_training_loss;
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
    let loss = pwc_training_loss(
        &config,
        pred.convention.expect("PWC"),
        &pred.multiscale,
        &target,
        None,
    )
    .expect("loss");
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

/// A one-step `focusflow train` of PWC-Net in the official fine-tuning mode (`LOSS_MODE = ft`,
/// `LOSS_Q`, `LOSS_EPSILON`, `LOSS_WEIGHTS` from the config) on a synthetic FlyingChairs: the
/// recorded loss is the configured loss of the freshly initialised model on the first batch
/// (the values of that loss are checked by hand in `train::pwc_loss`), and differs from the
/// `pretrain` loss of the same batch.
#[test]
fn pwc_finetune_mode_train_run_records_the_configured_loss() {
    use focusflow::data::loader::{Loader, LoaderConfig};
    use focusflow::data::synthetic::{write_chairs, SynthConfig};
    use focusflow::train::trainer::{train, TrainOptions};
    use ndarray::Axis;

    let root = std::env::temp_dir().join(format!("ff-pwc-ft-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let synth = SynthConfig {
        pairs: 4,
        height: 64,
        width: 64,
        seed: 3,
        val_fraction: 0.25,
    };
    write_chairs(&root.join("data"), &synth).unwrap();
    let text = format!(
        "[TRAIN]\nDATA_ROOT = {:?}\nNUM_STEPS = 1\nBATCH_SIZE = 1\nIMAGE_SIZE = [64, 64]\n\
         LOSS_MODE = \"ft\"\nLOSS_Q = 0.5\nLOSS_EPSILON = 0.1\nLOSS_WEIGHTS = [0.3, 0.1, 0.1, 0.05, 0.02]\n\
         [MODEL]\nNAME = \"pwcnet\"\n[CRITERION]\nVAL_DATASET = []\n",
        root.join("data")
    );
    let config = Config::parse(&text, std::path::Path::new("ft.toml"), &[]).unwrap();
    let run = root.join("run");
    let summary = train(
        &config,
        &TrainOptions {
            run: &run,
            resume: false,
            progress: false,
            max_steps_now: None,
        },
    )
    .expect("trains");
    let recorded = summary.records[0].loss;

    let data = focusflow::train::data::training_set(&config, false).unwrap();
    let loader = Loader::new(
        &data,
        LoaderConfig {
            batch_size: 1,
            seed: config.global.seed,
            shuffle: true,
            drop_last: true,
        },
    );
    let batch = loader.batch(0, 0).unwrap();
    let model = FlowModel::from_config(&config).unwrap();
    let tape = Tape::no_grad();
    let ctx = model.store.ctx(&tape, true);
    let pred = model
        .predict(&ctx, &batch.img1, &batch.img2, None, 1)
        .unwrap();
    let target = FlowTarget::new(
        batch.flow.into_dyn(),
        batch.valid.index_axis(Axis(1), 0).to_owned().into_dyn(),
    )
    .unwrap();
    let loss = |c: &Config| {
        pwc_training_loss(
            c,
            pred.convention.expect("PWC"),
            &pred.multiscale,
            &target,
            None,
        )
        .unwrap()
        .value()
        .sum() as f64
    };
    let want = loss(&config);
    assert!(
        (recorded - want).abs() <= 1e-5 * want,
        "{recorded} vs {want}"
    );
    let mut pretrain = config.clone();
    pretrain.train.loss_mode = "pretrain".into();
    assert!((loss(&pretrain) - want).abs() > 1e-3 * want);
    let _ = std::fs::remove_dir_all(&root);
}
