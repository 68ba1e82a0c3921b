//! KITTI 2015 flow as a 3-channel 16-bit PNG (`flow_occ/NNNNNN_10.png`).
//!
//! File channel order R = u, G = v, B = valid. Decoding (devkit `io_flow.h`, RAFT
//! `readFlowKITTI`): `u = (R - 2^15) / 64`, `v = (G - 2^15) / 64`, `valid = B > 0`.
//! Invalid pixels keep their decoded values (the devkit stores 0, i.e. -512 px), as RAFT does;
//! consumers multiply by `valid`. The `image` crate returns the file's RGB order, so no BGR
//! reversal is needed here (OpenCV users reverse with `[..., ::-1]`).

use super::image::{decode_compressed, Samples};
use super::{format_err, read_bytes, write_bytes, FormatError, Result};
use ::image::codecs::png::PngEncoder;
use ::image::{ExtendedColorType, ImageEncoder};
use ndarray::{Array2, Array3, ArrayView2, ArrayView3};
use std::path::Path;

/// Decodes a KITTI flow PNG into flow `[H, W, 2]` and validity `[H, W]`.
pub fn decode_kitti_flow(
    bytes: &[u8],
) -> std::result::Result<(Array3<f32>, Array2<bool>), FormatError> {
    let d = decode_compressed(bytes)?;
    let samples = match d.samples {
        Samples::U16(s) if d.channels == 3 => s,
        Samples::U16(_) => {
            return Err(format!(
                "KITTI flow PNG must be 16-bit RGB, this one has {} channels",
                d.channels
            ))
        }
        Samples::U8(_) => {
            return Err(format!(
                "KITTI flow PNG must be 16-bit RGB, this one is 8-bit with {} channels",
                d.channels
            ))
        }
    };
    let (h, w) = (d.height, d.width);
    let mut flow = Array3::<f32>::zeros((h, w, 2));
    let mut valid = Array2::<bool>::from_elem((h, w), false);
    for (i, px) in samples.chunks_exact(3).enumerate() {
        let (y, x) = (i / w, i % w);
        flow[[y, x, 0]] = (f32::from(px[0]) - 32768.0) / 64.0;
        flow[[y, x, 1]] = (f32::from(px[1]) - 32768.0) / 64.0;
        valid[[y, x]] = px[2] > 0;
    }
    Ok((flow, valid))
}

/// The devkit's quantization: `(uint16) clamp(64 * f + 2^15, 0, 65535)`, truncating.
fn quantize(f: f32) -> u16 {
    (64.0 * f + 32768.0).clamp(0.0, 65535.0) as u16
}

/// Encodes flow `[H, W, 2]` and validity `[H, W]` as a KITTI flow PNG, as the devkit's
/// `writeFlowField` does: valid pixels store `quantize(u), quantize(v), 1` (truncating, so a
/// round trip loses up to 1/64 px toward -inf), invalid pixels store `0, 0, 0`.
pub fn encode_kitti_flow(
    flow: &ArrayView3<f32>,
    valid: &ArrayView2<bool>,
) -> std::result::Result<Vec<u8>, FormatError> {
    let (h, w, c) = flow.dim();
    if c != 2 {
        return Err(format!("flow must be [H, W, 2], got [{h}, {w}, {c}]"));
    }
    if valid.dim() != (h, w) {
        return Err(format!(
            "validity {:?} does not match flow [{h}, {w}]",
            valid.dim()
        ));
    }
    if h == 0 || w == 0 || h > u32::MAX as usize || w > u32::MAX as usize {
        return Err(format!("flow size {w}x{h} not storable"));
    }
    let mut samples: Vec<u16> = Vec::with_capacity(h * w * 3);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (flow[[y, x, 0]], flow[[y, x, 1]]);
            if !valid[[y, x]] {
                samples.extend_from_slice(&[0, 0, 0]);
            } else if !(u.is_finite() && v.is_finite()) {
                return Err(format!(
                    "non-finite flow ({u}, {v}) at valid pixel ({x}, {y})"
                ));
            } else {
                samples.extend_from_slice(&[quantize(u), quantize(v), 1]);
            }
        }
    }
    // `PngEncoder` takes 16-bit samples in native byte order and writes them big-endian.
    let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_ne_bytes()).collect();
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(&bytes, w as u32, h as u32, ExtendedColorType::Rgb16)
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    Ok(out)
}

