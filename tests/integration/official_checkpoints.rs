//! Checkpoints `focusflow train` writes are the official models' state_dicts: the names,
//! shapes and dtypes of `tests/fixtures/official_state_dicts.json` (FocusFlow_official's
//! `FF_RAFT_FUSION` and `FF_PWCNET`, `scripts/fixtures/make_official_state_dict_fixtures.py`)
//! and `tests/fixtures/flowformer_twins_names.json` (FlowFormer, FocusFlowFormer), key for key,
//! so PyTorch's `load_state_dict(strict=True)` takes them as they are. Read back (as `infer`,
//! `eval` and `--resume` do) they give the official flow; older files under the store's own
//! names still load; a file of no known layout is refused whole, in one line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use focusflow::autograd::optim::{AdamW, AdamWConfig};
use focusflow::autograd::params::{read_safetensors, write_safetensors, StoredTensor};
use focusflow::autograd::Tape;
use focusflow::train::checkpoint::{self, TrainState};
use focusflow::train::config::Config;
use focusflow::train::model::{as4, FlowModel};
use ndarray::{s, ArrayD, IxDyn};

use crate::fixture::float;
use crate::focusraft_small_parity::{max_abs, replicate};
use crate::gen::{generated_for, meta};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("focusflow_ckpt_{tag}_{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `[[name, shape, dtype]]` (or `[[name, shape]]`) as a map to (shape, dtype).
pub(crate) type Listing = BTreeMap<String, (Vec<usize>, String)>;

pub(crate) fn official(file: &str, key: &str) -> Listing {
    let p = root().join("tests/fixtures").join(file);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).expect("listing")).expect("json");
    let rows = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{file}: no `{key}`"));
    rows.iter()
        .map(|r| {
            let name = r[0].as_str().expect("name").to_string();
            let shape = serde_json::from_value(r[1].clone()).expect("shape");
            // flowformer_twins_names.json has no dtypes: every tensor is float but `rel_ind`
            let dtype = r.get(2).and_then(|d| d.as_str()).map_or_else(
                || {
                    if name.ends_with("rel_ind") {
                        "int64"
                    } else {
                        "float32"
                    }
                    .to_string()
                },
                str::to_string,
            );
            (name, (shape, dtype))
        })
        .collect()
}

fn config(name: &str, small: bool, fusion: &str) -> Config {
    let mut c = Config::default();
    c.model.name = name.into();
    c.model.small = small;
    c.model.fusion_type = fusion.into();
    c
}

/// The checkpoint `focusflow train` writes for `model` (the trainer's [`checkpoint::save`]).
pub(crate) fn save(model: &FlowModel, run: &Path) -> PathBuf {
    let opt = AdamW::<f32>::new(AdamWConfig::default());
    let state = TrainState {
        step: 3,
        model: model.name.clone(),
    };
    checkpoint::save(run, model, &opt, &state)
        .expect("save")
        .join("weights.safetensors")
}

pub(crate) fn listing_of(path: &Path) -> Listing {
    read_safetensors(path)
        .expect("read")
        .tensors
        .into_iter()
        .map(|(n, t)| {
            let dtype = match t {
                StoredTensor::I64(_) => "int64",
                _ => "float32",
            };
            (n, (t.shape().to_vec(), dtype.to_string()))
        })
        .collect()
}

/// The first difference of two listings, for the assertion message.
pub(crate) fn first_difference(got: &Listing, want: &Listing) -> String {
    let extra = got.keys().find(|k| !want.contains_key(*k));
    let lacking = want.keys().find(|k| !got.contains_key(*k));
    let other = got
        .iter()
        .find(|(k, v)| want.get(*k).is_some_and(|w| w != *v));
    format!("not official: {extra:?} written, {lacking:?} missing, {other:?} differs")
}

