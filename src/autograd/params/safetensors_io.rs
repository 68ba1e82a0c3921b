//! Reading and writing safetensors files (an 8-byte header length, a JSON header, raw
//! little-endian data). The `safetensors` crate validates the layout (header inside the file,
//! offsets contiguous and matching each shape); this file converts dtypes and names the file
//! in every error.
//!
//! On load, floats may be F32, F64, F16 or BF16 and integers I64, I32, U8 or BOOL; anything
//! else is refused. On save, float tensors keep their element type (F32 for `f32` stores) and
//! integer buffers are I64, as PyTorch's `num_batches_tracked`.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use ndarray::{ArrayD, IxDyn};
use safetensors::tensor::{Dtype, SafeTensors, View};

use super::ParamError;
use crate::autograd::stored::{bf16_to_f32, f16_to_f32, StoredTensor};
use crate::autograd::Float;

/// The contents of a safetensors file: tensors by name and the free-form string metadata.
#[derive(Debug, Clone, Default)]
pub struct SafetensorsFile {
    pub tensors: BTreeMap<String, StoredTensor>,
    pub metadata: BTreeMap<String, String>,
}

/// Reads and validates a whole safetensors file.
pub fn read_safetensors(path: &Path) -> Result<SafetensorsFile, ParamError> {
    let bytes = std::fs::read(path).map_err(|error| ParamError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let bad = |error| ParamError::Safetensors {
        path: path.to_path_buf(),
        error,
    };
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(bad)?;
    let st = SafeTensors::deserialize(&bytes).map_err(bad)?;
    let mut tensors = BTreeMap::new();
    for (name, view) in st.tensors() {
        let tensor = decode(view.dtype(), view.shape(), view.data()).ok_or_else(|| {
            ParamError::UnsupportedDtype {
                path: path.to_path_buf(),
                name: name.clone(),
                dtype: format!("{:?}", view.dtype()),
            }
        })?;
        tensors.insert(name, tensor);
    }
    let metadata = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    Ok(SafetensorsFile { tensors, metadata })
}

/// Decodes little-endian data of a supported dtype (the crate has checked its length).
fn decode(dtype: Dtype, shape: &[usize], data: &[u8]) -> Option<StoredTensor> {
    fn le<const N: usize, T>(data: &[u8], f: impl Fn([u8; N]) -> T) -> Vec<T> {
        data.chunks_exact(N)
            .map(|c| f(c.try_into().expect("chunk of N bytes")))
            .collect()
    }
    let shape = IxDyn(shape);
    let tensor = match dtype {
        Dtype::F32 => {
            StoredTensor::F32(ArrayD::from_shape_vec(shape, le(data, f32::from_le_bytes)).ok()?)
        }
        Dtype::F64 => {
            StoredTensor::F64(ArrayD::from_shape_vec(shape, le(data, f64::from_le_bytes)).ok()?)
        }
        Dtype::F16 => StoredTensor::F32(
            ArrayD::from_shape_vec(shape, le(data, |b| f16_to_f32(u16::from_le_bytes(b)))).ok()?,
        ),
        Dtype::BF16 => StoredTensor::F32(
            ArrayD::from_shape_vec(shape, le(data, |b| bf16_to_f32(u16::from_le_bytes(b)))).ok()?,
        ),
        Dtype::I64 => {
            StoredTensor::I64(ArrayD::from_shape_vec(shape, le(data, i64::from_le_bytes)).ok()?)
        }
        Dtype::I32 => StoredTensor::I64(
            ArrayD::from_shape_vec(shape, le(data, |b| i32::from_le_bytes(b) as i64)).ok()?,
        ),
        Dtype::U8 | Dtype::BOOL => StoredTensor::I64(
            ArrayD::from_shape_vec(shape, data.iter().map(|&b| b as i64).collect()).ok()?,
        ),
        _ => return None,
    };
    Some(tensor)
}

/// One tensor ready to serialize.
struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

fn encode(t: &StoredTensor) -> Raw {
    let (dtype, bytes): (Dtype, Vec<u8>) = match t {
        StoredTensor::F32(a) => (Dtype::F32, a.iter().flat_map(|x| x.to_le_bytes()).collect()),
        StoredTensor::F64(a) => (Dtype::F64, a.iter().flat_map(|x| x.to_le_bytes()).collect()),
        StoredTensor::I64(a) => (Dtype::I64, a.iter().flat_map(|x| x.to_le_bytes()).collect()),
    };
    Raw {
        dtype,
        shape: t.shape().to_vec(),
        bytes,
    }
}

/// Writes tensors (and string metadata) to `path`, through a temporary file renamed into
/// place, so an interrupted save never leaves a truncated file under the final name.
pub fn write_safetensors(
    path: &Path,
    tensors: &BTreeMap<String, StoredTensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), ParamError> {
    let raws: Vec<(String, Raw)> = tensors
        .iter()
        .map(|(k, t)| (k.clone(), encode(t)))
        .collect();
    let meta: Option<HashMap<String, String>> =
        (!metadata.is_empty()).then(|| metadata.clone().into_iter().collect());
    let mut tmp_name = path.as_os_str().to_owned();
    tmp_name.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp_name);
    let bytes =
        safetensors::serialize(raws.iter().map(|(k, r)| (k, r)), &meta).map_err(|error| {
            ParamError::Safetensors {
                path: path.to_path_buf(),
                error,
            }
        })?;
    let io = |error| ParamError::Io {
        path: path.to_path_buf(),
        error,
    };
    std::fs::write(&tmp, sorted_metadata(bytes)).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// A serialized safetensors file with its `__metadata__` entries in name order. The crate
/// writes them from a `HashMap`, whose order changes from process to process, so the same
/// state saved twice gave different bytes. The header keeps its length (the same entries
/// reordered), so the data offsets stay valid; anything unexpected leaves `bytes` unchanged.
fn sorted_metadata(mut bytes: Vec<u8>) -> Vec<u8> {
    let Some(len) = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    else {
        return bytes;
    };
    let Some(header) = usize::try_from(len).ok().and_then(|n| bytes.get(8..8 + n)) else {
        return bytes;
    };
    let Ok(serde_json::Value::Object(mut top)) = serde_json::from_slice(header) else {
        return bytes;
    };
    let Some(serde_json::Value::Object(meta)) = top.get("__metadata__") else {
        return bytes;
    };
    let sorted: BTreeMap<String, serde_json::Value> = meta.clone().into_iter().collect();
    let mut meta = serde_json::Map::new();
    meta.extend(sorted);
    top.insert("__metadata__".into(), serde_json::Value::Object(meta));
    let Ok(text) = serde_json::to_string(&top) else {
        return bytes;
    };
    let trimmed = header.len() - header.iter().rev().take_while(|&&b| b == b' ').count();
    if text.len() == trimmed {
        bytes[8..8 + trimmed].copy_from_slice(text.as_bytes());
    }
    bytes
}

impl<F: Float> super::ParamStore<F> {
    /// Loads a safetensors state_dict (names as in the store). In `strict` mode any missing,
    /// unexpected or mismatched tensor is an error and the store is left unchanged.
    pub fn load_safetensors(
        &self,
        path: &Path,
        strict: bool,
    ) -> Result<super::LoadReport, ParamError> {
        self.load_safetensors_mapped(path, strict, |n| Some(n.to_string()))
    }

    /// As [`Self::load_safetensors`], renaming each file name with `map` first (`None`
    /// drops a tensor on purpose): how torchvision's names load into the official ones.
    pub fn load_safetensors_mapped(
        &self,
        path: &Path,
        strict: bool,
        map: impl Fn(&str) -> Option<String>,
    ) -> Result<super::LoadReport, ParamError> {
        let file = read_safetensors(path)?;
        self.load_tensors(file.tensors, strict, &path.display().to_string(), map)
    }

    /// Loads a PyTorch `.pth` checkpoint (see [`crate::autograd::pth`]), names as in the store.
    pub fn load_pth(&self, path: &Path, strict: bool) -> Result<super::LoadReport, ParamError> {
        self.load_pth_mapped(path, strict, |n| Some(n.to_string()))
    }

    /// Loads a PyTorch `.pth` checkpoint (see [`crate::autograd::pth`]), renaming with `map`.
    pub fn load_pth_mapped(
        &self,
        path: &Path,
        strict: bool,
        map: impl Fn(&str) -> Option<String>,
    ) -> Result<super::LoadReport, ParamError> {
        let tensors = crate::autograd::pth::read_pth_tensors(path)?;
        self.load_tensors(tensors, strict, &path.display().to_string(), map)
    }

    /// Saves every parameter and buffer (no metadata) to a safetensors file.
    pub fn save_safetensors(&self, path: &Path) -> Result<(), ParamError> {
        write_safetensors(path, &self.state_dict(), &BTreeMap::new())
    }
}