/// Reads a KITTI flow PNG: flow `[H, W, 2]` and validity `[H, W]`.
pub fn read_kitti_flow(path: &Path) -> Result<(Array3<f32>, Array2<bool>)> {
    let bytes = read_bytes(path)?;
    decode_kitti_flow(&bytes).map_err(|p| format_err(path, p))
}

/// Writes a KITTI flow PNG (devkit quantization, see [`encode_kitti_flow`]).
pub fn write_kitti_flow(
    path: &Path,
    flow: &ArrayView3<f32>,
    valid: &ArrayView2<bool>,
) -> Result<()> {
    let bytes = encode_kitti_flow(flow, valid).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::temp_path;
    use super::*;
    use ndarray::array;

    #[test]
    fn round_trip_is_exact_on_the_1_64_grid_and_invalid_pixels_store_zero() {
        let flow = Array3::from_shape_fn((3, 4, 2), |(y, x, c)| {
            ((y * 4 + x) as f32 * 37.0 - 200.0 + c as f32 * 13.0) / 64.0
        });
        let mut valid = Array2::from_elem((3, 4), true);
        valid[[2, 1]] = false;
        let path = temp_path("round_trip_kitti.png");
        write_kitti_flow(&path, &flow.view(), &valid.view()).unwrap();
        let (back, back_valid) = read_kitti_flow(&path).unwrap();
        assert_eq!(back_valid, valid);
        for ((y, x, c), &f) in flow.indexed_iter() {
            let expected = if valid[[y, x]] { f } else { -512.0 };
            assert_eq!(back[[y, x, c]], expected, "at ({y}, {x}, {c})");
        }
    }

    #[test]
    fn writer_truncates_and_clamps_as_the_devkit() {
        // 64 * 0.01 + 32768 = 32768.64 -> 32768 (0 px); -0.01 -> 32767.36 -> 32767 (-1/64 px);
        // 1000 px clamps to 65535 (511.984375 px); -1000 px clamps to 0 (-512 px).
        let flow = array![[[0.01f32, -0.01], [1000.0, -1000.0]]];
        let valid = array![[true, true]];
        let bytes = encode_kitti_flow(&flow.view(), &valid.view()).unwrap();
        let (back, _) = decode_kitti_flow(&bytes).unwrap();
        assert_eq!(
            back,
            array![[[0.0f32, -1.0 / 64.0], [32767.0 / 64.0, -512.0]]]
        );
    }

    #[test]
    fn rejects_8_bit_pngs_bad_shapes_and_non_finite_flow() {
        let rgb = Array3::<u8>::zeros((2, 2, 3));
        let path = temp_path("eight_bit.png");
        super::super::write_png_rgb(&path, &rgb.view()).unwrap();
        let err = read_kitti_flow(&path).unwrap_err().to_string();
        assert!(
            err.contains("eight_bit.png") && err.contains("16-bit RGB"),
            "{err}"
        );

        let flow = Array3::<f32>::zeros((2, 2, 2));
        let valid = Array2::from_elem((2, 3), true);
        assert!(encode_kitti_flow(&flow.view(), &valid.view())
            .unwrap_err()
            .contains("match"));
        let mut nan = flow.clone();
        nan[[1, 0, 1]] = f32::NAN;
        let valid = Array2::from_elem((2, 2), true);
        assert!(encode_kitti_flow(&nan.view(), &valid.view())
            .unwrap_err()
            .contains("(0, 1)"));
        let good = encode_kitti_flow(&flow.view(), &valid.view()).unwrap();
        assert!(decode_kitti_flow(&good[..good.len() - 20]).is_err());
    }
}