/// RAFT, RAFT-small, FocusRAFT and FocusRAFT-small (every fusion), FocusPWC (every fusion) and
/// PWC-Net: the written file holds exactly the official state_dict's keys, shapes and dtypes,
/// and its parameter count is the official one.
#[test]
fn checkpoints_are_the_official_state_dicts() {
    let file = "official_state_dicts.json";
    let counts: BTreeMap<String, usize> = {
        let p = root().join("tests/fixtures").join(file);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).expect("listing")).expect("json");
        serde_json::from_value(v["counts"].clone()).expect("counts")
    };
    let mut cases = vec![
        ("raft".to_string(), config("raft", false, "1x1conv")),
        ("raft-small".to_string(), config("raft", true, "1x1conv")),
        ("pwcnet".to_string(), config("pwcnet", false, "1x1conv")),
    ];
    for fusion in ["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"] {
        cases.push((
            format!("focusraft-{fusion}"),
            config("focusraft", false, fusion),
        ));
        cases.push((
            format!("focusraft-small-{fusion}"),
            config("focusraft", true, fusion),
        ));
        cases.push((
            format!("focuspwc-{fusion}"),
            config("focuspwc", false, fusion),
        ));
    }
    let dir = tmp("official");
    for (key, c) in cases {
        let model = FlowModel::from_config(&c).unwrap_or_else(|e| panic!("{key}: {e:#}"));
        assert_eq!(
            model.store.num_params(),
            counts[&key],
            "{key}: parameter count"
        );
        let run = dir.join(&key);
        let got = listing_of(&save(&model, &run));
        let want = official(file, &key);
        assert!(got == want, "{key}: {}", first_difference(&got, &want));
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// FlowFormer and FocusFlowFormer (Twins encoders, the `things` configs): the written file is
/// the official state_dict, GMA's `rel_ind` index buffer included with its official values
/// (`j - i + 159`).
#[test]
fn flowformer_checkpoints_are_the_official_state_dicts() {
    let dir = tmp("flowformer");
    for (key, name) in [
        ("flowformer-twins", "flowformer"),
        ("focusflowformer-twins", "focusflowformer"),
    ] {
        let mut c = config(name, false, "1x1conv");
        c.model.encoder = "twins".into();
        let model = FlowModel::from_config(&c).unwrap_or_else(|e| panic!("{key}: {e:#}"));
        let path = save(&model, &dir.join(key));
        let got = listing_of(&path);
        let want = official("flowformer_twins_names.json", key);
        assert!(got == want, "{key}: {}", first_difference(&got, &want));
        let f = read_safetensors(&path).expect("read");
        let StoredTensor::I64(ind) = &f.tensors["memory_decoder.att.pos_emb.rel_ind"] else {
            panic!("rel_ind is not int64");
        };
        assert_eq!(
            (ind[[0, 0]], ind[[0, 159]], ind[[159, 0]], ind[[3, 5]]),
            (159, 318, 0, 161)
        );
        // read back strictly, as `eval` and `--resume` do
        let back = FlowModel::from_config(&c).expect("model");
        back.load(&path, true).expect("loads back");
        assert_eq!(back.store.state_dict(), model.store.state_dict(), "{key}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A checkpoint written from official weights (the parity fixtures' generated tensors) and
/// read back into a fresh model gives the official flow (FocusRAFT-small 1x1conv at 130x150
/// padded to 136x152, FocusRAFT 1x1conv at 128x160; 12 iterations).
#[test]
fn written_checkpoints_give_the_official_flow() {
    let dir = tmp("flow");
    for (fixture, small) in [
        ("focusraft_small_1x1conv", true),
        ("focusraft_1x1conv", false),
    ] {
        let f = read_safetensors(&root().join(format!("tests/fixtures/{fixture}.safetensors")))
            .expect("fixture");
        let c = config("focusraft", small, "1x1conv");
        let trained = FlowModel::from_config(&c).expect("model");
        // the official weights as the fixture script generated them, by their official names
        let official = dir.join(format!("{fixture}_official.safetensors"));
        let generated = generated_for(&f, &trained.store.names());
        write_safetensors(&official, &generated, &BTreeMap::new()).expect("write");
        trained.load(&official, true).expect("generated weights");
        let path = save(&trained, &dir.join(fixture));
        let model = FlowModel::from_config(&c).expect("model");
        model
            .load(&path, true)
            .expect("strict load of the written file");
        let pad: [usize; 4] = if small { meta(&f, "pad") } else { [0; 4] };
        let p = |k: &str| as4(replicate(&float(&f, k), pad));
        let tape = Tape::no_grad();
        let ctx = model.store.ctx(&tape, false);
        let pred = model
            .predict(&ctx, &p("image1"), &p("image2"), Some(&p("mask1")), 12)
            .expect("predict");
        let last = pred.flows.last().expect("a flow").value();
        let (h, w) = (last.shape()[2], last.shape()[3]);
        let cropped = last
            .slice(s![.., .., pad[2]..h - pad[3], pad[0]..w - pad[1]])
            .to_owned()
            .into_dyn();
        let d = max_abs(&cropped, &float(&f, "out.flow_up_last"));
        eprintln!("{fixture} through a written checkpoint: max |d| {d:.3e} px");
        assert!(d <= 1e-3, "{fixture}: {d:e} px");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `--resume` reads checkpoints under the official names and older ones under the store's
/// own names alike, and the weights come back equal.
#[test]
fn checkpoints_old_and_new_restore() {
    let dir = tmp("restore");
    let c = config("focusraft", false, "CA");
    let model = FlowModel::from_config(&c).expect("model");
    let ckpt = save(&model, &dir.join("new"))
        .parent()
        .unwrap()
        .to_path_buf();
    let old = dir.join("old");
    let old_ckpt = save(&model, &old).parent().unwrap().to_path_buf();
    // an older checkpoint: the store's names (no `flow_net.`, one copy of each shortcut norm)
    model
        .store
        .save_safetensors(&old_ckpt.join("weights.safetensors"))
        .expect("old layout");
    for dir in [ckpt, old_ckpt] {
        let mut c2 = c.clone();
        c2.global.seed += 1;
        let back = FlowModel::from_config(&c2).expect("model");
        assert_ne!(back.store.state_dict(), model.store.state_dict());
        let mut opt = AdamW::<f32>::new(AdamWConfig::default());
        let state = checkpoint::restore(&dir, &back, &mut opt).expect("restore");
        assert_eq!(state.step, 3);
        assert_eq!(
            back.store.state_dict(),
            model.store.state_dict(),
            "{}",
            dir.display()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Bad input: weights of no known layout are refused with the first mismatching names and
/// shapes in one line, and the model is left as it was (never loaded partly). RAFT-small's
/// weights into the official FocusRAFT-small (`LOAD_MODULE`): refused as the official
/// `load_model(strict=False)` is (PyTorch raises on a size mismatch); foreign names; no name
/// at all of the model; strict loading of a file lacking tensors.
#[test]
fn weights_of_no_known_layout_are_refused_whole() {
    let dir = tmp("refuse");
    let raft_small = FlowModel::from_config(&config("raft", true, "1x1conv")).expect("model");
    let small_weights = save(&raft_small, &dir.join("raft-small"));
    let ff_small = FlowModel::from_config(&config("focusraft", true, "1x1conv")).expect("model");
    let before = ff_small.store.state_dict();

    let e = format!("{:#}", ff_small.load(&small_weights, false).unwrap_err());
    assert!(!e.contains('\n'), "one line: {e}");
    assert!(
        e.contains("62 tensors of another shape")
            && e.contains("`cnet.conv1.bias`: model [64], file [32]"),
        "first mismatch with both shapes: {e}"
    );
    assert!(
        e.contains("load_model(strict=False)") && e.contains("nothing loaded"),
        "{e}"
    );
    assert_eq!(ff_small.store.state_dict(), before, "nothing loaded");

    // a RAFT-small checkpoint with one stray tensor: loads into RAFT-small fine but for it
    let mut tensors = read_safetensors(&small_weights).expect("read").tensors;
    tensors.insert(
        "flow_net.fnet.extra_head.weight".into(),
        StoredTensor::F32(ArrayD::zeros(IxDyn(&[4, 4]))),
    );
    let stray = dir.join("stray.safetensors");
    write_safetensors(&stray, &tensors, &BTreeMap::new()).expect("write");
    let other = FlowModel::from_config(&{
        let mut c = config("raft", true, "1x1conv");
        c.global.seed = 9;
        c
    })
    .expect("model");
    let before = other.store.state_dict();
    let e = format!("{:#}", other.load(&stray, false).unwrap_err());
    assert!(
        !e.contains('\n') && e.contains("flow_net.fnet.extra_head.weight"),
        "{e}"
    );
    assert_eq!(other.store.state_dict(), before, "nothing loaded");

    // names none of which are the model's
    let foreign: BTreeMap<String, StoredTensor> = (0..5)
        .map(|i| {
            (
                format!("backbone.layer{i}.weight"),
                StoredTensor::F32(ArrayD::zeros(IxDyn(&[2]))),
            )
        })
        .collect();
    let foreign_path = dir.join("foreign.safetensors");
    write_safetensors(&foreign_path, &foreign, &BTreeMap::new()).expect("write");
    let e = format!("{:#}", other.load(&foreign_path, false).unwrap_err());
    assert!(
        !e.contains('\n') && e.contains("backbone.layer0.weight"),
        "{e}"
    );
    assert!(e.contains("2 more"), "the first names, not all: {e}");
    let e = format!("{:#}", other.load(&foreign_path, true).unwrap_err());
    assert!(
        !e.contains('\n') && e.contains("backbone.layer0.weight"),
        "{e}"
    );
    assert_eq!(other.store.state_dict(), before, "nothing loaded");
    std::fs::remove_dir_all(&dir).ok();
}
