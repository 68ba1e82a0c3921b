//! `cv.goodFeaturesToTrack(img, maxCorners=500, qualityLevel=0.01, minDistance=10)` of OpenCV 4.7
//! (`imgproc/src/featureselect.cpp`, `corner.cpp`), bit-exact on the machine the fixtures came from.
//!
//! 1. `cornerMinEigenVal` ([`corner_min_eigen_val`]): Sobel 3x3 derivatives scaled by
//!    `1 / (4 * blockSize * 255)`, products summed over an unnormalised `blockSize` box
//!    (`BORDER_REFLECT_101`), `λ = (a + c) - sqrt((a - c)² + b²)` with `a = ΣDx²/2`, `b = ΣDxDy`,
//!    `c = ΣDy²/2`.
//! 2. `λ` is zeroed where `λ <= qualityLevel * max λ` (the threshold is strict).
//! 3. Candidates: `1 <= x <= W - 2`, `1 <= y <= H - 2`, `λ != 0` and `λ` equal to its 3x3 dilation
//!    (plateaus all count).
//! 4. Sorted by `λ` descending; ties go to the later raster position first (OpenCV compares the
//!    pointers).
//! 5. Greedy: a candidate closer than `minDistance` (squared distance `<`) to an accepted corner is
//!    skipped, found through a grid of `cvRound(minDistance)` cells; stop at `maxCorners`.
//!
//! Floating point: OpenCV's x86-64 wheels run the dispatched AVX2 filters, which use fused
//! multiply-adds. The Sobel arithmetic below reproduces them (`Dx = fma(r₀ + r₂, s, round(2s r₁))`
//! on row differences `r`; `Dy` = difference of rows filtered as `fma(p₂, s, fma(p₁, 2s, s p₀))`),
//! and the box sums are OpenCV's double-precision running column sums. `cv.cornerMinEigenVal`
//! output is matched bit for bit on the committed fixtures. A build of OpenCV without FMA rounds
//! `Dx`, `Dy` differently in the last bit.

use ndarray::{Array2, ArrayView2};

use super::KeyPoint;

/// Parameters of `cv::goodFeaturesToTrack`, with OpenCV's names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GfttParams {
    /// `maxCorners` (0 = no limit).
    pub max_corners: usize,
    /// `qualityLevel`.
    pub quality_level: f64,
    /// `minDistance` (Euclidean, pixels).
    pub min_distance: f64,
    /// `blockSize`: the box over which gradient products are summed.
    pub block_size: usize,
    /// `gradientSize`: Sobel aperture; only 3 is implemented.
    pub gradient_size: usize,
    /// `useHarrisDetector`: rank by `det - k tr²` of the summed products instead of `λ_min`.
    pub use_harris_detector: bool,
    /// `k` of the Harris measure.
    pub k: f64,
}

impl Default for GfttParams {
    /// FocusFlow's call `goodFeaturesToTrack(img, 500, 0.01, 10)` with OpenCV's other defaults.
    fn default() -> Self {
        GfttParams {
            max_corners: 500,
            quality_level: 0.01,
            min_distance: 10.0,
            block_size: 3,
            gradient_size: 3,
            use_harris_detector: false,
            k: 0.04,
        }
    }
}

/// Parameters GFTT cannot run with.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GfttError {
    /// Only the 3x3 Sobel aperture is implemented.
    #[error("gradientSize {0} is not supported (only 3)")]
    GradientSize(usize),
    /// `blockSize` must be at least 1.
    #[error("blockSize must be >= 1")]
    BlockSize,
}

/// `borderInterpolate(i, n, BORDER_REFLECT_101)` for `-n < i < 2n - 1`.
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

/// `fma(a, b, c)` in f32, correctly rounded: through f64 (the product is exact there), with the
/// one double-rounding hazard (an f64 sum landing exactly between two f32 values) sent to
/// `f32::mul_add`, which is a slow library call on CPUs built without FMA.
#[inline]
fn fma32(a: f32, b: f32, c: f32) -> f32 {
    let r = f64::from(a) * f64::from(b) + f64::from(c);
    if r.to_bits() & 0x1FFF_FFFF == 0x1000_0000 {
        a.mul_add(b, c)
    } else {
        r as f32
    }
}

