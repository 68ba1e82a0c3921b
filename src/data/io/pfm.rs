//! Portable Float Map (`.pfm`), as FlyingThings3D stores its flow.
//!
//! Header: `PF` (3 channels) or `Pf` (1 channel), whitespace, `W H`, whitespace, the scale, and
//! exactly one whitespace byte (normally `\n`). A negative scale means little-endian f32, a
//! positive one big-endian; its magnitude carries no meaning here. Rows are stored
//! **bottom-to-top**, pixels interleaved. FlyingThings3D's flow is `PF` with (u, v, 0).

use super::{check_payload, format_err, read_bytes, write_bytes, FormatError, Result};
use ndarray::{s, Array3, ArrayView3};
use std::path::Path;

/// Largest width or height accepted in a header.
const MAX_DIM: u64 = 1 << 20;

/// Splits one whitespace-terminated ASCII token off the front of `rest`: returns the token and
/// the bytes after its single terminating whitespace byte. Leading whitespace is skipped only
/// when `skip_leading`.
fn token<'a>(
    rest: &'a [u8],
    what: &str,
    skip_leading: bool,
) -> std::result::Result<(&'a str, &'a [u8]), FormatError> {
    let start = if skip_leading {
        rest.iter()
            .position(|b| !b.is_ascii_whitespace())
            .unwrap_or(rest.len())
    } else {
        0
    };
    let rest = &rest[start..];
    let end = rest
        .iter()
        .take(32)
        .position(|b| b.is_ascii_whitespace())
        .ok_or_else(|| format!("truncated or malformed header: no whitespace after the {what}"))?;
    let text =
        std::str::from_utf8(&rest[..end]).map_err(|_| format!("non-ASCII {what} in the header"))?;
    if text.is_empty() {
        return Err(format!("missing {what} in the header"));
    }
    Ok((text, &rest[end + 1..]))
}

/// Decodes the bytes of a `.pfm` file into `[H, W, C]` (C = 3 for `PF`, 1 for `Pf`), top row
/// first.
pub fn decode_pfm(bytes: &[u8]) -> std::result::Result<Array3<f32>, FormatError> {
    let (magic, rest) = token(bytes, "magic", false)?;
    let channels: u64 = match magic {
        "PF" => 3,
        "Pf" => 1,
        other => return Err(format!("wrong tag {other:?} (expected \"PF\" or \"Pf\")")),
    };
    let parse_dim = |t: &str, what: &str| -> std::result::Result<u64, FormatError> {
        let v: u64 = t
            .parse()
            .map_err(|_| format!("{what} {t:?} is not a positive integer"))?;
        if v == 0 || v > MAX_DIM {
            return Err(format!("implausible {what} {v} (1..={MAX_DIM})"));
        }
        Ok(v)
    };
    let (w_text, rest) = token(rest, "width", true)?;
    let width = parse_dim(w_text, "width")?;
    let (h_text, rest) = token(rest, "height", true)?;
    let height = parse_dim(h_text, "height")?;
    let (scale_text, data) = token(rest, "scale", true)?;
    let scale: f32 = scale_text
        .parse()
        .map_err(|_| format!("scale {scale_text:?} is not a number"))?;
    if !scale.is_finite() || scale == 0.0 {
        return Err(format!("scale {scale} must be finite and non-zero"));
    }
    check_payload(width, height, 4 * channels, data.len())?;
    let little_endian = scale < 0.0;
    let values: Vec<f32> = data
        .chunks_exact(4)
        .map(|c| {
            let b = [c[0], c[1], c[2], c[3]];
            if little_endian {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            }
        })
        .collect();
    let (h, w, c) = (height as usize, width as usize, channels as usize);
    let bottom_up = Array3::from_shape_vec((h, w, c), values).map_err(|e| e.to_string())?;
    Ok(bottom_up.slice(s![..;-1, .., ..]).to_owned())
}

/// Encodes `[H, W, C]` (C = 1 or 3, top row first) as little-endian PFM (scale -1).
pub fn encode_pfm(image: &ArrayView3<f32>) -> std::result::Result<Vec<u8>, FormatError> {
    let (h, w, c) = image.dim();
    let magic = match c {
        3 => "PF",
        1 => "Pf",
        _ => return Err(format!("PFM stores 1 or 3 channels, got [{h}, {w}, {c}]")),
    };
    if h == 0 || w == 0 || h as u64 > MAX_DIM || w as u64 > MAX_DIM {
        return Err(format!("image size {w}x{h} not storable (1..={MAX_DIM})"));
    }
    let mut out = format!("{magic}\n{w} {h}\n-1.0\n").into_bytes();
    out.reserve(4 * h * w * c);
    for value in image.slice(s![..;-1, .., ..]).iter() {
        out.extend_from_slice(&value.to_le_bytes());
    }
    Ok(out)
}

