//! Binary Netpbm images, parsed by hand: PPM `P6` (RGB, the FlyingChairs frames) and PGM `P5`
//! (gray, promoted to RGB). Header: tag, whitespace, width, height, maxval (decimal, separated
//! by whitespace, `#` comments allowed), then exactly one whitespace byte and `W·H·C` samples,
//! nothing after them. maxval must be 1..=255 (16-bit Netpbm is rejected).

use super::{check_payload, format_err, to_rgb, write_bytes, FormatError, Result};
use ndarray::{Array3, ArrayView3};
use std::path::Path;

/// Skips whitespace and `#` comments (to end of line) in a Netpbm header, then reads one
/// unsigned decimal token. Returns the value and the bytes after it.
fn pnm_number<'a>(
    mut rest: &'a [u8],
    what: &str,
) -> std::result::Result<(u64, &'a [u8]), FormatError> {
    loop {
        match rest.first() {
            Some(b) if b.is_ascii_whitespace() => rest = &rest[1..],
            Some(b'#') => {
                let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
                rest = &rest[end..];
            }
            _ => break,
        }
    }
    let digits = rest.iter().take_while(|b| b.is_ascii_digit()).count();
    if digits == 0 {
        return Err(format!("PPM header: missing {what}"));
    }
    if digits > 9 {
        return Err(format!("PPM header: implausible {what} ({digits} digits)"));
    }
    let value = std::str::from_utf8(&rest[..digits])
        .ok()
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| format!("PPM header: bad {what}"))?;
    Ok((value, &rest[digits..]))
}

/// Decodes binary PPM (P6, RGB) or PGM (P5, gray, promoted) with maxval <= 255 into `[H, W, 3]`.
/// Samples are rescaled to 0..=255 when maxval < 255 (rounded to nearest).
pub fn decode_pnm(bytes: &[u8]) -> std::result::Result<Array3<u8>, FormatError> {
    let channels = match bytes.get(..2) {
        Some(b"P6") => 3,
        Some(b"P5") => 1,
        _ => return Err("wrong tag (expected binary PPM \"P6\" or PGM \"P5\")".into()),
    };
    let rest = &bytes[2..];
    if !rest
        .first()
        .is_some_and(|b| b.is_ascii_whitespace() || *b == b'#')
    {
        return Err("PPM header: no whitespace after the tag".into());
    }
    let (width, rest) = pnm_number(rest, "width")?;
    let (height, rest) = pnm_number(rest, "height")?;
    let (maxval, rest) = pnm_number(rest, "maxval")?;
    if maxval > 255 {
        return Err(format!(
            "16-bit PPM (maxval {maxval}); only 8-bit images are supported"
        ));
    }
    if maxval == 0 {
        return Err("PPM header: maxval 0".into());
    }
    // Exactly one whitespace byte separates the header from the samples.
    let data = match rest.split_first() {
        Some((b, data)) if b.is_ascii_whitespace() => data,
        _ => return Err("PPM header: no single whitespace before the samples".into()),
    };
    check_payload(width, height, channels, data.len())?;
    if let Some(bad) = data.iter().find(|&&v| u64::from(v) > maxval) {
        return Err(format!("sample {bad} exceeds maxval {maxval}"));
    }
    let scale = |v: u8| ((u64::from(v) * 255 + maxval / 2) / maxval) as u8;
    let samples: Vec<u8> = if maxval == 255 {
        data.to_vec()
    } else {
        data.iter().map(|&v| scale(v)).collect()
    };
    let (h, w) = (height as usize, width as usize);
    to_rgb(h, w, channels as usize, samples)
}

/// Encodes `[H, W, 3]` u8 as binary PPM (P6, maxval 255), the FlyingChairs frame format.
pub fn encode_ppm(image: &ArrayView3<u8>) -> std::result::Result<Vec<u8>, FormatError> {
    let (h, w, c) = image.dim();
    if c != 3 || h == 0 || w == 0 {
        return Err(format!(
            "PPM image must be non-empty [H, W, 3], got [{h}, {w}, {c}]"
        ));
    }
    let mut out = format!("P6\n{w} {h}\n255\n").into_bytes();
    out.extend(image.iter().copied());
    Ok(out)
}

/// Writes `[H, W, 3]` u8 as a binary PPM (P6) file.
pub fn write_ppm(path: &Path, image: &ArrayView3<u8>) -> Result<()> {
    let bytes = encode_ppm(image).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::super::read_rgb;
    use super::super::test_util::temp_path;
    use super::*;
    use ndarray::array;

    fn gradient(h: usize, w: usize) -> Array3<u8> {
        Array3::from_shape_fn((h, w, 3), |(y, x, c)| (y * 40 + x * 7 + c * 90) as u8)
    }

    #[test]
    fn ppm_round_trip_and_p5_promotion() {
        let image = gradient(3, 5);
        let path = temp_path("round_trip.ppm");
        write_ppm(&path, &image.view()).unwrap();
        assert_eq!(read_rgb(&path).unwrap(), image);
        let pgm = b"P5 # a comment\n2 1\n255\n\x07\xF0";
        assert_eq!(
            decode_pnm(pgm).unwrap(),
            array![[[7u8, 7, 7], [240, 240, 240]]]
        );
    }

    #[test]
    fn ppm_maxval_below_255_is_rescaled_and_above_255_rejected() {
        let ppm = b"P6\n1 1\n15\n\x00\x0F\x08";
        // 8 * 255 / 15 = 136.
        assert_eq!(decode_pnm(ppm).unwrap(), array![[[0u8, 255, 136]]]);
        assert!(decode_pnm(b"P6\n1 1\n15\n\x00\x10\x08")
            .unwrap_err()
            .contains("exceeds"));
        let err = decode_pnm(b"P6\n1 1\n65535\n\0\0\0\0\0\0").unwrap_err();
        assert!(err.contains("16-bit"), "{err}");
    }

    #[test]
    fn ppm_rejects_wrong_tag_truncation_trailing_bytes_and_lying_dims() {
        let good = encode_ppm(&gradient(2, 2).view()).unwrap();
        assert!(decode_pnm(b"P3\n1 1\n255\n0 0 0")
            .unwrap_err()
            .contains("wrong tag"));
        assert!(decode_pnm(&good[..good.len() - 1])
            .unwrap_err()
            .contains("truncated"));
        let mut trailing = good.clone();
        trailing.push(b'\n');
        assert!(decode_pnm(&trailing).unwrap_err().contains("trailing"));
        let err = decode_pnm(b"P6\n999999999 999999999\n255\n\0\0\0").unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        assert!(decode_pnm(b"P6\n2 2\n255")
            .unwrap_err()
            .contains("whitespace"));
        assert!(decode_pnm(b"P6\n2\n").unwrap_err().contains("height"));
    }
}
