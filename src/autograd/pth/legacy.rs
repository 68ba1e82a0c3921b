//! The legacy `torch.save` format (PyTorch < 1.6, or `_use_new_zipfile_serialization=False`):
//! five pickles and the raw storages, one after the other in one stream:
//!
//! ```text
//! pickle(MAGIC 0x1950a86a20f9469cfc6c)  pickle(1001)  pickle(sys_info)
//! pickle(obj, persistent ids ('storage', type, key, location, numel, None))
//! pickle(sorted storage keys)
//! for each key: numel as little-endian u64, then numel elements of raw bytes
//! ```

use std::collections::HashMap;
use std::ops::Range;

use super::pickle::{unpickle_at, PickleError, Value};

/// `pickle.dumps(0x1950a86a20f9469cfc6c, protocol=2)`: how every legacy file starts.
const MAGIC: [u8; 15] = [
    0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19, b'.',
];

/// Whether `data` is a legacy checkpoint.
pub fn is_legacy(data: &[u8]) -> bool {
    data.starts_with(&MAGIC)
}

/// The pickled object and the byte range of each storage, by key.
pub fn read(
    data: &[u8],
    lenient: bool,
) -> Result<(Value, HashMap<String, Range<usize>>), PickleError> {
    let bad = |at: usize, message: String| PickleError::Malformed { at, message };
    let version = unpickle_at(data, MAGIC.len(), false)?;
    if !matches!(version.value, Value::Int(1001)) {
        return Err(bad(MAGIC.len(), "unknown legacy protocol version".into()));
    }
    let sys_info = unpickle_at(data, version.end, false)?;
    let main = unpickle_at(data, sys_info.end, lenient)?;
    let keys = unpickle_at(data, main.end, false)?;
    let Value::List(keys_list) = &keys.value else {
        return Err(bad(main.end, "storage keys are not a list".into()));
    };
    let mut at = keys.end;
    let mut ranges = HashMap::new();
    for key in keys_list.borrow().iter() {
        let Value::Str(key) = key else {
            return Err(bad(main.end, "a storage key is not a string".into()));
        };
        let dtype = main
            .storages
            .get(key)
            .ok_or_else(|| bad(main.end, format!("storage `{key}` is not used")))?;
        let numel = data
            .get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .ok_or_else(|| bad(at, format!("truncated before storage `{key}`")))?;
        let len = usize::try_from(numel)
            .ok()
            .and_then(|n| n.checked_mul(dtype.size()))
            .filter(|&len| len <= data.len() - (at + 8))
            .ok_or_else(|| bad(at, format!("storage `{key}` runs past the end of the file")))?;
        ranges.insert(key.clone(), at + 8..at + 8 + len);
        at += 8 + len;
    }
    Ok((main.value, ranges))
}
