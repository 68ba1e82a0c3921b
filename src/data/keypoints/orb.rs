//! ORB key-point detection as `cv.ORB_create().detect(img)` in OpenCV 4.7
//! (`features2d/src/orb.cpp`, `computeKeyPoints`); descriptors are not computed.
//!
//! 1. Pyramid: level `l` has scale `s_l = (float) scaleFactor^l` and size
//!    `(cvRound(W / s_l), cvRound(H / s_l))`, and is resized from level `l - 1` with
//!    `INTER_LINEAR_EXACT` ([`super::resize`]).
//! 2. Budget: `n_0 = nfeatures (1 - f) / (1 - f^nlevels)` with `f = 1 / scaleFactor` (float),
//!    level `l` gets `cvRound(n_l)`, `n_{l+1} = n_l f`, the last level the remainder:
//!    `[109, 90, 75, 63, 52, 44, 36, 31]` for the defaults.
//! 3. Per level: FAST-9 ([`super::fast`]) with non-max suppression, points closer than
//!    `edgeThreshold` to the border dropped, [`retain_best`] `2 n_l` by FAST score, Harris response
//!    ([`harris_response`]), [`retain_best`] `n_l` by Harris.
//! 4. `pt *= s_l` and `size = patchSize * s_l` (float), levels in order.
//!
//! `firstLevel` (always 0 here) and `WTA_K` (descriptor only) are not exposed.

use ndarray::ArrayView2;

use super::fast::{fast9, FastParams};
use super::resize::resize_linear_exact;
use super::{GrayImage, KeyPoint};

/// `ORB::ScoreType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OrbScoreType {
    /// `HARRIS_SCORE`: rank FAST corners by the Harris response (OpenCV's default).
    #[default]
    Harris,
    /// `FAST_SCORE`: rank by the FAST score alone.
    Fast,
}

/// `cv::ORB` parameters that decide which points come out, with OpenCV's names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbParams {
    /// `nfeatures`: total budget over all levels.
    pub nfeatures: usize,
    /// `scaleFactor` (a C++ `float`).
    pub scale_factor: f32,
    /// `nlevels`.
    pub nlevels: usize,
    /// `edgeThreshold`: points must be at least this far from each level's border.
    pub edge_threshold: usize,
    /// `scoreType`.
    pub score_type: OrbScoreType,
    /// `patchSize`: the reported key-point size at level 0.
    pub patch_size: usize,
    /// `fastThreshold`.
    pub fast_threshold: i32,
}

impl Default for OrbParams {
    /// `cv.ORB_create()`: 500, 1.2, 8, 31, HARRIS_SCORE, 31, 20.
    fn default() -> Self {
        OrbParams {
            nfeatures: 500,
            scale_factor: 1.2,
            nlevels: 8,
            edge_threshold: 31,
            score_type: OrbScoreType::Harris,
            patch_size: 31,
            fast_threshold: 20,
        }
    }
}

/// `(float) pow((double) scaleFactor, level)`.
pub fn level_scale(scale_factor: f32, level: usize) -> f32 {
    f64::from(scale_factor).powi(level as i32) as f32
}

/// `cvRound` of a float: nearest, ties to even (`lrintf`).
fn cv_round_f32(v: f32) -> i64 {
    let r = v.round();
    if (v - v.trunc()).abs() == 0.5 && (r as i64) % 2 != 0 {
        (r - v.signum()) as i64
    } else {
        r as i64
    }
}

/// `(cvRound(W / s_l), cvRound(H / s_l))` as `(height, width)` for every level.
pub fn level_sizes(height: usize, width: usize, params: &OrbParams) -> Vec<(usize, usize)> {
    (0..params.nlevels)
        .map(|l| {
            let s = level_scale(params.scale_factor, l);
            let h = cv_round_f32(height as f32 / s).max(0) as usize;
            let w = cv_round_f32(width as f32 / s).max(0) as usize;
            (h, w)
        })
        .collect()
}

/// The per-level feature budget (`nfeaturesPerLevel`).
pub fn features_per_level(params: &OrbParams) -> Vec<usize> {
    let n = params.nlevels;
    if n == 0 {
        return Vec::new();
    }
    let factor = (1.0 / f64::from(params.scale_factor)) as f32;
    let mut desired =
        params.nfeatures as f32 * (1.0 - factor) / (1.0 - f64::from(factor).powf(n as f64) as f32);
    let mut out = Vec::with_capacity(n);
    let mut sum = 0usize;
    for _ in 0..n - 1 {
        let k = cv_round_f32(desired).max(0) as usize;
        out.push(k);
        sum += k;
        desired *= factor;
    }
    out.push(params.nfeatures.saturating_sub(sum));
    out
}