/// Reads a `.pfm` file into `[H, W, C]`, top row first.
pub fn read_pfm(path: &Path) -> Result<Array3<f32>> {
    let bytes = read_bytes(path)?;
    decode_pfm(&bytes).map_err(|p| format_err(path, p))
}

/// Reads a FlyingThings3D flow `.pfm` (3 channels) and keeps (u, v): `[H, W, 2]`.
pub fn read_pfm_flow(path: &Path) -> Result<Array3<f32>> {
    let image = read_pfm(path)?;
    if image.dim().2 != 3 {
        return Err(format_err(
            path,
            "flow PFM must have 3 channels (PF), this one has 1 (Pf)".to_string(),
        ));
    }
    Ok(image.slice(s![.., .., 0..2]).to_owned())
}

/// Writes `[H, W, C]` (C = 1 or 3) as a little-endian `.pfm` file.
pub fn write_pfm(path: &Path, image: &ArrayView3<f32>) -> Result<()> {
    let bytes = encode_pfm(image).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::temp_path;
    use super::*;
    use ndarray::array;

    #[test]
    fn big_endian_rows_are_stored_bottom_to_top() {
        // Positive scale = big-endian. Stored first: the bottom row (y = 1).
        let mut b = b"PF\n1 2\n1.0\n".to_vec();
        for v in [10.0f32, 11.0, 12.0, 20.0, 21.0, 22.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        let image = decode_pfm(&b).unwrap();
        assert_eq!(image, array![[[20.0f32, 21.0, 22.0]], [[10.0, 11.0, 12.0]]]);
    }

    #[test]
    fn little_endian_single_channel_with_multi_space_header() {
        let mut b = b"Pf\n2  1\n-0.5\n".to_vec();
        for v in [1.5f32, -2.5] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(decode_pfm(&b).unwrap(), array![[[1.5f32], [-2.5]]]);
    }

    #[test]
    fn round_trips_and_flow_keeps_u_v() {
        let image = Array3::from_shape_fn((4, 3, 3), |(y, x, c)| (y * 9 + x * 3 + c) as f32 - 0.25);
        let path = temp_path("round_trip.pfm");
        write_pfm(&path, &image.view()).unwrap();
        assert_eq!(read_pfm(&path).unwrap(), image);
        let flow = read_pfm_flow(&path).unwrap();
        assert_eq!(flow, image.slice(s![.., .., 0..2]));
        let gray = Array3::from_shape_fn((2, 5, 1), |(y, x, _)| (y * 5 + x) as f32);
        assert_eq!(
            decode_pfm(&encode_pfm(&gray.view()).unwrap()).unwrap(),
            gray
        );
        write_pfm(&path, &gray.view()).unwrap();
        let err = read_pfm_flow(&path).unwrap_err().to_string();
        assert!(
            err.contains("round_trip.pfm") && err.contains("3 channels"),
            "{err}"
        );
    }

    #[test]
    fn rejects_malformed_headers_truncation_and_trailing_bytes() {
        let good = encode_pfm(&Array3::<f32>::zeros((2, 2, 3)).view()).unwrap();
        assert!(decode_pfm(&good[..good.len() - 4])
            .unwrap_err()
            .contains("truncated"));
        let mut trailing = good.clone();
        trailing.extend_from_slice(b"\n");
        assert!(decode_pfm(&trailing).unwrap_err().contains("trailing"));
        let cases: [(&[u8], &str); 7] = [
            (b"P7\n2 2\n-1\n", "wrong tag"),
            (b"PF\n2 x\n-1\n", "height"),
            (b"PF\n0 2\n-1\n", "implausible"),
            (b"PF\n2 2\n0\n", "non-zero"),
            (b"PF\n2 2\nnan\n", "finite"),
            (b"PF\n2 2\n-1", "no whitespace"),
            (b"PF\n1048576 1048576\n-1\n", "truncated"),
        ];
        for (bytes, expected) in cases {
            let err = decode_pfm(bytes).unwrap_err();
            assert!(
                err.contains(expected),
                "{:?}: {err}",
                String::from_utf8_lossy(bytes)
            );
        }
    }
}
