//! Scale-space extrema of the DoG pyramid and their sub-pixel refinement, as OpenCV 4.7's
//! `findScaleSpaceExtrema` and `adjustLocalExtrema` (`sift.simd.hpp`, float32 `sift_wt`)
//! compute them, following Lowe (2004), sections 3-4.

use super::image_f32::{cv_round, ImageF32};

/// Pixels closer than this to an image edge are never key points (`SIFT_IMG_BORDER`).
pub const IMG_BORDER: usize = 5;

/// Refinement steps before an extremum is given up (`SIFT_MAX_INTERP_STEPS`).
pub const MAX_INTERP_STEPS: usize = 5;

/// An extremum that survived refinement, the contrast test and the edge test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extremum {
    /// Octave index, 0 = the x2 up-sampled base.
    pub octave: usize,
    /// DoG layer after refinement, in `1..=nOctaveLayers`.
    pub layer: usize,
    /// Integer row and column in the octave after refinement.
    pub r: usize,
    pub c: usize,
    /// Position in the base (up-sampled) image: `(c + xc, r + xr) * 2^octave`.
    pub x: f32,
    pub y: f32,
    /// `sigma * 2^((layer + xi) / nOctaveLayers) * 2^octave * 2`.
    pub size: f32,
    /// `|D(x̂)|`, the interpolated DoG contrast on the 0..1 scale.
    pub response: f32,
    /// OpenCV's packed `octave + (layer << 8) + (cvRound((xi + 0.5) * 255) << 16)`.
    pub octave_code: i32,
}

/// The thresholds of one detection (OpenCV passes them to the kernel as float).
#[derive(Clone, Copy, Debug)]
pub struct ExtremaParams {
    pub n_octave_layers: usize,
    pub contrast_threshold: f32,
    pub edge_threshold: f32,
    pub sigma: f32,
}

/// Is `val` a DoG extremum over its 26 neighbours? OpenCV's test is non-strict: a positive
/// value must be `>=` every neighbour, a negative one `<=` every neighbour. The same-layer
/// neighbours are tested first, which rejects most pixels after a comparison or two.
#[inline]
fn is_extremum(
    val: f32,
    prev: &ImageF32,
    cur: &ImageF32,
    next: &ImageF32,
    r: usize,
    c: usize,
) -> bool {
    let w = cur.width;
    let centre = r * w + c;
    let ring = [
        centre - 1,
        centre + 1,
        centre - w - 1,
        centre - w,
        centre - w + 1,
        centre + w - 1,
        centre + w,
        centre + w + 1,
    ];
    let beats = |v: f32| if val > 0.0 { val >= v } else { val <= v };
    ring.iter().all(|&i| beats(cur.data[i]))
        && [next, prev]
            .iter()
            .all(|img| beats(img.data[centre]) && ring.iter().all(|&i| beats(img.data[i])))
}

/// Every refined extremum of one DoG layer `i` (in `1..=nOctaveLayers`) of octave `o`, in
/// raster order of the candidate pixel. The pre-filter is `|D| > threshold` with
/// `threshold = cvFloor(0.5 * contrastThreshold / nOctaveLayers * 255)`.
pub fn layer_extrema(dog: &[ImageF32], o: usize, i: usize, p: &ExtremaParams) -> Vec<Extremum> {
    let threshold =
        (0.5 * f64::from(p.contrast_threshold) / p.n_octave_layers as f64 * 255.0).floor() as f32;
    let (prev, cur, next) = (&dog[i - 1], &dog[i], &dog[i + 1]);
    let (w, h) = (cur.width, cur.height);
    let mut found = Vec::new();
    if w <= 2 * IMG_BORDER || h <= 2 * IMG_BORDER {
        return found;
    }
    let border = IMG_BORDER;
    for r in border..h - border {
        let (row, up, down) = (cur.row(r), cur.row(r - 1), cur.row(r + 1));
        // A branch-free pre-filter over blocks of pixels: above the threshold and an extremum
        // of its 4 same-layer neighbours. Only survivors get the full 26-neighbour test.
        let mut c0 = border;
        while c0 < w - border {
            let c1 = (c0 + 16).min(w - border);
            let mut mask = 0u32;
            for c in c0..c1 {
                let v = row[c];
                let (l, rr, u, d) = (row[c - 1], row[c + 1], up[c], down[c]);
                let max = (v > threshold) & (v >= l) & (v >= rr) & (v >= u) & (v >= d);
                let min = (v < -threshold) & (v <= l) & (v <= rr) & (v <= u) & (v <= d);
                mask |= u32::from(max | min) << (c - c0);
            }
            while mask != 0 {
                let c = c0 + mask.trailing_zeros() as usize;
                mask &= mask - 1;
                if is_extremum(row[c], prev, cur, next, r, c) {
                    if let Some(e) = adjust_local_extremum(dog, o, i, r, c, p) {
                        found.push(e);
                    }
                }
            }
            c0 = c1;
        }
    }
    found
}