/// Builds the pyramid, each level resized from the previous one. Stops early when a level
/// would be empty. OpenCV requires `scaleFactor > 1`; any other value keeps level 0 only.
pub fn build_pyramid(img: &ArrayView2<u8>, params: &OrbParams) -> Vec<GrayImage> {
    let (h, w) = img.dim();
    if !(params.scale_factor > 1.0 && params.scale_factor.is_finite()) {
        return if params.nlevels > 0 {
            vec![img.to_owned()]
        } else {
            Vec::new()
        };
    }
    let mut levels: Vec<GrayImage> = Vec::with_capacity(params.nlevels);
    for (l, &(lh, lw)) in level_sizes(h, w, params).iter().enumerate() {
        if lh == 0 || lw == 0 {
            break;
        }
        let level = if l == 0 {
            img.to_owned()
        } else {
            resize_linear_exact(&levels[l - 1].view(), lh, lw)
        };
        levels.push(level);
    }
    levels
}

/// `KeyPointsFilter::retainBest`: when there are more than `n` points, keep every point whose
/// response is at least the `n`-th largest (so ties at the cut are all kept).
pub fn retain_best(points: &mut Vec<KeyPoint>, n: usize) {
    if points.len() <= n {
        return;
    }
    if n == 0 {
        points.clear();
        return;
    }
    let mut responses: Vec<f32> = points.iter().map(|p| p.response).collect();
    responses.select_nth_unstable_by(n - 1, |a, b| b.total_cmp(a));
    let cut = responses[n - 1];
    points.retain(|p| p.response >= cut);
}

/// ORB's `HarrisResponses` at integer point `(x, y)` of `img` with a `block x block` window:
/// integer Sobel-like gradients, sums `a = Σ Ix²`, `b = Σ Iy²`, `c = Σ Ix Iy`, then
/// `(a b - c² - k (a + b)²) s⁴` in float with `s = 1 / (4 block 255)`.
/// The window plus one pixel must lie inside `img` (ORB guarantees it with `edgeThreshold`).
pub fn harris_response(img: &ArrayView2<u8>, x: usize, y: usize, block: usize, k: f32) -> f32 {
    let r = block / 2;
    let at = |yy: usize, xx: usize| i32::from(img[[yy, xx]]);
    let (mut a, mut b, mut c) = (0i64, 0i64, 0i64);
    for yy in y - r..y - r + block {
        for xx in x - r..x - r + block {
            let ix = (at(yy, xx + 1) - at(yy, xx - 1)) * 2
                + (at(yy - 1, xx + 1) - at(yy - 1, xx - 1))
                + (at(yy + 1, xx + 1) - at(yy + 1, xx - 1));
            let iy = (at(yy + 1, xx) - at(yy - 1, xx)) * 2
                + (at(yy + 1, xx - 1) - at(yy - 1, xx - 1))
                + (at(yy + 1, xx + 1) - at(yy - 1, xx + 1));
            a += i64::from(ix * ix);
            b += i64::from(iy * iy);
            c += i64::from(ix * iy);
        }
    }
    let scale = 1.0f32 / ((1 << 2) as f32 * block as f32 * 255.0f32);
    let scale4 = scale * scale * scale * scale;
    let (a, b, c) = (a as i32, b as i32, c as i32);
    let (af, bf, cf) = (a as f32, b as f32, c as f32);
    (af * bf - cf * cf - k * (af + bf) * (af + bf)) * scale4
}

/// Harris `k` of ORB (`HARRIS_K`) and its block size.
pub const HARRIS_K: f32 = 0.04;
/// ORB's Harris window.
pub const HARRIS_BLOCK_SIZE: usize = 7;

