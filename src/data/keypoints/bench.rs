//! Speed of the key-point detectors on a 384x512 image (the `focusflow bench keypoints` figures).
//!
//! The image is synthetic but corner-rich (seeded random rectangles over a gradient, plus noise),
//! so every detector hits its budget. Times are single-threaded wall-clock medians.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::gftt::{detect_gftt, GfttParams};
use super::orb::{detect_orb, OrbParams};
use super::GrayImage;

/// A deterministic 384x512 test image with many corners.
pub fn bench_image() -> GrayImage {
    let (h, w) = (384usize, 512usize);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut img = GrayImage::from_shape_fn((h, w), |(y, x)| ((x + y) / 4) as u8);
    for _ in 0..400 {
        let (y0, x0) = (rng.gen_range(0..h), rng.gen_range(0..w));
        let (rh, rw) = (rng.gen_range(4..40), rng.gen_range(4..40));
        let v: u8 = rng.gen();
        for y in y0..(y0 + rh).min(h) {
            for x in x0..(x0 + rw).min(w) {
                img[[y, x]] = v;
            }
        }
    }
    img.mapv_inplace(|v| v.saturating_add(rng.gen_range(0..6)));
    img
}

/// Median of `runs` timings of `f`, in milliseconds.
pub fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Prints one JSON line per detector: `{"bench":"keypoints","detector":..,"median_ms":..,"points":..}`.
pub fn bench_keypoints() {
    let img = bench_image();
    let v = img.view();
    let orb_n = detect_orb(&v, &OrbParams::default()).len();
    let orb = median_ms(11, || {
        std::hint::black_box(detect_orb(&v, &OrbParams::default()));
    });
    println!(
        "{{\"bench\":\"keypoints\",\"detector\":\"orb\",\"size\":\"384x512\",\"median_ms\":{orb:.2},\"points\":{orb_n}}}"
    );
    let gftt_n = detect_gftt(&v, &GfttParams::default()).map_or(0, |p| p.len());
    let gftt = median_ms(11, || {
        let _ = std::hint::black_box(detect_gftt(&v, &GfttParams::default()));
    });
    println!(
        "{{\"bench\":\"keypoints\",\"detector\":\"gftt\",\"size\":\"384x512\",\"median_ms\":{gftt:.2},\"points\":{gftt_n}}}"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_image_is_deterministic_and_corner_rich() {
        let a = bench_image();
        assert_eq!(a, bench_image());
        assert_eq!(a.dim(), (384, 512));
        let n = detect_gftt(&a.view(), &GfttParams::default())
            .unwrap()
            .len();
        assert!(n >= 400, "{n} GFTT corners");
        assert!(detect_orb(&a.view(), &OrbParams::default()).len() >= 490);
    }
}
