//! Property tests standing in for a fuzzer: every parser, fed arbitrary bytes, arbitrary bytes
//! behind its magic number, and randomly mutated valid files (bytes overwritten, truncated,
//! extended), returns `Ok` or `Err` and never panics. 256 cases per property, so the whole file
//! runs in seconds (set `FOCUSFLOW_FUZZ_CASES=100000` for a longer local campaign). When a
//! parser accepts a mutated file, its output must still be consistent with the file size.

use super::flo::{decode_flo, encode_flo};
use super::image::{decode_rgb, encode_png};
use super::kitti_png::{decode_kitti_flow, encode_kitti_flow};
use super::pfm::{decode_pfm, encode_pfm};
use super::pnm::{decode_pnm, encode_ppm};
use super::test_util::crc32;
use ::image::codecs::jpeg::JpegEncoder;
use ::image::{ExtendedColorType, ImageEncoder};
use ndarray::{Array2, Array3};
use proptest::prelude::*;

/// A random edit of a valid file: overwritten bytes, an optional cut, appended bytes.
#[derive(Debug, Clone)]
struct Mutation {
    edits: Vec<(usize, u8)>,
    cut: Option<usize>,
    extra: Vec<u8>,
}

fn mutation() -> impl Strategy<Value = Mutation> {
    (
        prop::collection::vec((any::<usize>(), any::<u8>()), 0..6),
        prop::option::weighted(0.3, any::<usize>()),
        prop::collection::vec(any::<u8>(), 0..3),
    )
        .prop_map(|(edits, cut, extra)| Mutation { edits, cut, extra })
}

fn apply(mut bytes: Vec<u8>, m: &Mutation) -> Vec<u8> {
    for &(pos, value) in &m.edits {
        let n = bytes.len();
        bytes[pos % n] = value;
    }
    if let Some(cut) = m.cut {
        bytes.truncate(cut % (bytes.len() + 1));
    }
    bytes.extend_from_slice(&m.extra);
    bytes
}