/// `Sobel(img, CV_32F, 1, 0, 3, scale)` and `Sobel(img, CV_32F, 0, 1, 3, scale)` with
/// `BORDER_REFLECT_101`, in OpenCV's FMA arithmetic (see the module doc).
pub fn sobel3(img: &ArrayView2<u8>, scale: f32) -> (Array2<f32>, Array2<f32>) {
    let (h, w) = img.dim();
    let (ph, pw) = (h + 2, w + 2);
    // The image with a 1-pixel reflect-101 border, as f32.
    let mut p = vec![0f32; ph * pw];
    let (left, right) = (reflect101(-1, w), reflect101(w as isize, w));
    for y in 0..ph {
        let src = img.row(reflect101(y as isize - 1, h));
        let dst = &mut p[y * pw..(y + 1) * pw];
        for (d, &v) in dst[1..=w].iter_mut().zip(src.iter()) {
            *d = f32::from(v);
        }
        dst[0] = f32::from(src[left]);
        dst[w + 1] = f32::from(src[right]);
    }
    let s2 = 2.0 * scale;
    // Dx: row differences, then the [s, 2s, s] column kernel.
    let mut diff = vec![0f32; ph * w];
    // Dy: rows filtered with [s, 2s, s], then the [-1, 0, 1] column kernel.
    let mut smooth = vec![0f32; ph * w];
    for y in 0..ph {
        let row = &p[y * pw..(y + 1) * pw];
        for x in 0..w {
            diff[y * w + x] = row[x + 2] - row[x];
            let acc = scale * row[x];
            let acc = fma32(row[x + 1], s2, acc);
            smooth[y * w + x] = fma32(row[x + 2], scale, acc);
        }
    }
    let mut dx = vec![0f32; h * w];
    let mut dy = vec![0f32; h * w];
    for y in 0..h {
        for x in 0..w {
            let (t, m, b) = (y * w + x, (y + 1) * w + x, (y + 2) * w + x);
            dx[t] = fma32(diff[t] + diff[b], scale, s2 * diff[m]);
            dy[t] = smooth[b] - smooth[t];
        }
    }
    let shape = (h, w);
    (
        Array2::from_shape_vec(shape, dx).expect("h*w"),
        Array2::from_shape_vec(shape, dy).expect("h*w"),
    )
}

/// Unnormalised `block x block` box sum (`boxFilter(..., normalize=false, BORDER_REFLECT_101)`)
/// of a row-major `h x w` plane: row sums and a running column sum, both in double as OpenCV's
/// `RowSum`/`ColumnSum`.
pub fn box_sum(src: &[f32], h: usize, w: usize, block: usize) -> Vec<f32> {
    let before = (block / 2) as isize;
    let cols: Vec<usize> = (0..w + block - 1)
        .map(|x| reflect101(x as isize - before, w))
        .collect();
    // Row sums of padded row `yy`, written into `dst`.
    let row_sum = |yy: usize, dst: &mut [f64]| {
        let sy = reflect101(yy as isize - before, h);
        let srow = &src[sy * w..(sy + 1) * w];
        for (x, o) in dst.iter_mut().enumerate() {
            let inside = x >= before as usize && x + block - (before as usize) <= w;
            *o = if inside {
                let start = x - before as usize;
                srow[start..start + block]
                    .iter()
                    .fold(0.0f64, |s, &v| s + f64::from(v))
            } else {
                cols[x..x + block]
                    .iter()
                    .fold(0.0f64, |s, &c| s + f64::from(srow[c]))
            };
        }
    };
    // A ring of `block` row sums: padded row r lives in ring[r % block].
    let mut ring = vec![vec![0.0f64; w]; block];
    let mut out = vec![0f32; h * w];
    let mut sum = vec![0.0f64; w];
    for (r, row) in ring.iter_mut().enumerate().take(block - 1) {
        row_sum(r, row);
        for (s, v) in sum.iter_mut().zip(row.iter()) {
            *s += v;
        }
    }
    for y in 0..h {
        let add = y + block - 1;
        row_sum(add, &mut ring[add % block]);
        let (add, sub) = (&ring[add % block], &ring[y % block]);
        let dst = &mut out[y * w..(y + 1) * w];
        for x in 0..w {
            sum[x] += add[x];
            dst[x] = sum[x] as f32;
            sum[x] -= sub[x];
        }
    }
    out
}

