//! 8-bit images: binary PPM/PGM (P6/P5, parsed in [`super::pnm`]) and PNG/JPEG (through the
//! `image` crate),
//! always returned as `[H, W, 3]` u8 RGB. Grayscale is promoted (R = G = B); an alpha channel
//! is dropped, as `cv2.imread(path, cv2.IMREAD_COLOR)` does. 16-bit images are rejected: they
//! are not frames (KITTI's 16-bit PNGs are flow, read by [`super::read_kitti_flow`]).
//!
//! The format is chosen from the file's first bytes, not its extension.

use super::{format_err, read_bytes, to_rgb, write_bytes, FormatError, Result};
use ::image::codecs::jpeg::JpegDecoder;
use ::image::codecs::png::{PngDecoder, PngEncoder};
use ::image::{ColorType, ExtendedColorType, ImageDecoder, ImageEncoder, Limits};
use ndarray::{Array3, ArrayView2, ArrayView3};
use std::io::Cursor;
use std::path::Path;

/// The 8-byte PNG signature.
const PNG_SIGNATURE: [u8; 8] = [137, 80, 78, 71, 13, 10, 26, 10];
/// The last 12 bytes of every PNG: an empty IEND chunk with its CRC.
const PNG_IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];

/// Upper bound on decoded bytes per file byte for PNG and JPEG. Deflate expands at most
/// ~1032:1 and a JPEG block costs at least 2 bits for 64 pixels (<= 512:1 with 4:2:0), so a
/// header announcing more than this is lying about the payload: it is rejected before the
/// decoder allocates the image.
const MAX_EXPANSION: u64 = 2048;
/// Absolute cap on a decoded image, 1 GiB.
const MAX_DECODED: u64 = 1 << 30;

/// Samples of a decoded PNG or JPEG, as stored (no colour conversion yet).
pub(crate) enum Samples {
    /// 8 bits per channel.
    U8(Vec<u8>),
    /// 16 bits per channel.
    U16(Vec<u16>),
}

/// A decoded PNG or JPEG: size, channel count (1 = gray, 2 = gray+alpha, 3 = RGB, 4 = RGBA)
/// and samples, row-major interleaved.
pub(crate) struct Decoded {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub samples: Samples,
}

/// Decodes a PNG or JPEG with the decoded size checked against the file size first, and
/// trailing bytes after IEND / EOI rejected.
pub(crate) fn decode_compressed(bytes: &[u8]) -> std::result::Result<Decoded, FormatError> {
    let mut limits = Limits::default();
    let budget = (bytes.len() as u64)
        .saturating_mul(MAX_EXPANSION)
        .saturating_add(1 << 16)
        .min(MAX_DECODED);
    limits.max_alloc = Some(budget);
    if bytes.starts_with(&PNG_SIGNATURE) {
        if !bytes.ends_with(&PNG_IEND) {
            return Err("PNG does not end with an IEND chunk (truncated or trailing bytes)".into());
        }
        let decoder = PngDecoder::with_limits(Cursor::new(bytes), limits)
            .map_err(|e| format!("invalid PNG: {e}"))?;
        read_decoder(decoder, budget, "PNG")
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        if !bytes.ends_with(&[0xFF, 0xD9]) {
            return Err(
                "JPEG does not end with an EOI marker (truncated or trailing bytes)".into(),
            );
        }
        let mut decoder =
            JpegDecoder::new(Cursor::new(bytes)).map_err(|e| format!("invalid JPEG: {e}"))?;
        decoder
            .set_limits(limits)
            .map_err(|e| format!("invalid JPEG: {e}"))?;
        read_decoder(decoder, budget, "JPEG")
    } else {
        Err("unknown signature: not a PPM (P6), PGM (P5), PNG or JPEG file".into())
    }
}

