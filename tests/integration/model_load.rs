//! `FlowModel::load` (LOAD_MODULE) and `copy_ffe_to_cfe` (LOAD_MODULE_TO_BRANCH) for RAFT:
//! a published-format `.pth` loads non-strictly through the one RAFT reader and name
//! normalisation, and branch init copies exactly the official `copy_to_branch` modules.

use std::path::PathBuf;

use focusflow::autograd::pth::read_pth;
use focusflow::train::config::Config;
use focusflow::train::model::FlowModel;

fn model(name: &str) -> FlowModel {
    let mut config = Config::default();
    config.model.name = name.into();
    config.train.mask_channel = 3;
    FlowModel::from_config(&config).expect("builds")
}

fn partial() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pth/raft_partial.pth")
}

#[test]
fn non_strict_raft_load_reads_a_dataparallel_pth() {
    // scripts/fixtures/make_raft_pth_fixture.py: four `module.`-prefixed official tensors.
    let want = read_pth(&partial()).expect("reads");
    assert_eq!(want.len(), 4);
    for name in ["raft", "focusraft"] {
        let m = model(name);
        let loaded = m.load(&partial(), false).expect("loads non-strictly");
        let mut loaded = loaded;
        loaded.sort();
        assert_eq!(loaded, want.keys().cloned().collect::<Vec<_>>(), "{name}");
        for (k, v) in &want {
            assert_eq!(m.store.get(k).as_ref(), Some(v), "{name}: {k}");
        }
    }
    // raft-small's fnet.conv1 is [32, 3, 7, 7]: the shape mismatch is an error naming it.
    let e = model("raft-small").load(&partial(), false).unwrap_err();
    assert!(format!("{e:#}").contains("fnet.conv1.weight"), "{e:#}");
}

#[test]
fn branch_init_copies_exactly_conv1_layers_and_conv2_not_norm1() {
    let m = model("focusraft");
    let norm1_before: Vec<_> = m
        .store
        .names()
        .into_iter()
        .filter(|n| n.contains(".mask_norm1."))
        .map(|n| (m.store.get(&n), n))
        .collect();
    // cnet's batch-norm `mask_norm1` (weight, bias, running statistics, num_batches_tracked)
    // must keep its initialisation.
    let names: Vec<_> = norm1_before.iter().map(|p| &p.1).collect();
    assert_eq!(names.len(), 5, "{names:?}");
    let copied = m
        .copy_ffe_to_cfe()
        .expect("same shapes with 3 mask channels");
    // Official `copy_to_branch`: mask_conv1, mask_layer1..3, mask_conv2 of fnet and cnet.
    let wanted: Vec<String> = m
        .store
        .names()
        .into_iter()
        .filter(|n| {
            ["fnet.mask_", "cnet.mask_"].iter().any(|p| {
                n.strip_prefix(p).is_some_and(|r| {
                    ["conv1.", "layer1.", "layer2.", "layer3.", "conv2."]
                        .iter()
                        .any(|mm| r.starts_with(mm))
                })
            }) && !n.ends_with("num_batches_tracked")
        })
        .collect();
    assert_eq!(copied, wanted);
    assert!(copied.contains(&"fnet.mask_conv1.weight".to_string()));
    assert!(copied.contains(&"cnet.mask_layer3.0.norm3.running_var".to_string()));
    assert!(!copied
        .iter()
        .any(|n| n.contains("norm1.") && !n.contains("layer")));
    for name in &copied {
        let src = name.replacen(".mask_", ".", 1);
        assert_eq!(m.store.get(name), m.store.get(&src), "{name}");
    }
    for (v, n) in norm1_before {
        assert_eq!(m.store.get(&n), v, "{n} must keep its initialisation");
    }
}

/// `MODEL.PWC_CONVENTION` selects the convention; a bad value is an error naming the key.
#[test]
fn pwc_convention_key_is_checked() {
    let mut config = Config::default();
    config.model.name = "pwcnet".into();
    config.model.pwc_convention = "official".into();
    assert!(FlowModel::from_config(&config).is_ok());
    config.model.pwc_convention = "bgr".into();
    let e = FlowModel::from_config(&config)
        .err()
        .expect("bad convention")
        .to_string();
    assert!(
        e.contains("MODEL.PWC_CONVENTION") && e.contains("`bgr`"),
        "{e}"
    );
}
