//! The fixture script's weight generator (`gen_tensor` in
//! `scripts/fixtures/make_raft_fixtures.py`), bit for bit, shared by the RAFT parity tests.

use std::collections::BTreeMap;

use focusflow::autograd::params::{SafetensorsFile, StoredTensor};
use ndarray::{ArrayD, IxDyn};

pub fn meta<T: serde::de::DeserializeOwned>(f: &SafetensorsFile, key: &str) -> T {
    serde_json::from_str(&f.metadata[key]).unwrap_or_else(|e| panic!("metadata {key}: {e}"))
}

fn fnv1a64(s: &str) -> u64 {
    s.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01B3)
    })
}

fn splitmix64(z: u64) -> u64 {
    let z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The fixture script's `gen_tensor`: float64 formulas rounded once to float32.
pub fn gen_tensor(name: &str, shape: &[usize]) -> ArrayD<f32> {
    let seed = fnv1a64(name);
    let leaf = name.rsplit('.').next().unwrap_or("");
    let fan_in: usize = shape.iter().skip(1).product();
    let mut i = 0u64;
    ArrayD::from_shape_simple_fn(IxDyn(shape), || {
        let t = (splitmix64(seed.wrapping_add(i)) >> 40) as f64;
        i += 1;
        let r = (t - 8388608.0) / 8388608.0;
        let v = match leaf {
            "running_var" => 0.5 + (r + 1.0) * 0.5,
            "running_mean" => r * 0.25,
            "weight" if shape.len() == 1 => 1.0 + r * 0.25,
            _ if shape.len() == 1 => r * 0.1,
            _ => r * (3.0 / fan_in as f64).sqrt(),
        };
        v as f32
    })
}

/// Generated weights (plus zero `num_batches_tracked` for the store's BatchNorms).
pub fn generated_for(f: &SafetensorsFile, names: &[String]) -> BTreeMap<String, StoredTensor> {
    let list: Vec<(String, Vec<usize>)> = meta(f, "generated");
    let mut m: BTreeMap<String, StoredTensor> = list
        .iter()
        .map(|(n, s)| (n.clone(), StoredTensor::F32(gen_tensor(n, s))))
        .collect();
    for n in names.iter().filter(|n| n.ends_with("num_batches_tracked")) {
        m.insert(n.clone(), StoredTensor::I64(ArrayD::zeros(IxDyn(&[]))));
    }
    m
}
