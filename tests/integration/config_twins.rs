//! The TOML twins of the official YAMLs (`configs/official/`, see `configs/README.md`) hold the
//! official values. The official values are `tests/fixtures/official_configs.json`, written by
//! `scripts/official_configs_json.py` from the official repository at the commit it records.
//! Every official key is either compared with the twin as the crate loads it, or listed below
//! with the reason it has no key here; an official key in neither place fails the test.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use focusflow::nets::flowformer::FlowFormerConfig;
use focusflow::train::config::Config;
use serde_json::{json, Value};

/// What an official key the crate lacks must hold.
enum Rule {
    /// Any value: the key has no effect on CPU or in this crate.
    Any,
    /// This value (JSON), the only one the crate reproduces.
    Only(&'static str),
    /// The value built into the crate's FlowFormer (`FlowFormerConfig::official()`).
    FlowFormer(fn(&FlowFormerConfig) -> Value),
}

/// Official keys with no key in the crate, and why.
const ABSENT: &[(&str, Rule, &str)] = &[
    (
        "GLOBAL.MIXED_PRECISION",
        Rule::Only("false"),
        "CUDA autocast; the CPU computes in f32",
    ),
    ("GLOBAL.CUDNN_ENABLED", Rule::Any, "CUDA only"),
    (
        "GLOBAL.ALLOW_TF32",
        Rule::Any,
        "CUDA only (TF32 matmuls); the CPU computes in f32",
    ),
    (
        "GLOBAL.NUM_THREADS",
        Rule::Any,
        "torch's CPU threads; rayon's here (RAYON_NUM_THREADS)",
    ),
    (
        "GLOBAL.NUM_WORKERS",
        Rule::Any,
        "DataLoader processes; data loads in-process here",
    ),
    (
        "TRAIN.RESTORE_CHECKPOINT",
        Rule::Only("null"),
        "resuming is `train --resume` here",
    ),
    (
        "TRAIN.SEPARATE_LR",
        Rule::Only("false"),
        "one learning rate for every parameter",
    ),
    (
        "MODEL.FUSION_CHANNEL",
        Rule::Any,
        "read only by the attention / conv fusions and ABANDON_FNET",
    ),
    (
        "MODEL.ABANDON_FNET",
        Rule::Only("false"),
        "RAFT always keeps its feature encoder here",
    ),
    (
        "TRAINER.scheduler",
        Rule::Only("\"OneCycleLR\""),
        "the only scheduler here",
    ),
    (
        "TRAINER.optimizer",
        Rule::Only("\"adamw\""),
        "the only optimizer here",
    ),
    (
        "MODEL.critical_params",
        Rule::Any,
        "names the official run folder only",
    ),
    (
        "MODEL.pretrain",
        Rule::Only("true"),
        "timm's ImageNet Twins-SVT weights: not downloaded (MODEL.LOAD_MODULE loads a checkpoint)",
    ),
    (
        "MODEL.cost_latent_input_dim",
        Rule::FlowFormer(|c| json!(c.cost_latent_input_dim)),
        "",
    ),
    (
        "MODEL.cost_latent_token_num",
        Rule::FlowFormer(|c| json!(c.cost_latent_token_num)),
        "",
    ),
    (
        "MODEL.cost_latent_dim",
        Rule::FlowFormer(|c| json!(c.cost_latent_dim)),
        "",
    ),
    (
        "MODEL.query_latent_dim",
        Rule::FlowFormer(|c| json!(c.query_latent_dim)),
        "",
    ),
    (
        "MODEL.encoder_depth",
        Rule::FlowFormer(|c| json!(c.encoder_depth)),
        "",
    ),
    (
        "MODEL.vert_c_dim",
        Rule::FlowFormer(|c| json!(c.vert_c_dim)),
        "",
    ),
    (
        "MODEL.cost_encoder_res",
        Rule::FlowFormer(|c| json!(c.cost_encoder_res)),
        "",
    ),
    (
        "MODEL.gma",
        Rule::FlowFormer(|c| json!(if c.gma { "GMA" } else { "none" })),
        "",
    ),
    (
        "MODEL.decoder_depth",
        Rule::FlowFormer(|c| json!(c.iters)),
        "also MODEL.ITERS",
    ),
    // FlowFormer settings built into src/nets/flowformer, not checked one by one
    ("MODEL.pe", Rule::Only("\"linear\""), "built in"),
    (
        "MODEL.encoder_latent_dim",
        Rule::Only("256"),
        "built in (encoder output)",
    ),
    ("MODEL.cost_heads_num", Rule::Only("1"), "built in"),
    ("MODEL.predictor_dim", Rule::Only("128"), "built in"),
    ("MODEL.motion_feature_dim", Rule::Only("209"), "built in"),
    ("MODEL.arc_type", Rule::Only("\"transformer\""), "built in"),
    ("MODEL.context_concat", Rule::Only("false"), "built in"),
    ("MODEL.feat_cross_attn", Rule::Only("false"), "built in"),
    ("MODEL.patch_size", Rule::Only("8"), "built in"),
    ("MODEL.patch_embed", Rule::Only("\"single\""), "built in"),
    ("MODEL.no_pe", Rule::Only("false"), "built in"),
    (
        "MODEL.kernel_size",
        Rule::Only("9"),
        "built in (9x9 cost window)",
    ),
    ("MODEL.rm_res", Rule::Only("true"), "built in"),
    ("MODEL.only_global", Rule::Only("false"), "built in"),
    ("MODEL.add_flow_token", Rule::Only("true"), "built in"),
    ("MODEL.use_mlp", Rule::Only("false"), "built in"),
    ("MODEL.vertical_conv", Rule::Only("false"), "built in"),
];

/// Official keys held by other keys of the crate.
const ALIASES: &[(&str, &[&str])] = &[
    ("MODEL.ALT_CORR", &["MODEL.ALTERNATE_CORR"]),
    ("MODEL.MASK_MODAL", &["TRAIN.MASK_MODAL"]),
    ("MODEL.MASK_CHANNEL", &["TRAIN.MASK_CHANNEL"]),
    ("MODEL.MASK_DILATE", &["TRAIN.MASK_DILATE"]),
    ("MODEL.dropout", &["MODEL.DROPOUT"]),
    ("MODEL.decoder_depth", &["MODEL.ITERS"]),
    ("MODEL.cnet", &["MODEL.ENCODER"]),
    ("MODEL.fnet", &["MODEL.ENCODER"]),
    ("TRAINER.canonical_lr", &["OPTIMIZER.LR", "SCHEDULER.LR"]),
    ("TRAINER.adamw_decay", &["OPTIMIZER.WEIGHT_DECAY"]),
    ("TRAINER.epsilon", &["OPTIMIZER.EPSILON"]),
    ("TRAINER.clip", &["TRAIN.CLIP"]),
    ("TRAINER.num_steps", &["TRAIN.NUM_STEPS"]),
    ("TRAINER.anneal_strategy", &["SCHEDULER.ANNEAL_STRATEGY"]),
];

/// Official keys naming weights to start from; the crate loads one file (`MODEL.LOAD_MODULE`,
/// every tensor whose name matches): the first of these that is set.
const LOADERS: &[&str] = &[
    "MODEL.LOAD_MODULE",
    "MODEL.load_former",
    "MODEL.PRETRAIN",
    "TRAIN.PRETRAIN",
    "MODEL.pretrain_model",
];

/// Weights the official code loads that no twin can (a second file over the first; reported).
const NOT_LOADED: &[(&str, &str)] = &[(
    "ff-raft/config/ablation/multi_stage/things_chairs.yaml",
    "MODEL.PRETRAIN",
)];

/// Official keys that may be null (not read by that config); the crate keeps its default.
const NULL_OK: &[&str] = &[
    "TRAIN.LOSS_Q",       // LOSS_MODE = pretrain
    "TRAIN.LOSS_EPSILON", // LOSS_MODE = pretrain
    "TRAIN.KERNEL_SIZE",  // MASK_MODAL without a Gaussian
    "TRAIN.KERNEL_SIGMA", // MASK_MODAL without a Gaussian
    "TRAIN.MASK_DILATE",  // MASK_MODAL without a dilation
    "MODEL.FUSION_TYPE",  // checked below: only for models without fusion
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn official() -> Value {
    let path = root().join("tests/fixtures/official_configs.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `configs/official/<path>` with `.toml` for `.yaml`.
fn twin_path(official_path: &str) -> PathBuf {
    root()
        .join("configs/official")
        .join(Path::new(official_path).with_extension("toml"))
}

fn lookup<'a>(config: &'a Value, key: &str) -> Option<&'a Value> {
    let (section, name) = key.split_once('.').unwrap();
    config.get(section)?.get(name)
}

/// Equal as the crate means them: numbers within 1e-12 (relative), the rest exactly.
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(x, y)| same(x, y))
        }
        _ => a == b,
    }
}

