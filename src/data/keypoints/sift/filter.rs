//! `cv::GaussianBlur` on float32 images, reproducing OpenCV 4.7's arithmetic bit for bit on
//! x86-64 with AVX2 (the path its `sepFilter2D` takes there: `RowVec_32f_AVX` and
//! `SymmColumnVec_32f_Symm_AVX`, `modules/imgproc/src/filter.avx2.cpp`).
//!
//! The order of the float operations matters for bit-exactness, so it is spelled out:
//! * rows: `s = 0; s = fma(src[x+k], k_k, s)` for `k = 0..n`, in order;
//! * columns: `s = c·k_0; s = fma(up_k + down_k, k_k, s)` for `k = 1..=n/2` (OpenCV's
//!   16-wide blocks use FMA; the compiler contracts its 4-wide and scalar tails to the same).
//!
//! `f32::mul_add` is a fused multiply-add on every CPU; on CPUs with the FMA instruction the
//! whole filter is compiled for it (chosen at run time), otherwise the same results come
//! more slowly from the library routine.

use super::image_f32::{cv_round, ImageF32};

/// OpenCV's `borderInterpolate(p, len, BORDER_REFLECT_101)`: `gfedcb|abcdefgh|gfedcba`,
/// repeated while the index is still outside (kernels wider than the image).
pub fn reflect101(p: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    let mut p = p;
    while p < 0 || p >= n {
        p = if p < 0 { -p } else { 2 * n - 2 - p };
    }
    p as usize
}

/// `cv::getGaussianKernel(n, sigma, CV_32F)` (its bit-exact double path, then cast to f32):
/// `k_i ∝ exp(-(i - (n-1)/2)² / (2σ²))`, normalised to sum 1 with the centre tap `1/sum`.
pub fn gaussian_kernel(n: usize, sigma: f64) -> Vec<f32> {
    // OpenCV works with the doubled offset x = 2i - (n-1) and scale -0.125/σ².
    let scale2x = -0.125 / (sigma * sigma);
    let half = (n - 1) / 2;
    let values: Vec<f64> = (0..half)
        .map(|i| {
            let x = (2 * i) as f64 - (n - 1) as f64;
            (x * x * scale2x).exp()
        })
        .collect();
    let mut sum = 2.0 * values.iter().sum::<f64>() + 1.0;
    if n.is_multiple_of(2) {
        sum += 1.0;
    }
    let mul = 1.0 / sum;
    let mut kernel = vec![0.0f32; n];
    for (i, v) in values.iter().enumerate() {
        kernel[i] = (v * mul) as f32;
        kernel[n - 1 - i] = (v * mul) as f32;
    }
    kernel[half] = mul as f32;
    if n.is_multiple_of(2) {
        kernel[half + 1] = mul as f32;
    }
    kernel
}

/// `GaussianBlur(src, dst, Size(), sigma, sigma)` on a float image: `ksize = cvRound(8σ+1)|1`
/// (the non-8-bit rule), separable, rows first then columns, `BORDER_REFLECT_101`, with the
/// float operation order of the module doc. A 1-pixel-wide axis is not filtered (OpenCV sets
/// that kernel size to 1).
pub fn gaussian_blur(src: &ImageF32, sigma: f64) -> ImageF32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 and FMA, checked just above.
        return unsafe { gaussian_blur_fma(src, sigma) };
    }
    gaussian_blur_impl(src, sigma)
}

/// [`gaussian_blur_impl`] compiled with AVX2 + FMA, so `mul_add` is one instruction.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gaussian_blur_fma(src: &ImageF32, sigma: f64) -> ImageF32 {
    gaussian_blur_impl(src, sigma)
}

