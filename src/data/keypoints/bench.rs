//! Speed of the key-point detectors on a 384x512 image (the `focusflow bench keypoints` figures).
//!
//! The image is synthetic but corner-rich (seeded random rectangles over a gradient, plus noise),
//! so every detector hits its budget. Times are single-threaded wall clock: the median and the
//! minimum of 11 runs (on a shared machine the minimum is the run that was not preempted).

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
pub fn median_ms(runs: usize, f: impl FnMut()) -> f64 {
    let t = timings_ms(runs, f);
    t[t.len() / 2]
}

/// `runs` (at least 1) timings of `f` in milliseconds, sorted.
pub fn timings_ms(runs: usize, mut f: impl FnMut()) -> Vec<f64> {
    let mut t: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

/// Prints one JSON line per detector:
/// `{"bench":"keypoints","detector":..,"size":"384x512","median_ms":..,"min_ms":..,"points":..}`.
pub fn bench_keypoints() {
    let img = bench_image();
    let v = img.view();
    let orb_n = detect_orb(&v, &OrbParams::default()).len();
    let orb = timings_ms(11, || {
        std::hint::black_box(detect_orb(&v, &OrbParams::default()));
    });
    print_line("orb", &orb, orb_n);
    let gftt_n = detect_gftt(&v, &GfttParams::default()).map_or(0, |p| p.len());
    let gftt = timings_ms(11, || {
        let _ = std::hint::black_box(detect_gftt(&v, &GfttParams::default()));
    });
    print_line("gftt", &gftt, gftt_n);
    let sift_params = crate::data::keypoints::sift::SiftParams::default();
    let sift_n = crate::data::keypoints::sift::detect_sift(&img, &sift_params).len();
    let sift = timings_ms(11, || {
        std::hint::black_box(crate::data::keypoints::sift::detect_sift(
            &img,
            &sift_params,
        ));
    });
    print_line("sift", &sift, sift_n);
}

/// One JSON line of sorted timings.
pub fn print_line(detector: &str, sorted_ms: &[f64], points: usize) {
    println!(
        "{{\"bench\":\"keypoints\",\"detector\":\"{detector}\",\"size\":\"384x512\",\"median_ms\":{:.2},\"min_ms\":{:.2},\"points\":{points}}}",
        sorted_ms[sorted_ms.len() / 2],
        sorted_ms[0]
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