/// Detects ORB key points in level-0 coordinates, in level order.
pub fn detect_orb(img: &ArrayView2<u8>, params: &OrbParams) -> Vec<KeyPoint> {
    let budgets = features_per_level(params);
    let pyramid = build_pyramid(img, params);
    let fast = FastParams {
        threshold: params.fast_threshold,
        nonmax_suppression: true,
    };
    let border = params.edge_threshold;
    let mut out = Vec::new();
    for (l, level) in pyramid.iter().enumerate() {
        let (h, w) = level.dim();
        if h <= 2 * border || w <= 2 * border {
            continue;
        }
        let mut pts = fast9(&level.view(), &fast);
        pts.retain(|p| {
            let (x, y) = (p.x as usize, p.y as usize);
            x >= border && x < w - border && y >= border && y < h - border
        });
        let n = budgets[l];
        match params.score_type {
            OrbScoreType::Harris => {
                retain_best(&mut pts, 2 * n);
                let lv = level.view();
                for p in pts.iter_mut() {
                    p.response = harris_response(
                        &lv,
                        p.x as usize,
                        p.y as usize,
                        HARRIS_BLOCK_SIZE,
                        HARRIS_K,
                    );
                }
                retain_best(&mut pts, n);
            }
            OrbScoreType::Fast => retain_best(&mut pts, n),
        }
        let s = level_scale(params.scale_factor, l);
        out.extend(pts.into_iter().map(|p| KeyPoint {
            x: p.x * s,
            y: p.y * s,
            response: p.response,
            size: params.patch_size as f32 * s,
        }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn budget_and_sizes_match_opencv() {
        let p = OrbParams::default();
        assert_eq!(
            features_per_level(&p),
            vec![109, 90, 75, 63, 52, 44, 36, 31]
        );
        let widths: Vec<usize> = level_sizes(384, 512, &p).iter().map(|s| s.1).collect();
        let heights: Vec<usize> = level_sizes(384, 512, &p).iter().map(|s| s.0).collect();
        assert_eq!(widths, vec![512, 427, 356, 296, 247, 206, 171, 143]);
        assert_eq!(heights, vec![384, 320, 267, 222, 185, 154, 129, 107]);
    }

    #[test]
    fn degenerate_scale_factors_keep_level_zero_only() {
        let img = Array2::from_shape_fn((80, 90), |(y, x)| ((x * 7 + y * 13) % 251) as u8);
        for s in [1.0f32, 0.5, 0.0, f32::NAN] {
            let p = OrbParams {
                scale_factor: s,
                ..OrbParams::default()
            };
            assert_eq!(build_pyramid(&img.view(), &p).len(), 1, "scale {s}");
        }
    }

    #[test]
    fn retain_best_keeps_ties_at_the_cut() {
        let kp = |r: f32| KeyPoint {
            x: r,
            y: 0.0,
            response: r,
            size: 7.0,
        };
        let mut pts: Vec<KeyPoint> = [5.0, 1.0, 3.0, 3.0, 4.0, 3.0]
            .iter()
            .map(|&r| kp(r))
            .collect();
        retain_best(&mut pts, 3);
        let kept: Vec<f32> = pts.iter().map(|p| p.response).collect();
        assert_eq!(kept, vec![5.0, 3.0, 3.0, 4.0, 3.0]);
        retain_best(&mut pts, 0);
        assert!(pts.is_empty());
    }

    #[test]
    fn harris_of_a_vertical_step() {
        // I = 0 for x < 4, 100 for x >= 4. In the 7x7 block around (4, 4) (x, y in 1..=7)
        // Ix = 4 (I[x+1] - I[x-1]) = 400 at x = 3, 4 and 0 elsewhere; Iy = 0.
        // a = 14 * 400² = 2_240_000, b = c = 0, so
        // R = -0.04 a² / (4*7*255)^4 = -0.04 * 5.0176e12 / 7140^4 = -7.72247e-5.
        let img = Array2::from_shape_fn((9, 9), |(_, x)| if x >= 4 { 100u8 } else { 0 });
        let r = harris_response(&img.view(), 4, 4, 7, 0.04);
        let expected = -0.04 * 2.24e6f64.powi(2) / 7140f64.powi(4);
        assert!(
            (f64::from(r) - expected).abs() < 1e-6 * expected.abs(),
            "{r} vs {expected}"
        );
        // A corner (bright lower-right quadrant) has a positive response.
        let img = Array2::from_shape_fn((9, 9), |(y, x)| if x >= 4 && y >= 4 { 100u8 } else { 0 });
        assert!(harris_response(&img.view(), 4, 4, 7, 0.04) > 0.0);
    }
}
