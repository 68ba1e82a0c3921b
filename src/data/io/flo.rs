//! Middlebury `.flo` optical flow (FlyingChairs, Sintel).
//!
//! Layout (all little-endian): f32 tag `202021.25` (the ASCII bytes `PIEH`), i32 width W,
//! i32 height H, then `2·W·H` f32 with u and v interleaved per pixel, row-major. The file size
//! is exactly `12 + 8·W·H`. Values above [`UNKNOWN_FLOW_THRESH`] mark unknown flow; they are
//! kept as stored (RAFT and FocusFlow do not parse them: they derive validity with
//! [`dense_valid`]).

use super::{check_payload, format_err, read_bytes, write_bytes, FormatError, Result};
use ndarray::{Array2, Array3, ArrayView3, Axis};
use std::path::Path;

/// The tag, `b"PIEH"` read as a little-endian f32.
pub const FLO_TAG: f32 = 202021.25;

/// Middlebury's `UNKNOWN_FLOW_THRESH`: `|u|` or `|v|` above it means "unknown".
/// Writers conventionally store `1e10` there.
pub const UNKNOWN_FLOW_THRESH: f32 = 1e9;

/// Largest width or height a reader accepts (Middlebury's `readFlowFile` sanity check).
pub const MAX_DIM: i32 = 99_999;

/// RAFT's validity rule for dense flow (`datasets.py`): `|u| < 1000 && |v| < 1000`.
/// Unknown (`> 1e9`) and NaN flow come out invalid.
pub fn dense_valid(flow: &ArrayView3<f32>) -> Array2<bool> {
    flow.map_axis(Axis(2), |uv| {
        uv.iter().take(2).all(|c| c.abs() < 1000.0) && uv.len() >= 2
    })
}

