//! FAST-9/16 corners exactly as OpenCV 4.7's `cv::FAST(img, kps, threshold, nonmax, TYPE_9_16)`
//! (`features2d/src/fast.cpp`, `fast_score.cpp`).
//!
//! * A pixel of value `v` is a corner when 9 cyclically contiguous pixels of the radius-3 Bresenham
//!   circle are all `> v + threshold`, or all `< v - threshold` (strict).
//! * Its score is the largest `t` for which it would still be a corner: over the 16 arcs of 9,
//!   the minimum `|v - p|` of an arc whose pixels all lie on one side, maximised over arcs, then
//!   minus one (`cornerScore<16>`; it is never below `threshold`).
//! * Non-maximum suppression keeps a corner only when its score is strictly greater than each of
//!   its 8 neighbours' (non-corners score 0), so equal neighbours suppress each other.
//! * Candidates are rows and columns `3 ..= size - 4`; key points come out in raster order with
//!   integer coordinates, `size = 7` and `response = score`.

use ndarray::ArrayView2;

use super::KeyPoint;

/// The Bresenham circle of radius 3 as `(dx, dy)`, in OpenCV's order (index 0 is below the centre).
pub const CIRCLE: [(isize, isize); 16] = [
    (0, 3),
    (1, 3),
    (2, 2),
    (3, 1),
    (3, 0),
    (3, -1),
    (2, -2),
    (1, -3),
    (0, -3),
    (-1, -3),
    (-2, -2),
    (-3, -1),
    (-3, 0),
    (-3, 1),
    (-2, 2),
    (-1, 3),
];

/// Parameters of `cv::FastFeatureDetector` (type fixed to `TYPE_9_16`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FastParams {
    /// `threshold`: intensity difference a circle pixel must exceed.
    pub threshold: i32,
    /// `nonmaxSuppression`.
    pub nonmax_suppression: bool,
}

impl Default for FastParams {
    /// OpenCV's `FastFeatureDetector::create()` defaults (also what ORB uses: 20, true).
    fn default() -> Self {
        FastParams {
            threshold: 20,
            nonmax_suppression: true,
        }
    }
}

/// True when the 16-bit circular mask has 9 contiguous set bits.
fn has_arc_of_9(bits: u32) -> bool {
    let b = bits | (bits << 16);
    let mut run = b;
    for s in 1..9 {
        run &= b >> s;
    }
    run != 0
}

/// `cornerScore<16>`: `d[k] = v - p[k]`; the best one-sided arc minimum, at least `threshold`,
/// minus one.
pub fn corner_score(d: &[i32; 16], threshold: i32) -> i32 {
    let mut best = threshold;
    for k in 0..16 {
        let (mut dark, mut bright) = (i32::MAX, i32::MAX);
        for j in 0..9 {
            let v = d[(k + j) % 16];
            dark = dark.min(v);
            bright = bright.min(-v);
        }
        best = best.max(dark).max(bright);
    }
    best - 1
}

/// FAST-9 score of the pixel at flat index `i` of a row-major image (`ofs` = circle offsets,
/// the pixel >= 3 away from every border), or 0 when it is not a corner at `threshold`.
fn score_flat(px: &[u8], i: usize, ofs: &[isize; 16], threshold: i32) -> i32 {
    let v = i32::from(px[i]);
    let (hi, lo) = (v + threshold, v - threshold);
    // Quick rejection (as OpenCV): an arc of 9 contains one pixel of every opposite pair
    // (k, k + 8), so a corner needs a qualifying pixel in each of the four pairs tested here.
    let w3 = ofs[0] as usize; // (0, 3) is 3 rows down
    let (a, b) = (i32::from(px[i + w3]), i32::from(px[i - w3]));
    if a <= hi && b <= hi && a >= lo && b >= lo {
        return 0;
    }
    let at = |k: usize| i32::from(px[(i as isize + ofs[k]) as usize]);
    let (mut any_bright, mut any_dark) = (a > hi || b > hi, a < lo || b < lo);
    for k in [4usize, 2, 6] {
        let (a, b) = (at(k), at(k + 8));
        any_bright &= a > hi || b > hi;
        any_dark &= a < lo || b < lo;
        if !any_bright && !any_dark {
            return 0;
        }
    }
    let mut d = [0i32; 16];
    let (mut bright, mut dark) = (0u32, 0u32);
    for (k, dk) in d.iter_mut().enumerate() {
        let p = at(k);
        *dk = v - p;
        bright |= u32::from(p > hi) << k;
        dark |= u32::from(p < lo) << k;
    }
    if has_arc_of_9(bright) || has_arc_of_9(dark) {
        corner_score(&d, threshold)
    } else {
        0
    }
}

/// FAST-9 score of the pixel `(y, x)` of `img` (>= 3 away from every border), 0 if no corner.
#[cfg(test)]
fn score_at(img: &ArrayView2<u8>, y: usize, x: usize, threshold: i32) -> i32 {
    let (h, w) = img.dim();
    let px = img.to_owned().into_raw_vec_and_offset().0;
    debug_assert!(y >= 3 && x >= 3 && y + 3 < h && x + 3 < w);
    score_flat(&px, y * w + x, &circle_offsets(w), threshold)
}

