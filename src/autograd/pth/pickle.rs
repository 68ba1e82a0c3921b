//! A restricted unpickler: enough of Python's pickle machine (protocols 2 to 4) to rebuild a
//! PyTorch state_dict, and nothing that runs code.
//!
//! A pickle is a program for a stack machine; `GLOBAL` imports any Python object and `REDUCE`
//! calls it, which is how a malicious checkpoint runs `os.system`. Here `GLOBAL` resolves only
//! the names in [`Global`] (`collections.OrderedDict`, `torch._utils._rebuild_tensor_v2`,
//! `torch._utils._rebuild_parameter`, the typed storages, `torch.device`); any other global is
//! an error naming it. `REDUCE` "calls" these by building plain values, never by executing.
//! In lenient mode a foreign global is not an error but an inert [`Value::Foreign`]
//! placeholder (calling or building it yields another placeholder): still nothing runs, and
//! such objects can never become tensors. This reads training checkpoints that also pickle,
//! say, a scheduler object next to the state_dict.
//! Storages arrive through `BINPERSID` as `('storage', <type>, key, location, numel)`, the
//! `persistent_id` of `torch.save`; their bytes live in the archive's `data/<key>` entries.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

pub use super::value::*;

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    /// Byte offset of the opcode being run (for messages).
    op_at: usize,
    stack: Vec<Value>,
    memo: HashMap<u32, Value>,
    /// Foreign globals become placeholders instead of errors.
    lenient: bool,
    /// Every storage the persistent ids named, by key.
    storages: HashMap<String, StorageDtype>,
}

/// The result of one pickle inside a longer byte stream.
pub struct Unpickled {
    pub value: Value,
    /// Offset just past the pickle's STOP.
    pub end: usize,
    /// The storages its persistent ids named, by key.
    pub storages: HashMap<String, StorageDtype>,
}

/// Runs a pickle and returns the object it builds; any foreign global is an error.
pub fn unpickle(data: &[u8]) -> Result<Value, PickleError> {
    unpickle_with(data, false)
}

/// As [`unpickle`]; with `lenient`, foreign objects become [`Value::Foreign`] placeholders.
pub fn unpickle_with(data: &[u8], lenient: bool) -> Result<Value, PickleError> {
    unpickle_at(data, 0, lenient).map(|u| u.value)
}

/// Runs the pickle that starts at `start` (several pickles follow each other in the legacy
/// `torch.save` format).
pub fn unpickle_at(data: &[u8], start: usize, lenient: bool) -> Result<Unpickled, PickleError> {
    let mut m = Machine {
        data,
        pos: start,
        op_at: start,
        stack: Vec::new(),
        memo: HashMap::new(),
        lenient,
        storages: HashMap::new(),
    };
    loop {
        m.op_at = m.pos;
        let op = m.take(1)?[0];
        if op == b'.' {
            let value = m.pop()?;
            return Ok(Unpickled {
                value,
                end: m.pos,
                storages: m.storages,
            });
        }
        m.step(op)?;
    }
}