#[inline(always)]
fn gaussian_blur_impl(src: &ImageF32, sigma: f64) -> ImageF32 {
    let ksize = (cv_round(sigma * 8.0 + 1.0) | 1) as usize;
    let kernel = gaussian_kernel(ksize, sigma);
    let (w, h) = (src.width, src.height);
    let identity = [1.0f32];
    let kx: &[f32] = if w > 1 { &kernel } else { &identity };
    let ky: &[f32] = if h > 1 { &kernel } else { &identity };
    let (rx, ry) = (kx.len() / 2, ky.len() / 2);

    // Horizontal pass over a row extended by reflected borders.
    let mut tmp = Vec::with_capacity(w * h);
    let mut ext = vec![0.0f32; w + 2 * rx];
    for y in 0..h {
        let row = src.row(y);
        ext[rx..rx + w].copy_from_slice(row);
        for i in (0..rx).chain(rx + w..w + 2 * rx) {
            ext[i] = row[reflect101(i as isize - rx as isize, w)];
        }
        row_filter(&mut tmp, &ext, kx, w);
    }
    let tmp = ImageF32 {
        width: w,
        height: h,
        data: tmp,
    };

    // Vertical pass with reflected row indices.
    let mut dst = Vec::with_capacity(w * h);
    let mut pairs: Vec<(&[f32], &[f32])> = Vec::with_capacity(ry);
    for y in 0..h {
        pairs.clear();
        pairs.extend((1..=ry).map(|k| {
            let up = reflect101(y as isize - k as isize, h);
            let down = reflect101(y as isize + k as isize, h);
            (tmp.row(up), tmp.row(down))
        }));
        column_filter(&mut dst, tmp.row(y), &pairs, &ky[ry..]);
    }
    ImageF32 {
        width: w,
        height: h,
        data: dst,
    }
}

/// Appends `Σ_k kernel[k]·ext[x + k]` for `x < width` to `out`, fused and in tap order,
/// starting from 0. One pass over the (L1-resident) row per tap, which the compiler
/// vectorises.
#[inline(always)]
fn row_filter(out: &mut Vec<f32>, ext: &[f32], kernel: &[f32], width: usize) {
    let start = out.len();
    out.extend(ext[..width].iter().map(|&e| e.mul_add(kernel[0], 0.0)));
    let row = &mut out[start..];
    for (k, &c) in kernel.iter().enumerate().skip(1) {
        for (o, &e) in row.iter_mut().zip(&ext[k..k + width]) {
            *o = e.mul_add(c, *o);
        }
    }
}

/// Appends one row of the symmetric column filter to `out`:
/// `s = half[0]·centre; s = fma(lo_k + hi_k, half[k], s)` for `k = 1..`.
#[inline(always)]
fn column_filter(out: &mut Vec<f32>, centre: &[f32], pairs: &[(&[f32], &[f32])], half: &[f32]) {
    let start = out.len();
    out.extend(centre.iter().map(|&v| v * half[0]));
    let row = &mut out[start..];
    for (&(lo, hi), &c) in pairs.iter().zip(&half[1..]) {
        for ((o, &a), &b) in row.iter_mut().zip(lo).zip(hi) {
            *o = (a + b).mul_add(c, *o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv_border_interpolate() {
        // gfedcb|abcdefgh|gfedcba for len 8.
        let got: Vec<usize> = (-3..11).map(|p| reflect101(p, 8)).collect();
        assert_eq!(got, vec![3, 2, 1, 0, 1, 2, 3, 4, 5, 6, 7, 6, 5, 4]);
        // Indices far outside a short row bounce until inside.
        assert_eq!(reflect101(-5, 3), 1);
        assert_eq!(reflect101(7, 3), 1);
        assert_eq!(reflect101(4, 1), 0);
    }

    #[test]
    fn gaussian_kernel_is_normalised_and_matches_closed_form() {
        let sigma = 1.2489995996796797; // sqrt(1.6² - 1), SIFT's first blur
        let k = gaussian_kernel(11, sigma);
        let sum: f64 = k.iter().map(|&v| f64::from(v)).sum();
        assert!((sum - 1.0).abs() < 1e-6, "sum {sum}");
        let z: f64 = (-5..=5)
            .map(|i: i32| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
            .sum();
        for (i, &v) in k.iter().enumerate() {
            let x = i as f64 - 5.0;
            let want = (-x * x / (2.0 * sigma * sigma)).exp() / z;
            assert!((f64::from(v) - want).abs() < 1e-7, "tap {i}: {v} vs {want}");
        }
    }

    #[test]
    fn blur_preserves_constants_and_mass_and_is_symmetric() {
        let mut img = ImageF32::zeros(31, 17);
        img.data.iter_mut().for_each(|v| *v = 7.0);
        let b = gaussian_blur(&img, 1.9);
        assert!(b.data.iter().all(|&v| (v - 7.0).abs() < 1e-4));
        // An impulse far from the borders spreads symmetrically and keeps its mass.
        let mut imp = ImageF32::zeros(41, 41);
        imp.data[20 * 41 + 20] = 1.0;
        let b = gaussian_blur(&imp, 2.0);
        let mass: f32 = b.data.iter().sum();
        assert!((mass - 1.0).abs() < 1e-5, "mass {mass}");
        assert_eq!(b.at(17, 20), b.at(23, 20));
        assert_eq!(b.at(20, 16), b.at(20, 24));
    }
}