/// Solves `H x = b` for a 3x3 float matrix the way `Matx33f::solve(b, DECOMP_LU)` does:
/// OpenCV specialises 3x3 systems to Cramer's rule, and returns zeros for `det == 0`.
pub fn solve3(a: &[[f32; 3]; 3], b: [f32; 3]) -> [f32; 3] {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[2][1] * a[1][2])
        - a[0][1] * (a[1][0] * a[2][2] - a[2][0] * a[1][2])
        + a[0][2] * (a[1][0] * a[2][1] - a[2][0] * a[1][1]);
    if det == 0.0 {
        return [0.0; 3];
    }
    let d = 1.0 / det;
    [
        d * (b[0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (b[1] * a[2][2] - a[1][2] * b[2])
            + a[0][2] * (b[1] * a[2][1] - a[1][1] * b[2])),
        d * (a[0][0] * (b[1] * a[2][2] - a[1][2] * b[2])
            - b[0] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * b[2] - b[1] * a[2][0])),
        d * (a[0][0] * (a[1][1] * b[2] - b[1] * a[2][1])
            - a[0][1] * (a[1][0] * b[2] - b[1] * a[2][0])
            + b[0] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])),
    ]
}

/// Scales turning DoG differences (0..255) into derivatives of D/255: central first
/// differences `x 0.5`, second differences `x 1`, cross differences `x 0.25`.
struct DerivScales {
    img: f32,
    first: f32,
    second: f32,
    cross: f32,
}

const SCALES: DerivScales = DerivScales {
    img: 1.0 / 255.0,
    first: 1.0 / 255.0 * 0.5,
    second: 1.0 / 255.0,
    cross: 1.0 / 255.0 * 0.25,
};

/// Gradient `(dx, dy, ds)` of D/255 at `(r, c)` of layer `img` between `prev` and `next`.
fn gradient(prev: &ImageF32, img: &ImageF32, next: &ImageF32, r: usize, c: usize) -> [f32; 3] {
    [
        (img.at(c + 1, r) - img.at(c - 1, r)) * SCALES.first,
        (img.at(c, r + 1) - img.at(c, r - 1)) * SCALES.first,
        (next.at(c, r) - prev.at(c, r)) * SCALES.first,
    ]
}

/// The spatial part `(dxx, dyy, dxy)` of the Hessian of D/255.
fn hessian_xy(img: &ImageF32, r: usize, c: usize) -> (f32, f32, f32) {
    let v2 = img.at(c, r) * 2.0;
    let dxx = (img.at(c + 1, r) + img.at(c - 1, r) - v2) * SCALES.second;
    let dyy = (img.at(c, r + 1) + img.at(c, r - 1) - v2) * SCALES.second;
    let dxy = (img.at(c + 1, r + 1) - img.at(c - 1, r + 1) - img.at(c + 1, r - 1)
        + img.at(c - 1, r - 1))
        * SCALES.cross;
    (dxx, dyy, dxy)
}