/// The corner measure of every pixel: `cornerMinEigenVal(img, blockSize, 3)` or, with
/// `use_harris_detector`, `cornerHarris(img, blockSize, 3, k)` (`a c - b² - k (a + c)²` on the raw
/// sums; that variant is not parity-checked).
pub fn corner_min_eigen_val(img: &ArrayView2<u8>, params: &GfttParams) -> Array2<f32> {
    let scale = (1.0 / (f64::from(1u32 << 2) * params.block_size as f64 * 255.0)) as f32;
    let (h, w) = img.dim();
    let (dx, dy) = sobel3(img, scale);
    let (dx, dy) = (
        dx.as_slice().expect("standard"),
        dy.as_slice().expect("standard"),
    );
    let prod = |f: fn(f32, f32) -> f32| -> Vec<f32> {
        dx.iter().zip(dy).map(|(&x, &y)| f(x, y)).collect()
    };
    let bs = params.block_size;
    let a = box_sum(&prod(|x, _| x * x), h, w, bs);
    let b = box_sum(&prod(|x, y| x * y), h, w, bs);
    let c = box_sum(&prod(|_, y| y * y), h, w, bs);
    let k = params.k as f32;
    let eig: Vec<f32> = a
        .iter()
        .zip(&b)
        .zip(&c)
        .map(|((&a, &b), &c)| {
            if params.use_harris_detector {
                a * c - b * b - k * (a + c) * (a + c)
            } else {
                let (a, c) = (a * 0.5, c * 0.5);
                (a + c) - ((a - c) * (a - c) + b * b).sqrt()
            }
        })
        .collect();
    Array2::from_shape_vec((h, w), eig).expect("h*w")
}

/// Detects good features to track; `response` is the corner measure, coordinates are integers.
pub fn detect_gftt(img: &ArrayView2<u8>, params: &GfttParams) -> Result<Vec<KeyPoint>, GfttError> {
    if params.gradient_size != 3 {
        return Err(GfttError::GradientSize(params.gradient_size));
    }
    if params.block_size == 0 {
        return Err(GfttError::BlockSize);
    }
    let (h, w) = img.dim();
    if h < 3 || w < 3 {
        return Ok(Vec::new());
    }
    let mut eig = corner_min_eigen_val(img, params);
    let max_val = eig.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    // THRESH_TOZERO with the threshold cast to float: keep only v > thresh.
    let thresh = (f64::from(max_val) * params.quality_level) as f32;
    eig.mapv_inplace(|v| if v > thresh { v } else { 0.0 });
    // Candidates: non-zero local maxima of the 3x3 dilation (out-of-image ignored).
    let e = eig.as_slice().expect("standard layout");
    let mut cand: Vec<(f32, usize)> = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let v = e[i];
            if v == 0.0 {
                continue;
            }
            let rows = [
                &e[i - w - 1..i - w + 2],
                &e[i - 1..i + 2],
                &e[i + w - 1..i + w + 2],
            ];
            if rows.iter().all(|r| r.iter().all(|&n| n <= v)) {
                cand.push((v, i));
            }
        }
    }
    cand.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    Ok(select_by_distance(&cand, h, w, params))
}