/// The crate's `MODEL.NAME` of an official config: its folder and `MODEL.FUSION`.
fn model_name(path: &str, fusion: Option<&Value>) -> &'static str {
    let focus = fusion.and_then(Value::as_str) == Some("parallel");
    match (path.split('/').next().unwrap(), focus) {
        ("ff-raft", false) => "raft",
        ("ff-raft", true) => "focusraft",
        ("ff-pwcnet", false) => "pwcnet",
        ("ff-pwcnet", true) => "focuspwc",
        ("ff-flowformer", false) => "flowformer",
        ("ff-flowformer", true) => "focusflowformer",
        (other, _) => panic!("{path}: unknown official folder {other}"),
    }
}

/// The mismatches of one twin with its official YAML (empty: the twin is faithful).
fn check_twin(path: &str, flat: &serde_json::Map<String, Value>, commit: &str) -> Vec<String> {
    let file = twin_path(path);
    let text = std::fs::read_to_string(&file)
        .unwrap_or_else(|e| panic!("{path} has no twin at {}: {e}", file.display()));
    let mut errors = Vec::new();
    let mut lines = text.lines();
    let header = format!("# official: {path}");
    if lines.next() != Some(header.as_str()) {
        errors.push(format!("first line is not `{header}`"));
    }
    if !lines.next().is_some_and(|l| l.contains(&commit[..7])) {
        errors.push(format!(
            "second line does not name the commit {}",
            &commit[..7]
        ));
    }
    let config = Config::load(&file, &[]).unwrap_or_else(|e| panic!("{e}"));
    let crate_values = serde_json::to_value(&config).unwrap();
    let get = |key: &str| lookup(&crate_values, key).unwrap_or(&Value::Null).clone();
    let flowformer = FlowFormerConfig::official();
    let name = model_name(path, flat.get("MODEL.FUSION"));
    let loader = LOADERS
        .iter()
        .find(|k| flat.get(**k).is_some_and(|v| !v.is_null()));
    let differ = |key: &str, want: &Value, what: &str| {
        let got = get(key);
        (!same(want, &got)).then(|| format!("{what}: official {want}, twin {key} = {got}"))
    };
    errors.extend(differ("MODEL.NAME", &json!(name), "MODEL.FUSION"));
    let want_load = loader.map_or(json!(""), |k| flat[*k].clone());
    errors.extend(differ("MODEL.LOAD_MODULE", &want_load, "weights"));
    for (key, value) in flat {
        if LOADERS.contains(&key.as_str()) {
            let shadowed = !value.is_null() && loader.is_some_and(|l| l != key);
            if shadowed && !NOT_LOADED.contains(&(path, key.as_str())) {
                errors.push(format!(
                    "{key} = {value} is not loaded (LOAD_MODULE is {loader:?})"
                ));
            }
            continue;
        }
        if key == "MODEL.FUSION" {
            continue; // MODEL.NAME above
        }
        if let Some((_, rule, _)) = ABSENT.iter().find(|(k, _, _)| k == key) {
            let want = match rule {
                Rule::Any => continue,
                Rule::Only(json) => serde_json::from_str(json).unwrap(),
                Rule::FlowFormer(f) => f(&flowformer),
            };
            if !same(&want, value) {
                errors.push(format!("{key} = {value}: only {want} is reproduced here"));
            }
            if !ALIASES.iter().any(|(k, _)| k == key) {
                continue;
            }
        }
        let targets: Vec<&str> = match ALIASES.iter().find(|(k, _)| k == key) {
            Some((_, t)) => t.to_vec(),
            None if lookup(&crate_values, key).is_some() => vec![key.as_str()],
            None => {
                errors.push(format!(
                    "{key}: official key with no key here and no reason listed"
                ));
                continue;
            }
        };
        for target in targets {
            if value.is_null() {
                let fusion_ok = target != "MODEL.FUSION_TYPE" || !name.starts_with("focus");
                if !(NULL_OK.contains(&target) && fusion_ok) {
                    errors.push(format!("{key} is null in the official file"));
                }
                continue;
            }
            errors.extend(differ(target, value, key));
        }
    }
    errors
}

