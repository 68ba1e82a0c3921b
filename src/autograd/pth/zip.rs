//! The part of the ZIP format that `torch.save` writes: stored (uncompressed) entries listed by
//! a central directory, with ZIP64 records (PyTorch always writes them). Every offset and size
//! read from the file is checked against the file's length before it is used.

use std::collections::HashMap;
use std::ops::Range;

/// Entry name -> byte range of its data in the archive.
pub type Entries = HashMap<String, Range<usize>>;

const EOCD_SIG: u32 = 0x0605_4b50;
const ZIP64_LOCATOR_SIG: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIG: u32 = 0x0606_4b50;
const CENTRAL_SIG: u32 = 0x0201_4b50;
const LOCAL_SIG: u32 = 0x0403_4b50;

/// Little-endian reads that fail instead of panicking past the end.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn slice(&self, at: usize, len: usize) -> Result<&[u8], String> {
        at.checked_add(len)
            .and_then(|end| self.0.get(at..end))
            .ok_or_else(|| format!("truncated: {len} bytes at offset {at} are past the end"))
    }
    fn u16(&self, at: usize) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.slice(at, 2)?.try_into().unwrap()))
    }
    fn u32(&self, at: usize) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.slice(at, 4)?.try_into().unwrap()))
    }
    fn u64(&self, at: usize) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.slice(at, 8)?.try_into().unwrap()))
    }
}

fn to_usize(x: u64) -> Result<usize, String> {
    usize::try_from(x).map_err(|_| format!("offset {x} does not fit in memory"))
}

/// Lists the entries of a ZIP archive held in memory.
pub fn entries(data: &[u8]) -> Result<Entries, String> {
    let b = Bytes(data);
    // The end-of-central-directory record: 22 bytes plus a comment of up to 64 KiB.
    let min_start = data.len().saturating_sub(22 + 0xffff);
    let eocd = (min_start..=data.len().saturating_sub(22))
        .rev()
        .find(|&i| b.u32(i) == Ok(EOCD_SIG))
        .ok_or("not a zip archive (no end-of-central-directory record)")?;
    let mut count = b.u16(eocd + 10)? as u64;
    let mut dir_size = b.u32(eocd + 12)? as u64;
    let mut dir_offset = b.u32(eocd + 16)? as u64;
    if count == 0xffff || dir_size == 0xffff_ffff || dir_offset == 0xffff_ffff {
        let loc = eocd.checked_sub(20).ok_or("truncated ZIP64 locator")?;
        if b.u32(loc)? != ZIP64_LOCATOR_SIG {
            return Err("missing ZIP64 end-of-central-directory locator".into());
        }
        let z = to_usize(b.u64(loc + 8)?)?;
        if b.u32(z)? != ZIP64_EOCD_SIG {
            return Err("bad ZIP64 end-of-central-directory record".into());
        }
        count = b.u64(z + 32)?;
        dir_size = b.u64(z + 40)?;
        dir_offset = b.u64(z + 48)?;
    }
    let start = to_usize(dir_offset)?;
    b.slice(start, to_usize(dir_size)?)?;
    let mut out = Entries::new();
    let mut at = start;
    for _ in 0..count {
        if b.u32(at)? != CENTRAL_SIG {
            return Err(format!("bad central directory entry at offset {at}"));
        }
        let method = b.u16(at + 10)?;
        let mut compressed = b.u32(at + 20)? as u64;
        let mut size = b.u32(at + 24)? as u64;
        let name_len = b.u16(at + 28)? as usize;
        let extra_len = b.u16(at + 30)? as usize;
        let comment_len = b.u16(at + 32)? as usize;
        let mut local = b.u32(at + 42)? as u64;
        let name = String::from_utf8_lossy(b.slice(at + 46, name_len)?).into_owned();
        let extra = b.slice(at + 46 + name_len, extra_len)?;
        read_zip64_extra(extra, &mut size, &mut compressed, &mut local)?;
        if method != 0 {
            return Err(format!(
                "entry `{name}` is compressed (method {method}); torch.save writes stored entries"
            ));
        }
        if compressed != size {
            return Err(format!("entry `{name}`: stored sizes disagree"));
        }
        let local = to_usize(local)?;
        if b.u32(local)? != LOCAL_SIG {
            return Err(format!(
                "entry `{name}`: bad local header at offset {local}"
            ));
        }
        let data_start = local + 30 + b.u16(local + 26)? as usize + b.u16(local + 28)? as usize;
        let len = to_usize(size)?;
        b.slice(data_start, len)
            .map_err(|e| format!("entry `{name}`: {e}"))?;
        out.insert(name, data_start..data_start + len);
        at += 46 + name_len + extra_len + comment_len;
    }
    Ok(out)
}

/// Replaces the 32-bit fields set to 0xffffffff by the 64-bit values of the ZIP64 extra
/// field (id 1), which lists them in the order: size, compressed size, local header offset.
fn read_zip64_extra(
    extra: &[u8],
    size: &mut u64,
    compressed: &mut u64,
    local: &mut u64,
) -> Result<(), String> {
    let b = Bytes(extra);
    let mut at = 0;
    while at + 4 <= extra.len() {
        let (id, len) = (b.u16(at)?, b.u16(at + 2)? as usize);
        if id == 1 {
            let mut field = at + 4;
            for v in [size, compressed, local] {
                if *v == 0xffff_ffff {
                    *v = b.u64(field)?;
                    field += 8;
                }
            }
            return Ok(());
        }
        at += 4 + len;
    }
    Ok(())
}