/// Step 5: greedy selection through the `cvRound(minDistance)` cell grid.
fn select_by_distance(
    cand: &[(f32, usize)],
    h: usize,
    w: usize,
    params: &GfttParams,
) -> Vec<KeyPoint> {
    let mut out = Vec::new();
    let push = |out: &mut Vec<KeyPoint>, v: f32, x: usize, y: usize| {
        out.push(KeyPoint {
            x: x as f32,
            y: y as f32,
            response: v,
            size: params.block_size as f32,
        })
    };
    let full = |out: &Vec<KeyPoint>| params.max_corners > 0 && out.len() == params.max_corners;
    // Below 1 (or NaN) OpenCV skips the distance test.
    if params.min_distance.is_nan() || params.min_distance < 1.0 {
        for &(v, ofs) in cand {
            push(&mut out, v, ofs % w, ofs / w);
            if full(&out) {
                break;
            }
        }
        return out;
    }
    let cell = params.min_distance.round_ties_even() as usize;
    let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
    let mut grid: Vec<Vec<(f32, f32)>> = vec![Vec::new(); gw * gh];
    let min_d2 = params.min_distance * params.min_distance;
    for &(v, ofs) in cand {
        let (x, y) = (ofs % w, ofs / w);
        let (cx, cy) = (x / cell, y / cell);
        let near = (cy.saturating_sub(1)..=(cy + 1).min(gh - 1)).any(|gy| {
            (cx.saturating_sub(1)..=(cx + 1).min(gw - 1)).any(|gx| {
                grid[gy * gw + gx].iter().any(|&(px, py)| {
                    let (dx, dy) = (x as f32 - px, y as f32 - py);
                    f64::from(dx * dx + dy * dy) < min_d2
                })
            })
        });
        if !near {
            grid[cy * gw + cx].push((x as f32, y as f32));
            push(&mut out, v, x, y);
            if full(&out) {
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_indices() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(-2, 5), 2);
        assert_eq!(reflect101(-1, 1), 0);
    }

    #[test]
    fn box_sum_of_a_small_grid() {
        // Reflect-101 padding of [[1, 2], [3, 4]] is [[4,3,4,3],[2,1,2,1],[4,3,4,3],[2,1,2,1]];
        // the 3x3 sum at (0, 0) covers 4+3+4 + 2+1+2 + 4+3+4 = 27.
        let s = box_sum(&[1.0f32, 2.0, 3.0, 4.0], 2, 2, 3);
        assert_eq!(s, vec![27.0f32, 24.0, 21.0, 18.0]);
    }

    #[test]
    fn ties_prefer_the_later_raster_position_and_distance_is_strict() {
        // Two equal maxima 10 px apart on one row: both kept (distance^2 = 100 is not < 100);
        // at 9 px only the later one (larger x) survives.
        let cand = [(1.0f32, 2 * 40 + 25), (1.0, 2 * 40 + 15)];
        let p = GfttParams::default();
        assert_eq!(select_by_distance(&cand, 5, 40, &p).len(), 2);
        let mut cand = vec![(1.0f32, 2 * 40 + 16), (1.0, 2 * 40 + 25)];
        cand.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
        let kept = select_by_distance(&cand, 5, 40, &p);
        assert_eq!(kept.len(), 1);
        assert_eq!((kept[0].x, kept[0].y), (25.0, 2.0));
    }

    #[test]
    fn min_distance_below_one_or_nan_skips_the_distance_test() {
        let cand = [(1.0f32, 2 * 40 + 16), (0.5, 2 * 40 + 17)];
        for d in [0.0, 0.5, f64::NAN] {
            let p = GfttParams {
                min_distance: d,
                ..GfttParams::default()
            };
            assert_eq!(
                select_by_distance(&cand, 5, 40, &p).len(),
                2,
                "minDistance {d}"
            );
        }
    }

    #[test]
    fn bad_gradient_size_is_an_error() {
        let img = ndarray::Array2::<u8>::zeros((8, 8));
        let p = GfttParams {
            gradient_size: 5,
            ..GfttParams::default()
        };
        assert_eq!(
            detect_gftt(&img.view(), &p),
            Err(GfttError::GradientSize(5))
        );
    }
}