/// Checks the announced size against `budget`, then decodes.
fn read_decoder(
    decoder: impl ImageDecoder,
    budget: u64,
    kind: &str,
) -> std::result::Result<Decoded, FormatError> {
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    let total = decoder.total_bytes();
    if w == 0 || h == 0 {
        return Err(format!("empty {kind} image: {w}x{h}"));
    }
    if total > budget {
        return Err(format!(
            "{kind} header says {w}x{h} ({total} bytes decoded), implausible for the file size"
        ));
    }
    let (channels, wide) = match color {
        ColorType::L8 => (1, false),
        ColorType::La8 => (2, false),
        ColorType::Rgb8 => (3, false),
        ColorType::Rgba8 => (4, false),
        ColorType::L16 => (1, true),
        ColorType::La16 => (2, true),
        ColorType::Rgb16 => (3, true),
        ColorType::Rgba16 => (4, true),
        other => return Err(format!("unsupported {kind} colour type {other:?}")),
    };
    let mut buf = vec![0u8; total as usize];
    decoder
        .read_image(&mut buf)
        .map_err(|e| format!("invalid {kind}: {e}"))?;
    let samples = if wide {
        // The `image` crate hands 16-bit samples over in native byte order.
        Samples::U16(
            buf.chunks_exact(2)
                .map(|c| u16::from_ne_bytes([c[0], c[1]]))
                .collect(),
        )
    } else {
        Samples::U8(buf)
    };
    Ok(Decoded {
        width: w as usize,
        height: h as usize,
        channels,
        samples,
    })
}

/// Decodes any supported 8-bit image (PPM/PGM, PNG, JPEG) into `[H, W, 3]` RGB.
pub fn decode_rgb(bytes: &[u8]) -> std::result::Result<Array3<u8>, FormatError> {
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P6") {
        return super::pnm::decode_pnm(bytes);
    }
    let d = decode_compressed(bytes)?;
    match d.samples {
        Samples::U8(s) => to_rgb(d.height, d.width, d.channels, s),
        Samples::U16(_) => Err(format!(
            "16-bit image ({} channels); only 8-bit images are supported \
             (KITTI flow PNGs are read as flow, not as images)",
            d.channels
        )),
    }
}

/// Reads an 8-bit image (PPM P6/PGM P5, PNG or JPEG) as `[H, W, 3]` RGB.
pub fn read_rgb(path: &Path) -> Result<Array3<u8>> {
    let bytes = read_bytes(path)?;
    decode_rgb(&bytes).map_err(|p| format_err(path, p))
}

/// Encodes 8-bit samples as PNG (`color` = L8 or Rgb8).
pub(crate) fn encode_png(
    w: usize,
    h: usize,
    samples: &[u8],
    color: ExtendedColorType,
) -> std::result::Result<Vec<u8>, FormatError> {
    if w == 0 || h == 0 || w > u32::MAX as usize || h > u32::MAX as usize {
        return Err(format!("image size {w}x{h} not storable"));
    }
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(samples, w as u32, h as u32, color)
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    Ok(out)
}