/// Decodes the bytes of a `.flo` file into `[H, W, 2]`.
pub fn decode_flo(bytes: &[u8]) -> std::result::Result<Array3<f32>, FormatError> {
    if bytes.len() < 12 {
        return Err(format!(
            "truncated: {} bytes, a .flo header needs 12",
            bytes.len()
        ));
    }
    let word = |i: usize| [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
    let tag = f32::from_le_bytes(word(0));
    if tag != FLO_TAG {
        return Err(format!(
            "wrong tag {:?} (expected \"PIEH\" = {FLO_TAG})",
            String::from_utf8_lossy(&bytes[..4])
        ));
    }
    let width = i32::from_le_bytes(word(4));
    let height = i32::from_le_bytes(word(8));
    if !(1..=MAX_DIM).contains(&width) || !(1..=MAX_DIM).contains(&height) {
        return Err(format!(
            "implausible size {width}x{height} (W x H must be in 1..={MAX_DIM})"
        ));
    }
    let (w, h) = (width as usize, height as usize);
    check_payload(w as u64, h as u64, 8, bytes.len() - 12)?;
    let data: Vec<f32> = bytes[12..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Array3::from_shape_vec((h, w, 2), data).map_err(|e| e.to_string())
}

/// Encodes `[H, W, 2]` flow as `.flo` bytes.
pub fn encode_flo(flow: &ArrayView3<f32>) -> std::result::Result<Vec<u8>, FormatError> {
    let (h, w, c) = flow.dim();
    if c != 2 {
        return Err(format!("flow must be [H, W, 2], got [{h}, {w}, {c}]"));
    }
    let max = MAX_DIM as usize;
    if h == 0 || w == 0 || h > max || w > max {
        return Err(format!("flow size {w}x{h} not storable (1..={max})"));
    }
    let mut out = Vec::with_capacity(12 + 8 * w * h);
    out.extend_from_slice(&FLO_TAG.to_le_bytes());
    out.extend_from_slice(&(w as i32).to_le_bytes());
    out.extend_from_slice(&(h as i32).to_le_bytes());
    // `iter()` walks in logical row-major order whatever the memory layout: u, v per pixel.
    for value in flow.iter() {
        out.extend_from_slice(&value.to_le_bytes());
    }
    Ok(out)
}

/// Reads a `.flo` file into `[H, W, 2]` (u, v).
pub fn read_flo(path: &Path) -> Result<Array3<f32>> {
    let bytes = read_bytes(path)?;
    decode_flo(&bytes).map_err(|p| format_err(path, p))
}

/// Writes `[H, W, 2]` flow as a `.flo` file.
pub fn write_flo(path: &Path, flow: &ArrayView3<f32>) -> Result<()> {
    let bytes = encode_flo(flow).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::temp_path;
    use super::*;
    use ndarray::array;

    fn header(w: i32, h: i32) -> Vec<u8> {
        let mut b = b"PIEH".to_vec();
        b.extend_from_slice(&w.to_le_bytes());
        b.extend_from_slice(&h.to_le_bytes());
        b
    }

    #[test]
    fn tag_is_the_ascii_bytes_pieh() {
        assert_eq!(FLO_TAG.to_le_bytes(), *b"PIEH");
    }

    #[test]
    fn decodes_interleaved_row_major_u_v() {
        // W = 2, H = 1: u(0,0) v(0,0) u(1,0) v(1,0).
        let mut b = header(2, 1);
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(decode_flo(&b).unwrap(), array![[[1.0f32, 2.0], [3.0, 4.0]]]);
    }

    #[test]
    fn round_trip_is_bit_exact_and_keeps_unknown_flow() {
        let flow = Array3::from_shape_fn((3, 5, 2), |(y, x, c)| {
            if (y, x) == (1, 2) {
                1e10
            } else {
                (y as f32 - 1.3) * 7.1 + x as f32 * 0.37 - c as f32 * 11.5
            }
        });
        let path = temp_path("round_trip.flo");
        write_flo(&path, &flow.view()).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 12 + 8 * 15);
        let back = read_flo(&path).unwrap();
        assert_eq!(back, flow);
        let valid = dense_valid(&back.view());
        assert!(!valid[[1, 2]] && valid[[0, 0]]);
        assert!(back[[1, 2, 0]] > UNKNOWN_FLOW_THRESH);
        // A transposed (non-standard layout) view is written in logical order.
        let t = flow.clone().permuted_axes([1, 0, 2]);
        assert_eq!(decode_flo(&encode_flo(&t.view()).unwrap()).unwrap(), t);
    }

    #[test]
    fn rejects_wrong_tag_truncation_trailing_bytes_and_bad_dims() {
        let good = encode_flo(&Array3::<f32>::zeros((2, 3, 2)).view()).unwrap();
        let mut wrong_tag = good.clone();
        wrong_tag[0] = b'X';
        assert!(decode_flo(&wrong_tag).unwrap_err().contains("wrong tag"));
        assert!(decode_flo(&good[..good.len() - 1])
            .unwrap_err()
            .contains("truncated"));
        assert!(decode_flo(&good[..7]).unwrap_err().contains("truncated"));
        let mut trailing = good.clone();
        trailing.push(0);
        assert!(decode_flo(&trailing).unwrap_err().contains("trailing"));
        // Header claims 99999 x 99999 (80 GB) on a 12-byte file: rejected, nothing allocated.
        assert!(decode_flo(&header(99_999, 99_999))
            .unwrap_err()
            .contains("truncated"));
        for (w, h) in [(0, 3), (-1, 3), (3, 100_000)] {
            assert!(decode_flo(&header(w, h))
                .unwrap_err()
                .contains("implausible"));
        }
    }

    #[test]
    fn file_errors_name_the_file_and_writer_checks_shape() {
        let path = temp_path("bad_tag.flo");
        std::fs::write(&path, b"PIEX\x01\0\0\0\x01\0\0\0\0\0\0\0\0\0\0\0").unwrap();
        let err = read_flo(&path).unwrap_err().to_string();
        assert!(
            err.contains("bad_tag.flo") && err.contains("wrong tag"),
            "{err}"
        );
        let three = Array3::<f32>::zeros((2, 2, 3));
        assert!(write_flo(&path, &three.view())
            .unwrap_err()
            .to_string()
            .contains("[H, W, 2]"));
    }
}
