//! The reader against `torch.save` files made by `scripts/fixtures/make_pth_fixtures.py`.

use std::path::PathBuf;

use super::*;
use crate::autograd::init::Init;
use crate::autograd::params::{read_safetensors, ParamStore};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pth")
        .join(name)
}

#[test]
fn state_dict_with_views_strides_and_dtypes_matches_pytorch() {
    let got = read_pth_tensors(&fixture("small.pth")).unwrap();
    let want = read_safetensors(&fixture("small_expected.safetensors"))
        .unwrap()
        .tensors;
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (name, w) in &want {
        assert_eq!(&got[name], w, "{name}");
    }
    // The transposed view and the offset slice really were strided in the file.
    assert!(matches!(&got["fc.weight"], StoredTensor::F32(a) if a.shape() == [3, 4]));
    assert_eq!(
        got["fc.bias"],
        StoredTensor::F32(ndarray::arr1(&[3.0f32, 4.0, 5.0, 6.0]).into_dyn())
    );
    assert!(matches!(&got["double"], StoredTensor::F64(_)));
    assert_eq!(
        got["bn.num_batches_tracked"],
        StoredTensor::I64(ndarray::arr0(7i64).into_dyn())
    );
}

#[test]
fn nested_checkpoint_and_dataparallel_prefix() {
    let got = read_pth_tensors(&fixture("nested.pth")).unwrap();
    let want = read_safetensors(&fixture("nested_expected.safetensors"))
        .unwrap()
        .tensors;
    assert_eq!(got, want);
    assert!(got.contains_key("1.running_mean") && got.contains_key("0.weight"));
    let f = read_pth(&fixture("nested.pth")).unwrap();
    assert_eq!(f["1.num_batches_tracked"].iter().next(), Some(&0.0f32));
}

#[test]
fn a_pickle_that_imports_os_system_is_refused_by_name() {
    let err = read_pth_tensors(&fixture("evil.pth")).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, PthError::ForbiddenGlobal { .. }), "{msg}");
    // os.system pickles as posix.system on Linux (nt.system on Windows).
    assert!(msg.contains(".system") && msg.contains("evil.pth"), "{msg}");
}

#[test]
fn truncated_and_corrupt_files_are_errors_naming_the_file() {
    let bytes = std::fs::read(fixture("small.pth")).unwrap();
    let dir = std::env::temp_dir().join(format!("ff-pth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cut.pth");
    for cut in [0, 10, bytes.len() / 2, bytes.len() - 30, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let msg = read_pth_tensors(&path).unwrap_err().to_string();
        assert!(msg.contains("cut.pth"), "{msg}");
    }
    // Not an archive at all.
    std::fs::write(&path, b"not a zip at all").unwrap();
    assert!(matches!(
        read_pth_tensors(&path),
        Err(PthError::Archive { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_truncation_of_a_pickle_is_an_error_not_a_panic() {
    let bytes = std::fs::read(fixture("small.pth")).unwrap();
    let entries = zip::entries(&bytes).unwrap();
    let pkl = &bytes[entries["small/data.pkl"].clone()];
    assert!(pickle::unpickle(pkl).is_ok());
    for n in 0..pkl.len() {
        assert!(pickle::unpickle(&pkl[..n]).is_err(), "prefix of {n} bytes");
        assert!(
            pickle::unpickle_with(&pkl[..n], true).is_err(),
            "prefix of {n} bytes"
        );
    }
    // Every single-byte corruption either fails cleanly or still parses; none panics.
    for i in 0..pkl.len() {
        let mut bad = pkl.to_vec();
        bad[i] ^= 0x5a;
        let _ = pickle::unpickle(&bad);
        let _ = pickle::unpickle_with(&bad, true);
    }
}

#[test]
fn tensors_reading_past_their_storage_are_refused() {
    let s = pickle::StorageRef {
        dtype: pickle::StorageDtype::F32,
        key: "0".into(),
        numel: 4,
    };
    let t = |offset, shape: Vec<usize>, stride: Vec<usize>| TensorRef {
        storage: s.clone(),
        offset,
        shape,
        stride,
    };
    let bytes = [0u8; 16];
    assert!(gather(&t(0, vec![2, 2], vec![2, 1]), &bytes).is_ok());
    assert!(gather(&t(1, vec![2, 2], vec![2, 1]), &bytes).is_err());
    assert!(gather(&t(0, vec![2, 2], vec![1, 3]), &bytes).is_err());
    assert!(gather(&t(0, vec![2], vec![1]), &bytes[..12]).is_err());
    // A stride-0 expansion far larger than its storage would be a huge allocation.
    assert!(gather(&t(0, vec![1 << 40], vec![0]), &bytes).is_err());
}

#[test]
fn a_store_loads_a_pth_with_renaming() {
    let store = ParamStore::<f32>::new(0);
    let vb = store.root().pp("net");
    vb.param("fc.bias", &[4], Init::Const(0.0));
    vb.int_buffer("bn.num_batches_tracked");
    let report = store
        .load_pth_mapped(&fixture("small.pth"), false, |n| Some(format!("net.{n}")))
        .unwrap();
    assert_eq!(report.loaded, 2);
    assert_eq!(report.unexpected.len(), 6);
    assert_eq!(
        store.get("net.fc.bias").unwrap().as_slice().unwrap(),
        &[3.0, 4.0, 5.0, 6.0]
    );
    assert_eq!(
        store.get_int("net.bn.num_batches_tracked").unwrap().sum(),
        7
    );
    let err = store.load_pth(&fixture("small.pth"), true).unwrap_err();
    assert!(err.to_string().contains("small.pth"), "{err}");
}

#[test]
fn foreign_objects_are_refused_or_left_inert_in_lenient_mode() {
    let path = fixture("foreign.pth");
    let msg = read_pth_tensors(&path).unwrap_err().to_string();
    assert!(
        msg.contains("getattr") && msg.contains("foreign.pth"),
        "{msg}"
    );
    let t = read_pth_tensors_with(&path, true).unwrap();
    assert_eq!(t.keys().collect::<Vec<_>>(), ["w"]);
    assert_eq!(
        t["w"],
        StoredTensor::F32(ndarray::arr1(&[0.0f32, 1.0, 2.0]).into_dyn())
    );
    // Lenient mode still never calls anything: os.system becomes a placeholder.
    let evil = read_pth_tensors_with(&fixture("evil.pth"), true).unwrap();
    assert_eq!(evil.keys().collect::<Vec<_>>(), ["weight"]);
}

#[test]
fn legacy_format_reads_the_same_tensors() {
    let legacy = read_pth_tensors(&fixture("small_legacy.pth")).unwrap();
    let zipped = read_pth_tensors(&fixture("small.pth")).unwrap();
    assert_eq!(legacy, zipped);
    // Truncated anywhere, it is an error naming the file.
    let bytes = std::fs::read(fixture("small_legacy.pth")).unwrap();
    let dir = std::env::temp_dir().join(format!("ff-legacy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cut_legacy.pth");
    for cut in (15..bytes.len()).step_by(7) {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let msg = read_pth_tensors(&path).unwrap_err().to_string();
        assert!(msg.contains("cut_legacy.pth"), "{msg}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
