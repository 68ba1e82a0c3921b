//! `MODEL.FUSION_INIT = zero`: a FocusRAFT whose FFE, context FFE and updater are loaded from a
//! RAFT computes exactly that RAFT's flow, for every fusion type, whatever the mask; with the
//! official Kaiming start it does not.

use focusflow::autograd::Tape;
use focusflow::train::config::Config;
use focusflow::train::model::FlowModel;
use ndarray::Array4;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model(name: &str, fusion: &str, init: &str) -> FlowModel {
    let mut config = Config::default();
    // RAFT-small's weights fit the FFE of the narrow FocusRAFT (what the tiny runs fine-tune),
    // not the official FocusRAFT-small's full-width encoders
    config.model.name = match name {
        "focusraft" => "focusraft-small-narrow",
        n => n,
    }
    .into();
    config.model.small = true;
    config.model.fusion_type = fusion.into();
    config.model.fusion_init = init.into();
    config.global.seed = 11;
    FlowModel::from_config(&config).expect("builds")
}

fn flow(m: &FlowModel, img1: &Array4<f32>, img2: &Array4<f32>, mask: &Array4<f32>) -> Vec<f32> {
    let tape = Tape::new();
    let ctx = m.store.ctx(&tape, false);
    let pred = m.predict(&ctx, img1, img2, Some(mask), 3).expect("runs");
    pred.flows
        .last()
        .expect("a flow")
        .value()
        .iter()
        .copied()
        .collect()
}

#[test]
fn zero_fusion_init_reproduces_the_loaded_raft() {
    let dir = tempfile::tempdir().expect("tempdir");
    let raft = model("raft", "1x1conv", "kaiming");
    let weights = dir.path().join("raft.safetensors");
    raft.store.save_safetensors(&weights).expect("saves");

    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (h, w) = (40, 56);
    let img = |rng: &mut ChaCha8Rng| {
        Array4::from_shape_fn((1, 3, h, w), |_| rng.gen_range(0.0..255.0f32))
    };
    let (img1, img2) = (img(&mut rng), img(&mut rng));
    // a point mask with a few key points
    let mut mask = Array4::<f32>::zeros((1, 1, h, w));
    for _ in 0..12 {
        mask[[0, 0, rng.gen_range(0..h), rng.gen_range(0..w)]] = 255.0;
    }
    let want = flow(&raft, &img1, &img2, &mask);

    for fusion in ["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"] {
        let focus = model("focusraft", fusion, "zero");
        focus
            .load(&weights, false)
            .expect("loads RAFT into the FFE");
        let got = flow(&focus, &img1, &img2, &mask);
        assert_eq!(
            got, want,
            "{fusion}: zero-initialized FocusRAFT differs from RAFT"
        );

        let official = model("focusraft", fusion, "kaiming");
        official.load(&weights, false).expect("loads");
        let differs = flow(&official, &img1, &img2, &mask);
        let gap = differs
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            gap > 1e-3,
            "{fusion}: Kaiming fusion left the flow unchanged ({gap})"
        );
    }
}