/// Lowe's interpolation of an extremum (eq. 3): up to 5 Newton steps `x̂ = -H⁻¹ ∇D`, moving
/// to the rounded offset while any component is >= 0.5, then the contrast test
/// `|D(x̂)| * nOctaveLayers >= contrastThreshold` (eq. 3's `D + ½ ∇Dᵀ x̂`) and the edge test
/// `tr² * r < (r + 1)² * det` with `det > 0` (eq. 4-5). `None` if rejected.
pub fn adjust_local_extremum(
    dog: &[ImageF32],
    o: usize,
    layer0: usize,
    r0: usize,
    c0: usize,
    p: &ExtremaParams,
) -> Option<Extremum> {
    let n_layers = p.n_octave_layers;
    let (cols, rows) = (dog[layer0].width as i64, dog[layer0].height as i64);
    let (mut layer, mut r, mut c) = (layer0 as i64, r0 as i64, c0 as i64);
    let (mut xi, mut xr, mut xc) = (0.0f32, 0.0f32, 0.0f32);
    let mut converged = false;
    for _ in 0..MAX_INTERP_STEPS {
        let (ul, ur, uc) = (layer as usize, r as usize, c as usize);
        let (prev, img, next) = (&dog[ul - 1], &dog[ul], &dog[ul + 1]);
        let d_d = gradient(prev, img, next, ur, uc);
        let v2 = img.at(uc, ur) * 2.0;
        let (dxx, dyy, dxy) = hessian_xy(img, ur, uc);
        let dss = (next.at(uc, ur) + prev.at(uc, ur) - v2) * SCALES.second;
        let dxs = (next.at(uc + 1, ur) - next.at(uc - 1, ur) - prev.at(uc + 1, ur)
            + prev.at(uc - 1, ur))
            * SCALES.cross;
        let dys = (next.at(uc, ur + 1) - next.at(uc, ur - 1) - prev.at(uc, ur + 1)
            + prev.at(uc, ur - 1))
            * SCALES.cross;
        let h = [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]];
        let x = solve3(&h, d_d);
        xi = -x[2];
        xr = -x[1];
        xc = -x[0];
        if xi.abs() < 0.5 && xr.abs() < 0.5 && xc.abs() < 0.5 {
            converged = true;
            break;
        }
        let limit = (i32::MAX / 3) as f32;
        if xi.abs() > limit
            || xr.abs() > limit
            || xc.abs() > limit
            || xi.is_nan()
            || xr.is_nan()
            || xc.is_nan()
        {
            return None;
        }
        c += cv_round(f64::from(xc));
        r += cv_round(f64::from(xr));
        layer += cv_round(f64::from(xi));
        let border = IMG_BORDER as i64;
        if layer < 1
            || layer > n_layers as i64
            || c < border
            || c >= cols - border
            || r < border
            || r >= rows - border
        {
            return None;
        }
    }
    if !converged {
        return None;
    }

    let (ul, ur, uc) = (layer as usize, r as usize, c as usize);
    let (prev, img, next) = (&dog[ul - 1], &dog[ul], &dog[ul + 1]);
    let d_d = gradient(prev, img, next, ur, uc);
    let t = d_d[0] * xc + d_d[1] * xr + d_d[2] * xi;
    let contr = img.at(uc, ur) * SCALES.img + t * 0.5;
    if contr.abs() * (n_layers as f32) < p.contrast_threshold {
        return None;
    }
    let (dxx, dyy, dxy) = hessian_xy(img, ur, uc);
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let e = p.edge_threshold;
    if det <= 0.0 || tr * tr * e >= (e + 1.0) * (e + 1.0) * det {
        return None;
    }

    let scale = (1u32 << o) as f32;
    let xi_code = cv_round((f64::from(xi) + 0.5) * 255.0) as i32;
    Some(Extremum {
        octave: o,
        layer: ul,
        r: ur,
        c: uc,
        x: (uc as f32 + xc) * scale,
        y: (ur as f32 + xr) * scale,
        size: p.sigma * 2f32.powf((ul as f32 + xi) / n_layers as f32) * scale * 2.0,
        response: contr.abs(),
        octave_code: o as i32 + ((ul as i32) << 8) + (xi_code << 16),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve3_inverts_a_nonsymmetric_system_and_zeroes_singular_ones() {
        let a = [[4.0, -1.0, 0.5], [2.0, 3.0, -1.0], [0.25, 1.0, 5.0]];
        let want = [1.5f32, -2.0, 0.75];
        let b = [0, 1, 2].map(|i| a[i][0] * want[0] + a[i][1] * want[1] + a[i][2] * want[2]);
        let x = solve3(&a, b);
        for (g, w) in x.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{x:?}");
        }
        let singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]];
        assert_eq!(solve3(&singular, [1.0, 2.0, 3.0]), [0.0; 3]);
    }

    /// A quadratic DoG stack `D = 255 * (peak - a(x-x0)² - b(y-y0)² - q(s-s0)²)` has its
    /// extremum at `(x0, y0, s0)`; refinement must find it to float precision.
    #[test]
    fn refinement_recovers_the_vertex_of_a_quadratic() {
        let (w, h) = (21, 19);
        let (x0, y0, s0) = (10.3f32, 8.8f32, 2.2f32);
        let layers: Vec<ImageF32> = (0..5)
            .map(|s| {
                let mut img = ImageF32::zeros(w, h);
                for y in 0..h {
                    for x in 0..w {
                        let (dx, dy, ds) = (x as f32 - x0, y as f32 - y0, s as f32 - s0);
                        img.data[y * w + x] =
                            255.0 * (0.2 - 0.01 * dx * dx - 0.004 * dy * dy - 0.02 * ds * ds);
                    }
                }
                img
            })
            .collect();
        let p = ExtremaParams {
            n_octave_layers: 3,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            sigma: 1.6,
        };
        // Start one pixel off: the first step must move back to the vertex pixel.
        let e = adjust_local_extremum(&layers, 1, 2, 8, 11, &p).expect("kept");
        assert_eq!((e.layer, e.r, e.c), (2, 9, 10));
        assert!(
            (e.x - 2.0 * x0).abs() < 1e-3 && (e.y - 2.0 * y0).abs() < 1e-3,
            "{e:?}"
        );
        assert!((e.response - 0.2).abs() < 1e-5, "{e:?}");
        let want_size = 1.6 * 2f32.powf(s0 / 3.0) * 2.0 * 2.0;
        assert!((e.size - want_size).abs() < 1e-3, "{e:?}");
        // A ridge (curvature ratio 100 > 10) fails the edge test.
        let ridge: Vec<ImageF32> = layers
            .iter()
            .enumerate()
            .map(|(s, _)| {
                let mut img = ImageF32::zeros(w, h);
                for y in 0..h {
                    for x in 0..w {
                        let (dx, dy, ds) = (x as f32 - x0, y as f32 - y0, s as f32 - s0);
                        img.data[y * w + x] =
                            255.0 * (0.2 - 0.05 * dx * dx - 0.0005 * dy * dy - 0.02 * ds * ds);
                    }
                }
                img
            })
            .collect();
        assert!(adjust_local_extremum(&ridge, 1, 2, 9, 10, &p).is_none());
    }
}