/// Writes `[H, W, 3]` u8 as an RGB PNG.
pub fn write_png_rgb(path: &Path, image: &ArrayView3<u8>) -> Result<()> {
    let (h, w, c) = image.dim();
    if c != 3 {
        return Err(format_err(
            path,
            format!("RGB image must be [H, W, 3], got [{h}, {w}, {c}]"),
        ));
    }
    let samples: Vec<u8> = image.iter().copied().collect();
    let bytes =
        encode_png(w, h, &samples, ExtendedColorType::Rgb8).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

/// Writes `[H, W]` u8 as a grayscale PNG (e.g. a key-point mask).
pub fn write_png_gray(path: &Path, image: &ArrayView2<u8>) -> Result<()> {
    let (h, w) = image.dim();
    let samples: Vec<u8> = image.iter().copied().collect();
    let bytes =
        encode_png(w, h, &samples, ExtendedColorType::L8).map_err(|p| format_err(path, p))?;
    write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{crc32, temp_path};
    use super::*;
    use ::image::codecs::jpeg::JpegEncoder;
    use ndarray::{array, Array2, Axis};

    fn gradient(h: usize, w: usize) -> Array3<u8> {
        Array3::from_shape_fn((h, w, 3), |(y, x, c)| (y * 40 + x * 7 + c * 90) as u8)
    }

    /// `decode_rgb` hands binary Netpbm to `pnm` (gray promoted) and refuses plain-text P3 by
    /// its signature (moved from `pnm`'s tests, which test `pnm` alone).
    #[test]
    fn decode_rgb_reads_binary_netpbm_and_refuses_p3() {
        let pgm = b"P5 # a comment\n2 1\n255\n\x07\xF0";
        assert_eq!(
            decode_rgb(pgm).unwrap(),
            array![[[7u8, 7, 7], [240, 240, 240]]]
        );
        assert!(decode_rgb(b"P3\n1 1\n255\n0 0 0")
            .unwrap_err()
            .contains("signature"));
    }

    #[test]
    fn png_round_trips_and_gray_png_is_promoted() {
        let image = gradient(4, 6);
        let path = temp_path("round_trip_rgb.png");
        write_png_rgb(&path, &image.view()).unwrap();
        assert_eq!(read_rgb(&path).unwrap(), image);
        let gray = Array2::from_shape_fn((3, 2), |(y, x)| (y * 2 + x) as u8 * 50);
        let path = temp_path("round_trip_gray.png");
        write_png_gray(&path, &gray.view()).unwrap();
        let rgb = read_rgb(&path).unwrap();
        for c in 0..3 {
            assert_eq!(rgb.index_axis(Axis(2), c), gray);
        }
    }

    #[test]
    fn png_rejects_16_bit_trailing_bytes_truncation_and_lying_dims() {
        let samples: Vec<u8> = [1000u16, 2000, 3000]
            .iter()
            .flat_map(|s| s.to_ne_bytes())
            .collect();
        let png16 = encode_png(1, 1, &samples, ExtendedColorType::Rgb16).unwrap();
        let path = temp_path("sixteen.png");
        std::fs::write(&path, &png16).unwrap();
        let err = read_rgb(&path).unwrap_err().to_string();
        assert!(
            err.contains("sixteen.png") && err.contains("16-bit image"),
            "{err}"
        );

        let good = encode_png(2, 2, &[9; 12], ExtendedColorType::Rgb8).unwrap();
        let mut trailing = good.clone();
        trailing.push(0);
        assert!(decode_rgb(&trailing).unwrap_err().contains("IEND"));
        assert!(decode_rgb(&good[..good.len() - 13])
            .unwrap_err()
            .contains("IEND"));

        // IHDR (bytes 8..33) rewritten to 60000 x 60000 with a correct CRC: a 10 GB image
        // announced by a ~70-byte file is refused before anything is allocated.
        let mut lying = good.clone();
        lying[16..20].copy_from_slice(&60_000u32.to_be_bytes());
        lying[20..24].copy_from_slice(&60_000u32.to_be_bytes());
        let crc = crc32(&lying[12..29]);
        lying[29..33].copy_from_slice(&crc.to_be_bytes());
        let err = decode_rgb(&lying).unwrap_err();
        assert!(
            err.contains("implausible") || err.contains("limit"),
            "{err}"
        );
    }

    #[test]
    fn jpeg_decodes_and_rejects_trailing_bytes() {
        let image = Array3::from_elem((16, 24, 3), 0u8) + array![200u8, 100, 50];
        let samples: Vec<u8> = image.iter().copied().collect();
        let mut jpeg = Vec::new();
        JpegEncoder::new_with_quality(&mut jpeg, 95)
            .write_image(&samples, 24, 16, ExtendedColorType::Rgb8)
            .unwrap();
        let back = decode_rgb(&jpeg).unwrap();
        assert_eq!(back.dim(), (16, 24, 3));
        let worst = back
            .iter()
            .zip(image.iter())
            .map(|(&a, &b)| a.abs_diff(b))
            .max();
        assert!(worst.unwrap() <= 3, "flat colour off by {worst:?}");
        jpeg.push(0);
        assert!(decode_rgb(&jpeg).unwrap_err().contains("EOI"));
    }
}
