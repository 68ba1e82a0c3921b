//! Tests of [`super`]: official keys, unknown keys, bad values, overrides.

use super::*;

fn parse(text: &str, overrides: &[&str]) -> Result<Config, ConfigError> {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Config::parse(text, Path::new("test.toml"), &o)
}

#[test]
fn reads_official_keys() {
    let c = parse(
        "[TRAIN]\nLOSS_TYPE = \"MixLoss\"\nNUM_STEPS = 250000\nIMAGE_SIZE = [368, 496]\n\
         [MODEL]\nFUSION_TYPE = \"SA\"\nFUSE_CNET = true\n[OPTIMIZER]\nLR = 0.0004\n",
        &[],
    )
    .unwrap();
    assert_eq!(c.train.loss_type, "MixLoss");
    assert_eq!(c.train.num_steps, 250000);
    assert_eq!(c.train.image_size, [368, 496]);
    assert_eq!(c.model.fusion_type, "SA");
    assert_eq!(c.optimizer.lr, 4e-4);
}

#[test]
fn unknown_keys_name_the_key_and_file() {
    let e = parse("[TRAIN]\nNUM_STEP = 5\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("test.toml") && e.contains("NUM_STEP"), "{e}");
}

#[test]
fn bad_values_are_rejected() {
    let e = parse("[TRAIN]\nLOSS_TYPE = \"L2\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("TRAIN.LOSS_TYPE"), "{e}");
    let e = parse("[TRAIN]\nNUM_STEPS = \"many\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("NUM_STEPS"), "{e}");
    let e = parse("[TRAIN]\nIMAGE_SIZE = [100, 128]\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("multiples of 8"), "{e}");
}

#[test]
fn overrides_replace_values() {
    let c = parse(
        "[TRAIN]\nNUM_STEPS = 5\n",
        &[
            "TRAIN.NUM_STEPS=200",
            "MODEL.FUSION_TYPE=concat",
            "TRAIN.IMAGE_SIZE=[64, 64]",
        ],
    )
    .unwrap();
    assert_eq!(c.train.num_steps, 200);
    assert_eq!(c.model.fusion_type, "concat");
    assert_eq!(c.train.image_size, [64, 64]);
    let e = parse("", &["TRAIN.NUM_STEPS"]).unwrap_err().to_string();
    assert!(e.contains("--set"), "{e}");
    let e = parse("", &["TRAIN.NOPE=1"]).unwrap_err().to_string();
    assert!(e.contains("NOPE"), "{e}");
}

#[test]
fn pwc_loss_keys_of_the_official_yaml() {
    // ffpwc_kitti.yaml's values.
    let c = parse(
        "[TRAIN]\nSTAGE = \"kitti\"\nLOSS_MODE = \"ft\"\n\
         LOSS_WEIGHTS = [0.005, 0.01, 0.02, 0.08, 0.32]\nLOSS_Q = 0.4\nLOSS_EPSILON = 0.01\n",
        &[],
    )
    .unwrap();
    assert_eq!(c.train.loss_mode, "ft");
    assert_eq!(c.train.loss_weights, [0.005, 0.01, 0.02, 0.08, 0.32]);
    assert_eq!((c.train.loss_q, c.train.loss_epsilon), (0.4, 0.01));
    for (bad, key) in [
        ("LOSS_MODE = \"l1\"", "TRAIN.LOSS_MODE"),
        ("LOSS_WEIGHTS = [0.1, 0.2]", "TRAIN.LOSS_WEIGHTS"),
        (
            "LOSS_WEIGHTS = [0.1, 0.2, 0.3, -1.0, 0.5]",
            "TRAIN.LOSS_WEIGHTS",
        ),
        ("LOSS_Q = 0.0", "TRAIN.LOSS_Q"),
        ("LOSS_EPSILON = -0.5", "TRAIN.LOSS_EPSILON"),
    ] {
        let e = parse(&format!("[TRAIN]\n{bad}\n"), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("test.toml") && e.contains(key), "{bad}: {e}");
    }
}

#[test]
fn sparse_crop_key_is_official_by_default_and_checked() {
    use crate::data::augment::{MaskAug, SparseCrop};
    let c = parse("", &[]).unwrap();
    assert_eq!(c.augment.overrides(MaskAug::Official).sparse_crop, None);
    let c = parse("[AUGMENT]\nSPARSE_CROP = \"raft\"\n", &[]).unwrap();
    assert_eq!(
        c.augment.overrides(MaskAug::Official).sparse_crop,
        Some(SparseCrop::Raft)
    );
    let e = parse("", &["AUGMENT.SPARSE_CROP=\"margin\""])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("AUGMENT.SPARSE_CROP") && e.contains("margin"),
        "{e}"
    );
}
