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

/// `Sobel(img, CV_32F, 1, 0, 3, scale)` and `Sobel(img, CV_32F, 0, 1, 3, scale)` with
/// `BORDER_REFLECT_101`, in OpenCV's FMA arithmetic (see the module doc).
pub fn sobel3(img: &ArrayView2<u8>, scale: f32) -> (Array2<f32>, Array2<f32>) {
    let (h, w) = img.dim();
    let px = |y: isize, x: isize| f32::from(img[[reflect101(y, h), reflect101(x, w)]]);
    let s2 = 2.0 * scale;
    // Dx: row differences, then the [s, 2s, s] column kernel.
    let diff = Array2::from_shape_fn((h + 2, w), |(y, x)| {
        let (y, x) = (y as isize - 1, x as isize);
        px(y, x + 1) - px(y, x - 1)
    });
    let dx = Array2::from_shape_fn((h, w), |(y, x)| {
        (diff[[y, x]] + diff[[y + 2, x]]).mul_add(scale, s2 * diff[[y + 1, x]])
    });
    // Dy: rows filtered with [s, 2s, s], then the [-1, 0, 1] column kernel.
    let smooth = Array2::from_shape_fn((h + 2, w), |(y, x)| {
        let (y, x) = (y as isize - 1, x as isize);
        let acc = scale * px(y, x - 1);
        let acc = px(y, x).mul_add(s2, acc);
        px(y, x + 1).mul_add(scale, acc)
    });
    let dy = Array2::from_shape_fn((h, w), |(y, x)| smooth[[y + 2, x]] - smooth[[y, x]]);
    (dx, dy)
}

/// Unnormalised `block x block` box sum (`boxFilter(..., normalize=false, BORDER_REFLECT_101)`):
/// row sums and a running column sum, both in double as OpenCV's `RowSum`/`ColumnSum`.
pub fn box_sum(src: &Array2<f32>, block: usize) -> Array2<f32> {
    let (h, w) = src.dim();
    let before = (block / 2) as isize;
    let rows = Array2::from_shape_fn((h + block - 1, w), |(y, x)| {
        let yy = reflect101(y as isize - before, h);
        (0..block).fold(0.0f64, |s, k| {
            s + f64::from(src[[yy, reflect101(x as isize + k as isize - before, w)]])
        })
    });
    let mut out = Array2::zeros((h, w));
    let mut sum = vec![0.0f64; w];
    for r in 0..block - 1 {
        for (s, v) in sum.iter_mut().zip(rows.row(r)) {
            *s += v;
        }
    }
    for y in 0..h {
        for x in 0..w {
            sum[x] += rows[[y + block - 1, x]];
            out[[y, x]] = sum[x] as f32;
            sum[x] -= rows[[y, x]];
        }
    }
    out
}

/// The corner measure of every pixel: `cornerMinEigenVal(img, blockSize, 3)` or, with
/// `use_harris_detector`, `cornerHarris(img, blockSize, 3, k)` (`a c - b² - k (a + c)²` on the raw
/// sums; that variant is not parity-checked).
pub fn corner_min_eigen_val(img: &ArrayView2<u8>, params: &GfttParams) -> Array2<f32> {
    let scale = (1.0 / (f64::from(1u32 << 2) * params.block_size as f64 * 255.0)) as f32;
    let (dx, dy) = sobel3(img, scale);
    let a = box_sum(&(&dx * &dx), params.block_size);
    let b = box_sum(&(&dx * &dy), params.block_size);
    let c = box_sum(&(&dy * &dy), params.block_size);
    let k = params.k as f32;
    ndarray::Zip::from(&a)
        .and(&b)
        .and(&c)
        .map_collect(|&a, &b, &c| {
            if params.use_harris_detector {
                a * c - b * b - k * (a + c) * (a + c)
            } else {
                let (a, c) = (a * 0.5, c * 0.5);
                (a + c) - ((a - c) * (a - c) + b * b).sqrt()
            }
        })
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
    let mut cand: Vec<(f32, usize)> = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let v = eig[[y, x]];
            if v == 0.0 {
                continue;
            }
            let is_max = (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| eig[[yy, xx]] <= v));
            if is_max {
                cand.push((v, y * w + x));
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
    if params.min_distance < 1.0 {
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
    use ndarray::array;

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
        let m = array![[1.0f32, 2.0], [3.0, 4.0]];
        let s = box_sum(&m, 3);
        assert_eq!(s, array![[27.0f32, 24.0], [21.0, 18.0]]);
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