#[test]
fn every_official_yaml_has_a_faithful_twin() {
    let official = official();
    let commit = official["commit"].as_str().unwrap();
    assert!(commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit()));
    let configs = official["configs"].as_object().unwrap();
    assert_eq!(configs.len(), 59, "official YAMLs at {commit}");
    let mut failures = Vec::new();
    for (path, flat) in configs {
        for e in check_twin(path, flat.as_object().unwrap(), commit) {
            failures.push(format!("{}: {e}", twin_path(path).display()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_twin_has_an_official_yaml() {
    let official = official();
    let wanted: BTreeSet<PathBuf> = official["configs"]
        .as_object()
        .unwrap()
        .keys()
        .map(|p| twin_path(p))
        .collect();
    let mut found = BTreeSet::new();
    let mut stack = vec![root().join("configs/official")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                found.insert(path);
            }
        }
    }
    let extra: Vec<_> = found.difference(&wanted).collect();
    assert!(extra.is_empty(), "files with no official YAML: {extra:?}");
    assert_eq!(found, wanted);
}

/// The check fails on a drifted value, a wrong header and an unlisted official key.
#[test]
fn a_drifted_twin_fails_the_check() {
    let official = official();
    let commit = official["commit"].as_str().unwrap();
    let path = "ff-raft/config/experiment/ffraft_chairs_orb.yaml";
    let mut flat = official["configs"][path].as_object().unwrap().clone();
    assert!(check_twin(path, &flat, commit).is_empty());
    flat.insert("OPTIMIZER.WEIGHT_DECAY".into(), json!(1e-4));
    flat.insert("GLOBAL.NEW_KEY".into(), json!(1));
    flat.insert("GLOBAL.MIXED_PRECISION".into(), json!(true));
    let errors = check_twin(path, &flat, commit);
    for key in [
        "OPTIMIZER.WEIGHT_DECAY",
        "GLOBAL.NEW_KEY",
        "GLOBAL.MIXED_PRECISION",
    ] {
        assert!(errors.iter().any(|e| e.contains(key)), "{key}: {errors:?}");
    }
    assert!(!check_twin(path, &flat, "0000000").is_empty());
}
