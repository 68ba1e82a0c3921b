//! `cv::resize(src, dst, size, 0, 0, INTER_LINEAR_EXACT)` for 8-bit single-channel images,
//! bit-exact with OpenCV 4.7 (`imgproc/src/resize.cpp`, `resize_bitExact` with
//! `interpolationLinear<uchar>`). ORB builds its pyramid with it.
//!
//! Per axis, destination index `d` maps to `f = scale * (d + 0.5) - 0.5` with
//! `scale = 1 / (dst / src)` in double precision, `i = floor(f)`:
//! * `i < 0`: the first source sample alone; `i >= n - 1`: the last one alone;
//! * otherwise samples `i, i + 1` with Q8 weights `w1 = round_half_even(256 (f - i))`, `w0 = 256 - w1`.
//!
//! The horizontal pass keeps `w0 a + w1 b` (Q8, or `256 a` for a lone sample); the vertical pass
//! gives `(w0 h0 + w1 h1 + 2^15) >> 16`, or `(h + 2^7) >> 8` for a lone row.

use super::GrayImage;
use ndarray::ArrayView2;

/// One destination sample along an axis: first source index and its Q8 weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Tap {
    /// A single source sample (clamped at an edge).
    One(usize),
    /// Samples `i` and `i + 1` with weights `(w0, w1)`, `w0 + w1 = 256`.
    Two(usize, u32, u32),
}

/// Rounds half to even like `cvRound(softdouble)`.
fn round_half_even(v: f64) -> i64 {
    let r = v.round();
    if (v - v.trunc()).abs() == 0.5 && (r as i64) % 2 != 0 {
        (r - v.signum()) as i64
    } else {
        r as i64
    }
}

/// The taps of every destination index for an axis of `src` samples resized to `dst`.
fn taps(src: usize, dst: usize) -> Vec<Tap> {
    let inv_scale = dst as f64 / src as f64;
    let scale = 1.0 / inv_scale;
    (0..dst)
        .map(|d| {
            let f = scale * (d as f64 + 0.5) - 0.5;
            let i = f.floor();
            if i < 0.0 || src == 1 {
                Tap::One(0)
            } else if i as usize >= src - 1 {
                Tap::One(src - 1)
            } else {
                let i = i as usize;
                let w1 = round_half_even((f - i as f64) * 256.0) as u32;
                Tap::Two(i, 256 - w1, w1)
            }
        })
        .collect()
}

/// Two horizontally resized source rows: `(source row index or usize::MAX, Q8 values)`.
type RowCache = [(usize, Vec<u32>); 2];

/// The cache slot holding the horizontal pass of source row `y`, computing it if needed by
/// replacing an empty slot, else the older (smaller) row.
fn fetch(cache: &mut RowCache, y: usize, hpass: &impl Fn(usize, &mut Vec<u32>)) -> usize {
    if let Some(slot) = cache.iter().position(|c| c.0 == y) {
        return slot;
    }
    let slot = match (cache[0].0, cache[1].0) {
        (usize::MAX, _) => 0,
        (_, usize::MAX) => 1,
        (a, b) => usize::from(a > b),
    };
    hpass(y, &mut cache[slot].1);
    cache[slot].0 = y;
    slot
}

