//! The store, its builder and forward context, and safetensors files (good and corrupt).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::{arr1, ArrayD, IxDyn};

use super::*;
use crate::autograd::init::Init;
use crate::autograd::{Tape, Var};

fn tmp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ff-params-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small model: conv-like weight and bias, a BatchNorm's buffers, a second block.
fn model(seed: u64) -> ParamStore<f32> {
    let store = ParamStore::new(seed);
    let fnet = store.root().pp("fnet");
    let conv = fnet.pp("layer1").pp(0).pp("conv1");
    conv.param("weight", &[4, 3, 3, 3], Init::KaimingUniform { fan_in: 27 });
    conv.param("bias", &[4], Init::default_bias(27));
    let bn = fnet.pp("norm1");
    bn.param("weight", &[4], Init::Const(1.0));
    bn.buffer("running_mean", &[4], Init::Const(0.0));
    bn.buffer("running_var", &[4], Init::Const(1.0));
    bn.int_buffer("num_batches_tracked");
    store
        .root()
        .pp("fnet2")
        .param("weight", &[2, 4], Init::Normal(0.1));
    store
}

#[test]
fn names_counts_and_freezing_follow_pytorch() {
    let store = model(0);
    assert_eq!(
        store.names(),
        [
            "fnet.layer1.0.conv1.weight",
            "fnet.layer1.0.conv1.bias",
            "fnet.norm1.weight",
            "fnet.norm1.running_mean",
            "fnet.norm1.running_var",
            "fnet.norm1.num_batches_tracked",
            "fnet2.weight",
        ]
    );
    assert_eq!(store.param_names().len(), 4);
    assert_eq!(store.num_params(), 108 + 4 + 4 + 8);
    // "fnet" covers fnet.* but not fnet2.*.
    assert_eq!(store.freeze("fnet"), 3);
    assert!(store.is_frozen("fnet.norm1.weight") && !store.is_frozen("fnet2.weight"));
    assert_eq!(store.num_trainable(), 8);
    assert_eq!(store.unfreeze("fnet.layer1"), 2);
    assert_eq!(store.num_trainable(), 8 + 112);
}

#[test]
fn init_is_seeded_per_name() {
    let (a, b, c) = (model(5), model(5), model(6));
    let w = "fnet.layer1.0.conv1.weight";
    assert_eq!(a.get(w), b.get(w));
    assert_ne!(a.get(w), c.get(w));
    // Registration order does not matter: a tensor's value depends on (seed, name) only.
    let other = ParamStore::<f32>::new(5);
    other
        .root()
        .pp("extra")
        .param("w", &[10], Init::Normal(1.0));
    other
        .root()
        .pp("fnet2")
        .param("weight", &[2, 4], Init::Normal(0.1));
    assert_eq!(other.get("fnet2.weight"), a.get("fnet2.weight"));
    let bound = 1.0 / 27f32.sqrt();
    assert!(a.get(w).unwrap().iter().all(|x| x.abs() <= bound));
}

#[test]
#[should_panic(expected = "registered twice")]
fn registering_a_name_twice_is_a_bug() {
    let store = ParamStore::<f32>::new(0);
    store.root().param("w", &[1], Init::Const(0.0));
    store.root().param("w", &[1], Init::Const(0.0));
}

#[test]
fn ctx_gives_one_leaf_per_parameter_and_gradients_by_name() {
    let store = ParamStore::<f64>::new(0);
    let w = store.root().param("w", &[3], Init::Const(2.0));
    let f = store.root().param("f", &[3], Init::Const(5.0));
    store.freeze("f");
    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let x = Var::constant(arr1(&[1.0, -2.0, 3.0]).into_dyn());
    // loss = sum(w * x + w * f): d/dw = x + f, accumulated over both uses of w.
    let y = ctx
        .param(&w)
        .mul(&x)
        .add(&ctx.param(&w).mul(&ctx.param(&f)));
    let loss_seed = ArrayD::from_elem(IxDyn(&[3]), 1.0);
    let grads = ctx.gradients(&y.backward_with(loss_seed));
    assert_eq!(grads.keys().collect::<Vec<_>>(), [&w]);
    assert_eq!(grads[&w], arr1(&[6.0, 3.0, 8.0]).into_dyn());
    // Under a no-grad tape nothing is tracked.
    let ctx = store.ctx(&Tape::no_grad(), false);
    assert!(!ctx.param(&w).is_tracked() && !ctx.is_training());
}

