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
