//! The values a restricted unpickler builds: plain data, the allowed globals, storages and
//! tensors (as strided views of storages), and inert placeholders for foreign objects.

use std::cell::RefCell;
use std::rc::Rc;

/// Element type of a storage, from its `torch.<Type>Storage` global.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageDtype {
    F32,
    F64,
    F16,
    BF16,
    I64,
    I32,
    U8,
    Bool,
}

impl StorageDtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            StorageDtype::F64 | StorageDtype::I64 => 8,
            StorageDtype::F32 | StorageDtype::I32 => 4,
            StorageDtype::F16 | StorageDtype::BF16 => 2,
            StorageDtype::U8 | StorageDtype::Bool => 1,
        }
    }
}

/// The only Python objects a checkpoint may import.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Global {
    OrderedDict,
    RebuildTensorV2,
    RebuildParameter,
    Storage(StorageDtype),
    Device,
}

impl Global {
    pub(crate) fn resolve(module: &str, name: &str) -> Option<Global> {
        use StorageDtype::*;
        Some(match (module, name) {
            ("collections", "OrderedDict") => Global::OrderedDict,
            ("torch._utils", "_rebuild_tensor_v2") => Global::RebuildTensorV2,
            ("torch._utils", "_rebuild_parameter") => Global::RebuildParameter,
            ("torch", "device") => Global::Device,
            ("torch", "FloatStorage") => Global::Storage(F32),
            ("torch", "DoubleStorage") => Global::Storage(F64),
            ("torch", "HalfStorage") => Global::Storage(F16),
            ("torch", "BFloat16Storage") => Global::Storage(BF16),
            ("torch", "LongStorage") => Global::Storage(I64),
            ("torch", "IntStorage") => Global::Storage(I32),
            ("torch", "ByteStorage") => Global::Storage(U8),
            ("torch", "BoolStorage") => Global::Storage(Bool),
            _ => return None,
        })
    }
}

/// A storage reference: which archive entry holds its bytes and how many elements it has.
#[derive(Debug, Clone, PartialEq)]
pub struct StorageRef {
    pub dtype: StorageDtype,
    pub key: String,
    pub numel: usize,
}

/// A tensor as `_rebuild_tensor_v2` describes it: a strided view of a storage.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorRef {
    pub storage: StorageRef,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
}

/// A value on the pickle machine's stack.
#[derive(Debug, Clone)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Rc<Vec<Value>>),
    List(Rc<RefCell<Vec<Value>>>),
    Dict(Rc<RefCell<Vec<(Value, Value)>>>),
    Global(Global),
    Storage(StorageRef),
    Tensor(Rc<TensorRef>),
    /// An object of a class outside the allowed list, read but never constructed (only in
    /// lenient mode): the global's `module.name`.
    Foreign(Rc<str>),
    /// The stack marker of `MARK`.
    Mark,
}

/// Why a pickle was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PickleError {
    /// A global outside the allowed list, as `module.name`.
    Forbidden(String),
    /// Anything else, with the byte offset of the opcode.
    Malformed { at: usize, message: String },
}

impl StorageRef {
    /// Reads `('storage', <Type>Storage, key, location, numel)`, the persistent id of
    /// `torch.save`; the legacy format adds a sixth field, `None` unless the storage is a view
    /// of another (not supported).
    pub(crate) fn from_persistent_id(pid: &[Value]) -> Option<StorageRef> {
        match pid {
            [Value::Str(kind), Value::Global(Global::Storage(dtype)), Value::Str(key), _, Value::Int(numel), rest @ ..]
                if kind == "storage" && *numel >= 0 && matches!(rest, [] | [Value::None]) =>
            {
                Some(StorageRef {
                    dtype: *dtype,
                    key: key.clone(),
                    numel: *numel as usize,
                })
            }
            _ => None,
        }
    }
}

impl Global {
    /// What "calling" an allowed global builds, as plain data (`REDUCE`):
    /// `OrderedDict()` -> an empty dict, `torch.device("cpu")` -> its string,
    /// `_rebuild_parameter(tensor, requires_grad, hooks)` -> the tensor,
    /// `_rebuild_tensor_v2(storage, offset, size, stride, ...)` -> a strided view.
    pub(crate) fn call(self, args: &[Value]) -> Result<Value, String> {
        match (self, args) {
            (Global::OrderedDict, []) => Ok(Value::Dict(Rc::default())),
            (Global::Device, [Value::Str(s), ..]) => Ok(Value::Str(s.clone())),
            (Global::RebuildParameter, [t @ Value::Tensor(_), ..]) => Ok(t.clone()),
            (Global::RebuildTensorV2, [Value::Storage(s), Value::Int(off), size, stride, ..]) => {
                let (Some(shape), Some(stride)) = (ints(size), ints(stride)) else {
                    return Err("tensor size or stride is not a tuple of non-negative ints".into());
                };
                if shape.len() != stride.len() || *off < 0 {
                    return Err("tensor size, stride and offset disagree".into());
                }
                Ok(Value::Tensor(Rc::new(TensorRef {
                    storage: s.clone(),
                    offset: *off as usize,
                    shape,
                    stride,
                })))
            }
            (g, _) => Err(format!("unexpected arguments to {g:?}")),
        }
    }
}

fn ints(v: &Value) -> Option<Vec<usize>> {
    let Value::Tuple(t) = v else { return None };
    t.iter()
        .map(|x| match x {
            Value::Int(i) if *i >= 0 => Some(*i as usize),
            _ => None,
        })
        .collect()
}