/// Resizes `src` to `dst_h x dst_w` (both >= 1) with OpenCV's `INTER_LINEAR_EXACT`.
pub fn resize_linear_exact(src: &ArrayView2<u8>, dst_h: usize, dst_w: usize) -> GrayImage {
    let (sh, sw) = src.dim();
    let xt = taps(sw, dst_w);
    let yt = taps(sh, dst_h);
    // Horizontal pass of one source row, kept in Q8.
    let hpass = |y: usize, dst: &mut Vec<u32>| {
        let row = src.row(y);
        dst.clear();
        dst.extend(xt.iter().map(|t| match *t {
            Tap::One(i) => u32::from(row[i]) << 8,
            Tap::Two(i, w0, w1) => w0 * u32::from(row[i]) + w1 * u32::from(row[i + 1]),
        }));
    };
    // Destination rows read source rows in non-decreasing order, so the horizontal results of
    // the two most recent source rows are all that is kept.
    let mut cache: RowCache = [(usize::MAX, Vec::new()), (usize::MAX, Vec::new())];
    let mut out = GrayImage::zeros((dst_h, dst_w));
    for (dy, t) in yt.iter().enumerate() {
        let mut orow = out.row_mut(dy);
        match *t {
            Tap::One(i) => {
                let h0 = &cache[fetch(&mut cache, i, &hpass)].1;
                for (o, &h) in orow.iter_mut().zip(h0) {
                    *o = ((h + 128) >> 8) as u8;
                }
            }
            Tap::Two(i, w0, w1) => {
                let s0 = fetch(&mut cache, i, &hpass);
                let s1 = fetch(&mut cache, i + 1, &hpass);
                let (h0, h1) = (&cache[s0].1, &cache[s1].1);
                for ((o, &a), &b) in orow.iter_mut().zip(h0).zip(h1) {
                    *o = ((w0 * a + w1 * b + (1 << 15)) >> 16).min(255) as u8;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn taps_for_a_1_2_downscale() {
        // 6 -> 5: scale = 1.2, f(d) = 1.2 (d + 0.5) - 0.5 = 0.1, 1.3, 2.5, 3.7, 4.9.
        // Weights w1 = round(256 * frac): 25.6 -> 26, 76.8 -> 77, 128, 179.2 -> 179, 230.4 -> 230.
        assert_eq!(
            taps(6, 5),
            vec![
                Tap::Two(0, 230, 26),
                Tap::Two(1, 179, 77),
                Tap::Two(2, 128, 128),
                Tap::Two(3, 77, 179),
                Tap::Two(4, 26, 230),
            ]
        );
        // Upscaling 2 -> 4: f = -0.25 (clamps), 0.25, 0.75, 1.25 (clamps).
        assert_eq!(
            taps(2, 4),
            vec![
                Tap::One(0),
                Tap::Two(0, 192, 64),
                Tap::Two(0, 64, 192),
                Tap::One(1)
            ]
        );
    }

    #[test]
    fn resize_matches_hand_computation() {
        // 1x6 row [0, 10, 20, 30, 40, 50] -> 1x5 (height 1 -> every row is a lone sample).
        // Column 0: 230*0 + 26*10 = 260 (Q8) -> (260 + 128) >> 8 = 1.
        // Column 1: 179*10 + 77*20 = 3330 -> 13; column 2: 128*20 + 128*30 = 6400 -> 25;
        // column 3: 77*30 + 179*40 = 9470 -> 37; column 4: 26*40 + 230*50 = 12540 -> 49.
        let src = array![[0u8, 10, 20, 30, 40, 50]];
        let out = resize_linear_exact(&src.view(), 1, 5);
        assert_eq!(out, array![[1u8, 13, 25, 37, 49]]);
        // 2x2 -> 4x4 upscale: row taps as above; value at (1, 1) from rows 0, 1 weights
        // (192, 64) on Q8 columns h = 192*a + 64*b. With [[0, 100], [200, 40]]:
        // h0 = 6400, h1 = 192*200 + 64*40 = 40960; (192*6400 + 64*40960 + 32768) >> 16 = 59.
        let src = array![[0u8, 100], [200, 40]];
        let out = resize_linear_exact(&src.view(), 4, 4);
        assert_eq!(out[[1, 1]], 59);
        assert_eq!(out[[0, 0]], 0);
        assert_eq!(out[[3, 3]], 40);
    }

    #[test]
    fn half_even_rounding() {
        assert_eq!(round_half_even(2.5), 2);
        assert_eq!(round_half_even(3.5), 4);
        assert_eq!(round_half_even(25.6), 26);
        assert_eq!(round_half_even(128.0), 128);
    }
}
