//! Reading PyTorch `.pth` checkpoints without Python and without running their pickles.
//!
//! Since PyTorch 1.6, `torch.save` writes a ZIP archive (stored entries): `<name>/data.pkl`
//! (the pickled object, whose tensors refer to storages by key) and `<name>/data/<key>` (each
//! storage's raw little-endian bytes). [`read_pth_tensors`] lists the archive (`zip`),
//! runs the pickle on a machine that only knows the globals a state_dict needs ([`pickle`]),
//! and copies each tensor out of its storage honouring its offset and strides (transposed
//! views, slices, several tensors sharing one storage).
//!
//! The legacy format of older PyTorch (a stream of pickles followed by the raw storages) is
//! read too (`legacy`).
//!
//! The state_dict may be the whole object or nested one level in a checkpoint dict under
//! `state_dict`, `model_state_dict`, `model`, `net` or `network`; when every name starts
//! with `module.` (a `DataParallel` model) the prefix is stripped.
//!
//! By default any global outside the allowed list refuses the file, naming the global; the
//! lenient mode ([`read_pth_tensors_with`]) keeps foreign objects as inert placeholders, for
//! training checkpoints that pickle more than tensors (never constructed, never tensors).

mod legacy;
pub mod pickle;
mod value;
mod zip;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn};

use crate::autograd::stored::{bf16_to_f32, f16_to_f32, StoredTensor};
use pickle::{PickleError, StorageDtype, TensorRef, Value};

/// Keys under which training scripts nest the state_dict in a checkpoint, tried in order.
const NESTED_KEYS: &[&str] = &["state_dict", "model_state_dict", "model", "net", "network"];

/// Largest tensor (elements) that may be larger than its storage (stride-0 expansions).
const MAX_EXPANDED: usize = 1 << 24;

/// Why a `.pth` file could not be read. Each error names the file and says its cause (not
/// also returned as a `source`, which would print it twice in an error chain).
#[derive(Debug, thiserror::Error)]
pub enum PthError {
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a readable torch.save archive: {message}")]
    Archive { path: PathBuf, message: String },
    #[error("{path}: the pickle uses the global `{global}`, which is not allowed (only tensor-rebuilding globals are; nothing was run). The lenient mode reads the state_dict next to such objects without constructing them")]
    ForbiddenGlobal { path: PathBuf, global: String },
    #[error("{path}: bad pickle at byte {at}: {message}")]
    Pickle {
        path: PathBuf,
        at: usize,
        message: String,
    },
    #[error("{path}: tensor `{name}`: {message}")]
    Tensor {
        path: PathBuf,
        name: String,
        message: String,
    },
    #[error("{path}: no state_dict found (top-level keys: {keys})")]
    NoStateDict { path: PathBuf, keys: String },
}

/// Reads the state_dict of a `.pth` checkpoint as f32 arrays (integer tensors converted).
pub fn read_pth(path: &Path) -> Result<BTreeMap<String, ArrayD<f32>>, PthError> {
    Ok(read_pth_tensors(path)?
        .into_iter()
        .map(|(k, t)| {
            let a = match t {
                StoredTensor::I64(a) => a.mapv(|x| x as f32),
                t => t.to_float::<f32>().expect("float tensor"),
            };
            (k, a)
        })
        .collect())
}

/// Reads the state_dict of a `.pth` checkpoint, keeping integer tensors as integers.
/// A global outside the allowed list anywhere in the pickle is an error naming it.
pub fn read_pth_tensors(path: &Path) -> Result<BTreeMap<String, StoredTensor>, PthError> {
    read_pth_tensors_with(path, false)
}