/// Recomputes every PNG chunk CRC that lies inside the file, so mutations reach the decoder
/// instead of stopping at the checksum.
fn fix_png_crcs(mut bytes: Vec<u8>) -> Vec<u8> {
    let mut at = 8;
    while at + 12 <= bytes.len() {
        let len = u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
        let end = at + 8 + len as usize;
        if len > 1 << 20 || end + 4 > bytes.len() {
            break;
        }
        let crc = crc32(&bytes[at + 4..end]);
        bytes[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
    bytes
}

fn pattern(h: usize, w: usize, c: usize) -> Array3<u8> {
    Array3::from_shape_fn((h, w, c), |(y, x, k)| (y * 53 + x * 31 + k * 97) as u8)
}

fn valid_flo() -> Vec<u8> {
    let flow = Array3::from_shape_fn((3, 4, 2), |(y, x, c)| y as f32 - x as f32 * 0.5 + c as f32);
    encode_flo(&flow.view()).unwrap()
}

fn valid_pfm() -> Vec<u8> {
    let image = Array3::from_shape_fn((3, 2, 3), |(y, x, c)| (y + x * 2 + c) as f32);
    encode_pfm(&image.view()).unwrap()
}

fn valid_ppm() -> Vec<u8> {
    encode_ppm(&pattern(3, 4, 3).view()).unwrap()
}

fn valid_png() -> Vec<u8> {
    let samples: Vec<u8> = pattern(3, 4, 3).iter().copied().collect();
    encode_png(4, 3, &samples, ExtendedColorType::Rgb8).unwrap()
}

fn valid_jpeg() -> Vec<u8> {
    let samples: Vec<u8> = pattern(8, 8, 3).iter().copied().collect();
    let mut out = Vec::new();
    JpegEncoder::new(&mut out)
        .write_image(&samples, 8, 8, ExtendedColorType::Rgb8)
        .unwrap();
    out
}

fn valid_kitti() -> Vec<u8> {
    let flow = Array3::from_shape_fn((3, 4, 2), |(y, x, c)| (y * 4 + x) as f32 * 1.5 - c as f32);
    let valid = Array2::from_shape_fn((3, 4), |(y, x)| (y + x) % 3 != 0);
    encode_kitti_flow(&flow.view(), &valid.view()).unwrap()
}

/// Cases per property: 256, or `FOCUSFLOW_FUZZ_CASES`.
fn cases() -> u32 {
    std::env::var("FOCUSFLOW_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

fn bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..max)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(2023), ..ProptestConfig::default() })]

    #[test]
    fn flo_never_panics(raw in bytes(200), tail in bytes(64), m in mutation()) {
        let _ = decode_flo(&raw);
        let mut tagged = b"PIEH".to_vec();
        tagged.extend_from_slice(&tail);
        let _ = decode_flo(&tagged);
        let mutated = apply(valid_flo(), &m);
        if let Ok(flow) = decode_flo(&mutated) {
            let (h, w, c) = flow.dim();
            prop_assert_eq!(mutated.len(), 12 + 4 * h * w * c);
        }
    }

    #[test]
    fn pfm_never_panics(raw in bytes(200), tail in bytes(64), m in mutation()) {
        let _ = decode_pfm(&raw);
        let mut tagged = b"PF\n".to_vec();
        tagged.extend_from_slice(&tail);
        let _ = decode_pfm(&tagged);
        let mutated = apply(valid_pfm(), &m);
        if let Ok(image) = decode_pfm(&mutated) {
            prop_assert!(mutated.len() > 4 * image.len());
        }
    }

    #[test]
    fn ppm_never_panics(raw in bytes(200), tail in bytes(64), m in mutation()) {
        let _ = decode_pnm(&raw);
        let mut tagged = b"P6\n".to_vec();
        tagged.extend_from_slice(&tail);
        let _ = decode_rgb(&tagged);
        let mutated = apply(valid_ppm(), &m);
        if let Ok(image) = decode_rgb(&mutated) {
            prop_assert!(mutated.len() > image.len() / 3);
        }
    }

    #[test]
    fn png_and_kitti_never_panic(tail in bytes(200), m in mutation(), k in mutation()) {
        let mut tagged = vec![137, 80, 78, 71, 13, 10, 26, 10];
        tagged.extend_from_slice(&tail);
        let _ = decode_rgb(&tagged);
        let _ = decode_kitti_flow(&tagged);
        let png = fix_png_crcs(apply(valid_png(), &m));
        let _ = decode_rgb(&png);
        let _ = decode_kitti_flow(&png);
        let kitti = fix_png_crcs(apply(valid_kitti(), &k));
        if let Ok((flow, valid)) = decode_kitti_flow(&kitti) {
            prop_assert_eq!(flow.dim().2, 2);
            prop_assert_eq!(valid.dim(), (flow.dim().0, flow.dim().1));
        }
    }

    #[test]
    fn jpeg_never_panics(tail in bytes(200), m in mutation()) {
        let mut tagged = vec![0xFF, 0xD8, 0xFF];
        tagged.extend_from_slice(&tail);
        tagged.extend_from_slice(&[0xFF, 0xD9]);
        let _ = decode_rgb(&tagged);
        let _ = decode_rgb(&apply(valid_jpeg(), &m));
    }
}

#[test]
fn seeds_are_valid_files() {
    assert!(decode_flo(&valid_flo()).is_ok());
    assert!(decode_pfm(&valid_pfm()).is_ok());
    assert!(decode_rgb(&valid_ppm()).is_ok());
    assert!(decode_rgb(&valid_png()).is_ok());
    assert!(decode_rgb(&valid_jpeg()).is_ok());
    assert!(decode_kitti_flow(&valid_kitti()).is_ok());
    // Re-CRC of an untouched file is the identity.
    assert_eq!(fix_png_crcs(valid_png()), valid_png());
}
