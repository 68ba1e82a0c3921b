//! Optimizer state on disk: a safetensors file with one tensor per (parameter, field), named
//! `<parameter>.<field>` (`fnet.conv1.weight.exp_avg`), and the optimizer's name and
//! hyper-parameters (JSON) in the metadata.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::ArrayD;
use serde::{de::DeserializeOwned, Serialize};

use crate::autograd::params::{
    read_safetensors, write_safetensors, ParamError, ParamStore, StoredTensor,
};
use crate::autograd::Float;

/// Writes `fields` (parameter -> field -> tensor) with the optimizer's `kind` and `config`.
pub(crate) fn save(
    path: &Path,
    kind: &str,
    config: &impl Serialize,
    fields: BTreeMap<String, StoredTensor>,
) -> Result<(), ParamError> {
    let config = serde_json::to_string(config).expect("optimizer config serializes");
    let meta = BTreeMap::from([
        ("optimizer".to_string(), kind.to_string()),
        ("config".to_string(), config),
    ]);
    write_safetensors(path, &fields, &meta)
}

/// The state read back: the config and, per parameter, its fields.
pub(crate) struct Loaded<C> {
    pub config: C,
    pub params: BTreeMap<String, BTreeMap<String, StoredTensor>>,
}

/// Reads a state written by [`save`] for optimizer `kind`, checking that every parameter is a
/// trainable parameter of `store` and that every float field has its shape.
pub(crate) fn load<C: DeserializeOwned, F: Float>(
    path: &Path,
    kind: &str,
    store: &ParamStore<F>,
) -> Result<Loaded<C>, ParamError> {
    let bad = |message: String| ParamError::BadState {
        path: path.to_path_buf(),
        message,
    };
    let file = read_safetensors(path)?;
    match file.metadata.get("optimizer") {
        Some(k) if k == kind => {}
        other => return Err(bad(format!("expected {kind} state, found {other:?}"))),
    }
    let config = file
        .metadata
        .get("config")
        .ok_or_else(|| bad("no config".into()))?;
    let config: C = serde_json::from_str(config).map_err(|e| bad(format!("bad config: {e}")))?;
    let mut params: BTreeMap<String, BTreeMap<String, StoredTensor>> = BTreeMap::new();
    for (key, t) in file.tensors {
        let (name, field) = key
            .rsplit_once('.')
            .ok_or_else(|| bad(format!("tensor `{key}` is not <parameter>.<field>")))?;
        let shape = store.trainable_shape(name).ok_or_else(|| {
            bad(format!(
                "`{name}` is not a trainable parameter of the model"
            ))
        })?;
        if !matches!(t, StoredTensor::I64(_)) && t.shape() != shape.as_slice() {
            return Err(bad(format!(
                "`{key}` has shape {:?}, the parameter {:?}",
                t.shape(),
                shape
            )));
        }
        params
            .entry(name.to_string())
            .or_default()
            .insert(field.to_string(), t);
    }
    Ok(Loaded { config, params })
}

/// Takes a float field out of one parameter's fields.
pub(crate) fn float_field<F: Float>(
    path: &Path,
    name: &str,
    fields: &BTreeMap<String, StoredTensor>,
    field: &str,
) -> Result<ArrayD<F>, ParamError> {
    fields
        .get(field)
        .and_then(|t| t.to_float())
        .ok_or_else(|| ParamError::BadState {
            path: path.to_path_buf(),
            message: format!("`{name}` has no float field `{field}`"),
        })
}

/// Takes the scalar integer field `step` out of one parameter's fields.
pub(crate) fn step_field(
    path: &Path,
    name: &str,
    fields: &BTreeMap<String, StoredTensor>,
) -> Result<u64, ParamError> {
    match fields.get("step") {
        Some(StoredTensor::I64(a)) if a.len() == 1 && a.iter().all(|&s| s >= 0) => {
            Ok(a.iter().next().copied().unwrap_or(0) as u64)
        }
        _ => Err(ParamError::BadState {
            path: path.to_path_buf(),
            message: format!("`{name}` has no valid `step`"),
        }),
    }
}