/// As [`read_pth_tensors`]; with `lenient`, objects of foreign classes (a pickled scheduler
/// next to the state_dict, say) are kept as inert placeholders instead of refusing the file.
/// Nothing is constructed or run either way, and placeholders never become tensors.
pub fn read_pth_tensors_with(
    path: &Path,
    lenient: bool,
) -> Result<BTreeMap<String, StoredTensor>, PthError> {
    let data = std::fs::read(path).map_err(|error| PthError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let archive = |message: String| PthError::Archive {
        path: path.to_path_buf(),
        message,
    };
    let pickle_error = |e| match e {
        PickleError::Forbidden(global) => PthError::ForbiddenGlobal {
            path: path.to_path_buf(),
            global,
        },
        PickleError::Malformed { at, message } => PthError::Pickle {
            path: path.to_path_buf(),
            at,
            message,
        },
    };
    // The pickled object, and each storage's bytes by key.
    let (root, storages) = if legacy::is_legacy(&data) {
        legacy::read(&data, lenient).map_err(pickle_error)?
    } else {
        let entries = zip::entries(&data).map_err(archive)?;
        let pkl_name = entries
            .keys()
            .filter(|k| k.ends_with("/data.pkl") && k.matches('/').count() == 1)
            .min()
            .ok_or_else(|| archive("no <name>/data.pkl entry".into()))?
            .clone();
        let data_dir = format!("{}data/", &pkl_name[..pkl_name.len() - "data.pkl".len()]);
        let root = pickle::unpickle_with(&data[entries[&pkl_name].clone()], lenient)
            .map_err(pickle_error)?;
        let storages = entries
            .into_iter()
            .filter_map(|(k, r)| Some((k.strip_prefix(&data_dir)?.to_string(), r)))
            .collect();
        (root, storages)
    };
    let state = find_state_dict(&root).ok_or_else(|| PthError::NoStateDict {
        path: path.to_path_buf(),
        keys: top_keys(&root),
    })?;
    let strip = !state.is_empty() && state.iter().all(|(k, _)| k.starts_with("module."));
    let mut out = BTreeMap::new();
    for (name, t) in state {
        let name = if strip {
            name["module.".len()..].to_string()
        } else {
            name
        };
        let bad = |message: String| PthError::Tensor {
            path: path.to_path_buf(),
            name: name.clone(),
            message,
        };
        let key = &t.storage.key;
        let range = storages
            .get(key)
            .ok_or_else(|| bad(format!("storage `{key}` is missing")))?;
        let tensor = gather(&t, &data[range.clone()]).map_err(bad)?;
        out.insert(name, tensor);
    }
    Ok(out)
}

/// The (name, tensor) pairs of the state_dict in `root`: `root` itself if it holds tensors,
/// else the dict under the first of [`NESTED_KEYS`] that holds tensors.
fn find_state_dict(root: &Value) -> Option<Vec<(String, TensorRef)>> {
    if let Some(t) = tensors_of(root) {
        return Some(t);
    }
    let Value::Dict(d) = root else { return None };
    let d = d.borrow();
    NESTED_KEYS.iter().find_map(|want| {
        d.iter().find_map(|(k, v)| match k {
            Value::Str(k) if k == want => tensors_of(v),
            _ => None,
        })
    })
}

/// The string-keyed tensors of a dict (other entries skipped), if there are any.
fn tensors_of(v: &Value) -> Option<Vec<(String, TensorRef)>> {
    let Value::Dict(d) = v else { return None };
    let t: Vec<_> = d
        .borrow()
        .iter()
        .filter_map(|(k, v)| match (k, v) {
            (Value::Str(k), Value::Tensor(t)) => Some((k.clone(), (**t).clone())),
            _ => None,
        })
        .collect();
    (!t.is_empty()).then_some(t)
}

fn top_keys(root: &Value) -> String {
    match root {
        Value::Dict(d) => d
            .borrow()
            .iter()
            .map(|(k, _)| match k {
                Value::Str(s) => s.clone(),
                other => format!("{other:?}"),
            })
            .collect::<Vec<_>>()
            .join(", "),
        other => format!("(not a dict: {})", kind(other)),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::List(_) => "a list",
        Value::Tuple(_) => "a tuple",
        Value::Tensor(_) => "a tensor",
        _ => "a scalar",
    }
}

/// Copies the strided view `t` out of its storage bytes into a standard-layout array.
fn gather(t: &TensorRef, bytes: &[u8]) -> Result<StoredTensor, String> {
    let s = &t.storage;
    let size = s.dtype.size();
    if s.numel.checked_mul(size) != Some(bytes.len()) {
        return Err(format!(
            "storage `{}` has {} bytes, expected {} elements of {size} bytes",
            s.key,
            bytes.len(),
            s.numel
        ));
    }
    let numel = t
        .shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or("shape overflows")?;
    if numel > s.numel.max(MAX_EXPANDED) {
        return Err(format!("{numel} elements from a storage of {}", s.numel));
    }
    let mut offsets = Vec::with_capacity(numel);
    if numel > 0 {
        let last = t
            .shape
            .iter()
            .zip(&t.stride)
            .try_fold(t.offset, |a, (&d, &st)| {
                (d - 1).checked_mul(st).and_then(|x| x.checked_add(a))
            });
        if last.is_none_or(|l| l >= s.numel) {
            return Err(format!(
                "offset {} with shape {:?} and strides {:?} reads past its storage of {} elements",
                t.offset, t.shape, t.stride, s.numel
            ));
        }
        strided_offsets(&t.shape, &t.stride, t.offset, &mut offsets);
    }
    let shape = IxDyn(&t.shape);
    let at = |i: usize| &bytes[i * size..(i + 1) * size];
    let f32s = |f: &dyn Fn(&[u8]) -> f32| offsets.iter().map(|&i| f(at(i))).collect::<Vec<f32>>();
    let i64s = |f: &dyn Fn(&[u8]) -> i64| offsets.iter().map(|&i| f(at(i))).collect::<Vec<i64>>();
    let u16le = |b: &[u8]| u16::from_le_bytes([b[0], b[1]]);
    let tensor = match s.dtype {
        StorageDtype::F32 => StoredTensor::F32(vec_to(
            shape,
            f32s(&|b| f32::from_le_bytes(b.try_into().unwrap())),
        )?),
        StorageDtype::F16 => StoredTensor::F32(vec_to(shape, f32s(&|b| f16_to_f32(u16le(b))))?),
        StorageDtype::BF16 => StoredTensor::F32(vec_to(shape, f32s(&|b| bf16_to_f32(u16le(b))))?),
        StorageDtype::F64 => StoredTensor::F64(vec_to(
            shape,
            offsets
                .iter()
                .map(|&i| f64::from_le_bytes(at(i).try_into().unwrap()))
                .collect(),
        )?),
        StorageDtype::I64 => StoredTensor::I64(vec_to(
            shape,
            i64s(&|b| i64::from_le_bytes(b.try_into().unwrap())),
        )?),
        StorageDtype::I32 => StoredTensor::I64(vec_to(
            shape,
            i64s(&|b| i32::from_le_bytes(b.try_into().unwrap()) as i64),
        )?),
        StorageDtype::U8 | StorageDtype::Bool => {
            StoredTensor::I64(vec_to(shape, i64s(&|b| b[0] as i64))?)
        }
    };
    Ok(tensor)
}

fn vec_to<T>(shape: IxDyn, v: Vec<T>) -> Result<ArrayD<T>, String> {
    ArrayD::from_shape_vec(shape, v).map_err(|e| e.to_string())
}

/// Storage offsets of every element of a strided view, in row-major order.
fn strided_offsets(shape: &[usize], stride: &[usize], base: usize, out: &mut Vec<usize>) {
    match shape.split_first() {
        None => out.push(base),
        Some((&n, rest)) => {
            for i in 0..n {
                strided_offsets(rest, &stride[1..], base + i * stride[0], out);
            }
        }
    }
}

#[cfg(test)]
mod tests;