#[test]
fn ctx_reads_and_writes_buffers() {
    let store = model(0);
    let tape = Tape::new();
    let ctx = store.ctx(&tape, true);
    let rm = "fnet.norm1.running_mean";
    assert_eq!(ctx.buffer(rm), ArrayD::<f32>::zeros(IxDyn(&[4])));
    ctx.set_buffer(rm, ArrayD::from_elem(IxDyn(&[4]), 0.25));
    ctx.increment_int_buffer("fnet.norm1.num_batches_tracked");
    ctx.increment_int_buffer("fnet.norm1.num_batches_tracked");
    assert_eq!(store.get(rm).unwrap()[[1]], 0.25);
    assert_eq!(
        store
            .get_int("fnet.norm1.num_batches_tracked")
            .unwrap()
            .sum(),
        2
    );
    assert!(matches!(
        store.set(rm, ArrayD::zeros(IxDyn(&[5]))),
        Err(ParamError::Shape { .. })
    ));
}

#[test]
fn safetensors_round_trip_keeps_values_and_integer_buffers() {
    let dir = tmp_dir("roundtrip");
    let path = dir.join("m.safetensors");
    let a = model(1);
    a.set_int(
        "fnet.norm1.num_batches_tracked",
        ArrayD::from_elem(IxDyn(&[]), 42),
    )
    .unwrap();
    a.save_safetensors(&path).unwrap();
    let file = read_safetensors(&path).unwrap();
    assert!(matches!(
        file.tensors["fnet.norm1.num_batches_tracked"],
        StoredTensor::I64(_)
    ));
    assert!(matches!(file.tensors["fnet2.weight"], StoredTensor::F32(_)));
    let b = model(2);
    let report = b.load_safetensors(&path, true).unwrap();
    assert!(report.is_clean() && report.loaded == 7);
    for n in a.names() {
        assert_eq!(a.get(&n), b.get(&n), "{n}");
        assert_eq!(a.get_int(&n), b.get_int(&n), "{n}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn load_reports_missing_unexpected_and_mismatched_names() {
    let dir = tmp_dir("report");
    let path = dir.join("other.safetensors");
    let src = ParamStore::<f32>::new(3);
    src.root()
        .pp("fnet2")
        .param("weight", &[4, 2], Init::Normal(1.0));
    src.root()
        .pp("fnet")
        .pp("norm1")
        .param("weight", &[4], Init::Const(7.0));
    src.root().param("stray", &[1], Init::Const(0.0));
    src.root()
        .pp("fnet")
        .pp("norm1")
        .param("num_batches_tracked", &[], Init::Const(0.0));
    src.save_safetensors(&path).unwrap();
    let dst = model(0);
    let before = dst.state_dict();
    let err = dst.load_safetensors(&path, true).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("other.safetensors") && msg.contains("fnet2.weight"),
        "{msg}"
    );
    assert_eq!(dst.state_dict(), before, "strict load changes nothing");
    let report = dst.load_safetensors(&path, false).unwrap();
    assert_eq!(report.loaded, 1);
    assert_eq!(report.unexpected, ["stray"]);
    assert_eq!(report.shape_mismatch[0].name, "fnet2.weight");
    assert_eq!(report.dtype_mismatch, ["fnet.norm1.num_batches_tracked"]);
    assert_eq!(report.missing.len(), 4);
    assert_eq!(dst.get("fnet.norm1.weight").unwrap()[[0]], 7.0);
    // Renaming: a prefix maps onto another, and `None` drops a tensor on purpose.
    let r = dst
        .load_safetensors_mapped(&path, false, |n| {
            (n != "stray").then(|| n.replace("fnet.", "x."))
        })
        .unwrap();
    // Unexpected names are reported as the file spells them.
    assert_eq!(
        r.unexpected,
        ["fnet.norm1.num_batches_tracked", "fnet.norm1.weight"]
    );
    assert_eq!(r.loaded, 0);
    // Two source tensors mapped onto one name: the second is reported, not silently kept.
    let r = dst.load_safetensors_mapped(&path, false, |_| Some("fnet.norm1.weight".into()));
    let r = r.unwrap();
    assert_eq!((r.unexpected.len(), r.shape_mismatch.len()), (3, 1));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A safetensors file from a raw JSON header and data bytes.
fn raw_file(path: &Path, header: &str, data: &[u8]) {
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn half_double_and_int32_files_load() {
    let dir = tmp_dir("dtypes");
    let path = dir.join("d.safetensors");
    let mut data = Vec::new();
    data.extend(
        [0x3c00u16, 0xc000, 0x0001]
            .iter()
            .flat_map(|h| h.to_le_bytes()),
    ); // 1, -2, 2^-24
    data.extend([0x3f80u16, 0xbfc0].iter().flat_map(|h| h.to_le_bytes())); // 1, -1.5
    data.extend(0.1f64.to_le_bytes());
    data.extend(9i32.to_le_bytes());
    raw_file(
        &path,
        r#"{"h":{"dtype":"F16","shape":[3],"data_offsets":[0,6]},"b":{"dtype":"BF16","shape":[2],"data_offsets":[6,10]},"d":{"dtype":"F64","shape":[1],"data_offsets":[10,18]},"i":{"dtype":"I32","shape":[],"data_offsets":[18,22]}}"#,
        &data,
    );
    let t = read_safetensors(&path).unwrap().tensors;
    assert_eq!(
        t["h"],
        StoredTensor::F32(arr1(&[1.0, -2.0, 2f32.powi(-24)]).into_dyn())
    );
    assert_eq!(t["b"], StoredTensor::F32(arr1(&[1.0, -1.5]).into_dyn()));
    assert_eq!(t["d"].to_float::<f64>().unwrap()[[0]], 0.1);
    assert_eq!(t["i"], StoredTensor::I64(ndarray::arr0(9).into_dyn()));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupt_files_are_errors_naming_the_file() {
    let dir = tmp_dir("corrupt");
    let ok = r#"{"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
    let cases: Vec<(&str, Vec<u8>)> = {
        let file = |h: &str, d: &[u8]| {
            let mut b = (h.len() as u64).to_le_bytes().to_vec();
            b.extend_from_slice(h.as_bytes());
            b.extend_from_slice(d);
            b
        };
        let mut huge = (u64::MAX / 2).to_le_bytes().to_vec();
        huge.extend_from_slice(ok.as_bytes());
        let mut past_end = 1000u64.to_le_bytes().to_vec();
        past_end.extend_from_slice(ok.as_bytes());
        vec![
            ("short", vec![1, 2, 3]),
            ("truncated", file(ok, &[0; 5])),
            ("huge_header", huge),
            ("header_past_end", past_end),
            ("bad_json", file("{\"w\": [", &[])),
            (
                "overlap",
                file(
                    r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}}"#,
                    &[0; 12],
                ),
            ),
            (
                "out_of_range",
                file(
                    r#"{"w":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}}"#,
                    &[0; 8],
                ),
            ),
            (
                "wrong_size",
                file(
                    r#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
                    &[0; 8],
                ),
            ),
            (
                "unsupported_dtype",
                file(
                    r#"{"w":{"dtype":"U16","shape":[2],"data_offsets":[0,4]}}"#,
                    &[0; 4],
                ),
            ),
        ]
    };
    for (tag, bytes) in cases {
        let path = dir.join(format!("{tag}.safetensors"));
        std::fs::write(&path, bytes).unwrap();
        let msg = read_safetensors(&path).unwrap_err().to_string();
        assert!(msg.contains(&format!("{tag}.safetensors")), "{tag}: {msg}");
    }
    let missing = read_safetensors(&dir.join("absent.safetensors")).unwrap_err();
    assert!(missing.to_string().contains("absent.safetensors"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn written_files_are_plain_safetensors() {
    let dir = tmp_dir("meta");
    let path = dir.join("m.safetensors");
    let tensors = BTreeMap::from([("x".to_string(), StoredTensor::F64(arr1(&[1.5]).into_dyn()))]);
    let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
    write_safetensors(&path, &tensors, &meta).unwrap();
    let back = read_safetensors(&path).unwrap();
    assert_eq!((back.tensors, back.metadata), (tensors, meta));
    assert!(!dir.join("m.safetensors.tmp").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_same_state_saved_twice_is_the_same_bytes() {
    // The metadata passes through a `HashMap` in the safetensors crate; every map has its own
    // random order, so without sorting the header these files differed in their first bytes.
    let dir = tmp_dir("bytes");
    let tensors = BTreeMap::from([
        (
            "b".to_string(),
            StoredTensor::F32(arr1(&[1.0, 2.0]).into_dyn()),
        ),
        (
            "a".to_string(),
            StoredTensor::I64(arr1(&[3, 4, 5]).into_dyn()),
        ),
    ]);
    let meta: BTreeMap<String, String> =
        (0..12).map(|i| (format!("k{i}"), "v".repeat(i))).collect();
    let files: Vec<Vec<u8>> = (0..6)
        .map(|i| {
            let path = dir.join(format!("s{i}.safetensors"));
            write_safetensors(&path, &tensors, &meta).unwrap();
            let back = read_safetensors(&path).unwrap();
            assert_eq!(back.metadata, meta);
            assert_eq!(back.tensors.len(), 2);
            std::fs::read(&path).unwrap()
        })
        .collect();
    assert!(files.iter().all(|f| f == &files[0]));
    std::fs::remove_dir_all(&dir).unwrap();
}