impl Machine<'_> {
    fn err<T>(&self, message: impl Into<String>) -> Result<T, PickleError> {
        Err(PickleError::Malformed {
            at: self.op_at,
            message: message.into(),
        })
    }

    fn take(&mut self, n: usize) -> Result<&[u8], PickleError> {
        match self.pos.checked_add(n).filter(|&e| e <= self.data.len()) {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => self.err(format!("truncated: needs {n} more bytes")),
        }
    }

    fn le<const N: usize>(&mut self) -> Result<[u8; N], PickleError> {
        Ok(self.take(N)?.try_into().expect("N bytes"))
    }

    fn line(&mut self) -> Result<String, PickleError> {
        let rest = &self.data[self.pos..];
        let Some(n) = rest.iter().position(|&b| b == b'\n') else {
            return self.err("truncated: unterminated line");
        };
        let s = String::from_utf8_lossy(&rest[..n]).into_owned();
        self.pos += n + 1;
        Ok(s)
    }

    fn text(&mut self, n: usize) -> Result<Value, PickleError> {
        let bytes = self.take(n)?.to_vec();
        match String::from_utf8(bytes) {
            Ok(s) => Ok(Value::Str(s)),
            Err(_) => self.err("string is not UTF-8"),
        }
    }

    fn pop(&mut self) -> Result<Value, PickleError> {
        match self.stack.pop() {
            Some(Value::Mark) | None => self.err("stack underflow"),
            Some(v) => Ok(v),
        }
    }

    fn pop_mark(&mut self) -> Result<Vec<Value>, PickleError> {
        let Some(i) = self.stack.iter().rposition(|v| matches!(v, Value::Mark)) else {
            return self.err("no MARK on the stack");
        };
        let items = self.stack.split_off(i + 1);
        self.stack.pop();
        Ok(items)
    }

    fn top(&mut self) -> Result<&mut Value, PickleError> {
        if self.stack.is_empty() {
            return self.err("stack underflow");
        }
        Ok(self.stack.last_mut().expect("non-empty"))
    }

    fn push_global(&mut self, module: &str, name: &str) -> Result<(), PickleError> {
        match Global::resolve(module, name) {
            Some(g) => {
                self.stack.push(Value::Global(g));
                Ok(())
            }
            None if self.lenient => {
                self.stack
                    .push(Value::Foreign(format!("{module}.{name}").into()));
                Ok(())
            }
            None => Err(PickleError::Forbidden(format!("{module}.{name}"))),
        }
    }

    fn memo_put(&mut self, key: u32) -> Result<(), PickleError> {
        let v = self.top()?.clone();
        self.memo.insert(key, v);
        Ok(())
    }

    fn memo_get(&mut self, key: u32) -> Result<(), PickleError> {
        match self.memo.get(&key) {
            Some(v) => {
                let v = v.clone();
                self.stack.push(v);
                Ok(())
            }
            None => self.err(format!("memo key {key} is not set")),
        }
    }

    fn step(&mut self, op: u8) -> Result<(), PickleError> {
        let v = match op {
            0x80 => {
                let proto = self.take(1)?[0];
                if proto > 4 {
                    return self.err(format!("pickle protocol {proto} is not supported"));
                }
                return Ok(());
            }
            0x95 => {
                self.take(8)?; // FRAME: a length prefix, ignored.
                return Ok(());
            }
            b'(' => Value::Mark,
            b')' => Value::Tuple(Rc::new(Vec::new())),
            b']' => Value::List(Rc::default()),
            b'}' => Value::Dict(Rc::default()),
            b'N' => Value::None,
            0x88 => Value::Bool(true),
            0x89 => Value::Bool(false),
            b'K' => Value::Int(self.take(1)?[0] as i64),
            b'M' => Value::Int(u16::from_le_bytes(self.le()?) as i64),
            b'J' => Value::Int(i32::from_le_bytes(self.le()?) as i64),
            0x8a => {
                let n = self.take(1)?[0] as usize;
                let bytes = self.take(n)?;
                if n > 8 {
                    return self.err("LONG1 integer wider than 64 bits");
                }
                let fill = if bytes.last().is_some_and(|b| b & 0x80 != 0) {
                    0xff
                } else {
                    0
                };
                let mut b8 = [fill; 8];
                b8[..n].copy_from_slice(bytes);
                Value::Int(i64::from_le_bytes(b8))
            }
            b'G' => Value::Float(f64::from_be_bytes(self.le()?)),
            b'X' => {
                let n = u32::from_le_bytes(self.le()?) as usize;
                self.text(n)?
            }
            0x8c => {
                let n = self.take(1)?[0] as usize;
                self.text(n)?
            }
            b'T' => {
                let n = u32::from_le_bytes(self.le()?) as usize;
                self.text(n)?
            }
            b'U' => {
                let n = self.take(1)?[0] as usize;
                self.text(n)?
            }
            b'B' => {
                let n = u32::from_le_bytes(self.le()?) as usize;
                Value::Bytes(self.take(n)?.to_vec())
            }
            b'C' => {
                let n = self.take(1)?[0] as usize;
                Value::Bytes(self.take(n)?.to_vec())
            }
            b't' => Value::Tuple(Rc::new(self.pop_mark()?)),
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                if self.stack.len() < n
                    || self.stack[self.stack.len() - n..]
                        .iter()
                        .any(|v| matches!(v, Value::Mark))
                {
                    return self.err("stack underflow");
                }
                let items = self.stack.split_off(self.stack.len() - n);
                Value::Tuple(Rc::new(items))
            }
            b'l' => Value::List(Rc::new(RefCell::new(self.pop_mark()?))),
            b'd' => {
                let items = self.pop_mark()?;
                Value::Dict(Rc::new(RefCell::new(pairs(items))))
            }
            b'a' | b'e' => {
                let items = if op == b'a' {
                    vec![self.pop()?]
                } else {
                    self.pop_mark()?
                };
                match self.top()? {
                    Value::List(l) => l.borrow_mut().extend(items),
                    _ => return self.err("APPEND to a non-list"),
                }
                return Ok(());
            }
            b's' | b'u' => {
                let items = if op == b's' {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    vec![k, v]
                } else {
                    self.pop_mark()?
                };
                if items.len() % 2 != 0 {
                    return self.err("SETITEMS with an odd number of items");
                }
                match self.top()? {
                    Value::Dict(d) => d.borrow_mut().extend(pairs(items)),
                    _ => return self.err("SETITEM on a non-dict"),
                }
                return Ok(());
            }
            b'c' => {
                let module = self.line()?;
                let name = self.line()?;
                return self.push_global(&module, &name);
            }
            0x93 => {
                let (name, module) = (self.pop()?, self.pop()?);
                let (Value::Str(module), Value::Str(name)) = (module, name) else {
                    return self.err("STACK_GLOBAL needs two strings");
                };
                return self.push_global(&module, &name);
            }
            b'q' | b'r' | 0x94 => {
                let key = match op {
                    b'q' => self.take(1)?[0] as u32,
                    b'r' => u32::from_le_bytes(self.le()?),
                    _ => self.memo.len() as u32,
                };
                return self.memo_put(key);
            }
            b'h' | b'j' => {
                let key = match op {
                    b'h' => self.take(1)?[0] as u32,
                    _ => u32::from_le_bytes(self.le()?),
                };
                return self.memo_get(key);
            }
            b'0' => {
                self.pop()?;
                return Ok(());
            }
            b'1' => {
                self.pop_mark()?;
                return Ok(());
            }
            b'2' => self.top()?.clone(),
            b'Q' => {
                let pid = self.pop()?;
                self.persistent_load(pid)?
            }
            b'R' => {
                let args = self.pop()?;
                let f = self.pop()?;
                self.reduce(f, args)?
            }
            0x81 => {
                // NEWOBJ: `cls.__new__(cls, *args)`; only a foreign class can get here.
                self.pop()?;
                match self.pop()? {
                    f @ Value::Foreign(_) => f,
                    _ => return self.err("NEWOBJ of an allowed global"),
                }
            }
            b'b' => {
                // BUILD sets an object's state; only an OrderedDict's `_metadata` comes here.
                self.pop()?;
                return match self.top()? {
                    Value::Dict(_) | Value::Foreign(_) => Ok(()),
                    _ => self.err("BUILD on an object other than a dict"),
                };
            }
            _ => return self.err(format!("opcode 0x{op:02x} is not allowed")),
        };
        self.stack.push(v);
        Ok(())
    }

    fn persistent_load(&mut self, pid: Value) -> Result<Value, PickleError> {
        let Value::Tuple(t) = pid else {
            return self.err("persistent id is not a tuple");
        };
        let Some(storage) = StorageRef::from_persistent_id(&t) else {
            return self
                .err("persistent id is not ('storage', <Type>Storage, key, location, numel)");
        };
        self.storages.insert(storage.key.clone(), storage.dtype);
        Ok(Value::Storage(storage))
    }

    fn reduce(&self, f: Value, args: Value) -> Result<Value, PickleError> {
        match (f, args) {
            (Value::Foreign(name), _) => Ok(Value::Foreign(name)),
            (Value::Global(g), Value::Tuple(args)) => match g.call(&args) {
                Ok(v) => Ok(v),
                Err(e) => self.err(e),
            },
            _ => self.err("REDUCE of something that is not an allowed global with a tuple"),
        }
    }
}

fn pairs(items: Vec<Value>) -> Vec<(Value, Value)> {
    let mut it = items.into_iter();
    let mut out = Vec::new();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    out
}