/// The circle as flat offsets in a row-major image of width `w`.
fn circle_offsets(w: usize) -> [isize; 16] {
    CIRCLE.map(|(dx, dy)| dy * w as isize + dx)
}

/// `cv::FAST` with `TYPE_9_16`. Images smaller than 7x7 have no candidates.
pub fn fast9(img: &ArrayView2<u8>, params: &FastParams) -> Vec<KeyPoint> {
    let (h, w) = img.dim();
    let mut out = Vec::new();
    if h < 7 || w < 7 {
        return out;
    }
    let owned;
    let px: &[u8] = match img.as_slice() {
        Some(s) => s,
        None => {
            owned = img.to_owned().into_raw_vec_and_offset().0;
            &owned
        }
    };
    let ofs = circle_offsets(w);
    // Scores of three consecutive rows (row r lives in rows[r % 3]), as OpenCV's ring buffer:
    // row y is scored, then row y - 1 is suppressed against rows y - 2 and y.
    let mut rows = [vec![0i32; w], vec![0i32; w], vec![0i32; w]];
    for y in 3..h - 2 {
        let cur = y % 3;
        rows[cur].fill(0);
        if y < h - 3 {
            for (x, r) in rows[cur].iter_mut().enumerate().take(w - 3).skip(3) {
                *r = score_flat(px, y * w + x, &ofs, params.threshold);
            }
        }
        let yc = y - 1;
        if yc < 3 {
            continue;
        }
        let (up, mid, down) = (&rows[(yc - 1) % 3], &rows[yc % 3], &rows[cur]);
        for x in 3..w - 3 {
            let s = mid[x];
            if s == 0 {
                continue;
            }
            if params.nonmax_suppression {
                let beaten = up[x - 1..x + 2]
                    .iter()
                    .chain(&down[x - 1..x + 2])
                    .any(|&n| n >= s)
                    || mid[x - 1] >= s
                    || mid[x + 1] >= s;
                if beaten {
                    continue;
                }
            }
            out.push(KeyPoint {
                x: x as f32,
                y: yc as f32,
                response: s as f32,
                size: 7.0,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    /// A 9x9 image of 100 with the circle around (4, 4) set to `ring[k]`.
    fn ring_image(centre: u8, ring: [u8; 16]) -> Array2<u8> {
        let mut img = Array2::from_elem((9, 9), 100u8);
        img[[4, 4]] = centre;
        for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
            img[[(4 + dy) as usize, (4 + dx) as usize]] = ring[k];
        }
        img
    }

    #[test]
    fn arc_detection_is_cyclic() {
        assert!(has_arc_of_9(0b1_1111_1111));
        assert!(!has_arc_of_9(0b1111_1111));
        // 5 bits at the end and 4 at the start wrap around into 9.
        assert!(has_arc_of_9(0b1111_1000_0000_0000 | 0b1111 | (1 << 11)));
        assert!(!has_arc_of_9(0b1010_1010_1010_1010));
    }

    #[test]
    fn score_is_the_largest_passing_threshold() {
        // Centre 100; nine pixels (k = 3..=11) at 100 + [40, 35, 50, 60, 30, 45, 55, 41, 38]
        // and the rest at 100. The only bright arc of 9 is k = 3..=11, min difference 30,
        // so the score is 30 - 1 = 29: the corner passes at threshold 29 (30 > 29) but not 30.
        let mut ring = [100u8; 16];
        let diffs = [40u8, 35, 50, 60, 30, 45, 55, 41, 38];
        for (j, dv) in diffs.iter().enumerate() {
            ring[3 + j] = 100 + dv;
        }
        let img = ring_image(100, ring);
        let v = img.view();
        assert_eq!(score_at(&v, 4, 4, 20), 29);
        assert_eq!(score_at(&v, 4, 4, 29), 29);
        assert_eq!(score_at(&v, 4, 4, 30), 0);
        // A dark arc of exactly threshold + 1 gives score == threshold.
        let img = ring_image(100, [79; 16]);
        assert_eq!(score_at(&img.view(), 4, 4, 20), 20);
        let img = ring_image(100, [80; 16]);
        assert_eq!(score_at(&img.view(), 4, 4, 20), 0);
    }

    #[test]
    fn equal_neighbours_suppress_each_other() {
        // A bright 2x1 bar on black: (y, x) = (6, 6) and (6, 7) see symmetric circles, so they
        // score the same and neither survives strict non-max suppression; without it both do.
        let mut img = Array2::zeros((13, 14));
        img[[6, 6]] = 200u8;
        img[[6, 7]] = 200u8;
        let all = fast9(
            &img.view(),
            &FastParams {
                threshold: 20,
                nonmax_suppression: false,
            },
        );
        let pos: Vec<(f32, f32)> = all.iter().map(|k| (k.x, k.y)).collect();
        assert_eq!(pos, vec![(6.0, 6.0), (7.0, 6.0)]);
        assert_eq!(all[0].response, all[1].response);
        assert!(fast9(&img.view(), &FastParams::default()).is_empty());
        // One bright dot alone survives, with score 200 - 0 - 1.
        img[[6, 7]] = 0;
        let one = fast9(&img.view(), &FastParams::default());
        assert_eq!(one.len(), 1);
        assert_eq!((one[0].x, one[0].y, one[0].response), (6.0, 6.0, 199.0));
    }
}
