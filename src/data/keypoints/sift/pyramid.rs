//! SIFT's scale space as OpenCV 4.7 builds it (`sift.dispatch.cpp`): the x2 up-sampled base
//! image, the Gaussian pyramid (`nOctaveLayers + 3` images per octave) and the
//! difference-of-Gaussians pyramid (`nOctaveLayers + 2` per octave), all float32 on 0..255.

use super::super::GrayImage;

/// A float32 image, row-major (`data[y * width + x]`).
#[derive(Clone, Debug, PartialEq)]
pub struct ImageF32 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl ImageF32 {
    /// A zero image of the given size.
    pub fn zeros(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Pixel `(x, y)`.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Row `y` as a slice.
    #[inline]
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// OpenCV's `cvRound` for doubles: round half to even (it compiles to `cvtsd2si`).
#[inline]
pub fn cv_round(v: f64) -> i64 {
    v.round_ties_even() as i64
}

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
    if n % 2 == 0 {
        sum += 1.0;
    }
    let mul = 1.0 / sum;
    let mut kernel = vec![0.0f32; n];
    for (i, v) in values.iter().enumerate() {
        kernel[i] = (v * mul) as f32;
        kernel[n - 1 - i] = (v * mul) as f32;
    }
    kernel[half] = mul as f32;
    if n % 2 == 0 {
        kernel[half + 1] = mul as f32;
    }
    kernel
}

/// `GaussianBlur(src, dst, Size(), sigma, sigma)` on a float image: `ksize = cvRound(8σ+1)|1`
/// (the non-8-bit rule), separable, rows first then columns, `BORDER_REFLECT_101`, float
/// accumulation (OpenCV's `sepFilter2D`). Both passes fold the symmetric kernel, as OpenCV's
/// column filter `SymmColumnVec_32f` does; its row filter sums the taps in order instead,
/// which differs by float rounding only. A 1-pixel-wide axis is not filtered (OpenCV sets
/// that kernel size to 1).
pub fn gaussian_blur(src: &ImageF32, sigma: f64) -> ImageF32 {
    let ksize = (cv_round(sigma * 8.0 + 1.0) | 1) as usize;
    let kernel = gaussian_kernel(ksize, sigma);
    let (w, h) = (src.width, src.height);
    let identity = [1.0f32];
    let kx: &[f32] = if w > 1 { &kernel } else { &identity };
    let ky: &[f32] = if h > 1 { &kernel } else { &identity };
    let (rx, ry) = (kx.len() / 2, ky.len() / 2);

    // Horizontal pass: an extended row with reflected borders, then the folded kernel.
    let mut tmp = Vec::with_capacity(w * h);
    let mut ext = vec![0.0f32; w + 2 * rx];
    for y in 0..h {
        let row = src.row(y);
        ext[rx..rx + w].copy_from_slice(row);
        for i in (0..rx).chain(rx + w..w + 2 * rx) {
            ext[i] = row[reflect101(i as isize - rx as isize, w)];
        }
        let pairs: Vec<(&[f32], &[f32])> = (1..=rx)
            .map(|k| (&ext[rx - k..rx - k + w], &ext[rx + k..rx + k + w]))
            .collect();
        fold_taps(&mut tmp, &ext[rx..rx + w], &pairs, &kx[rx..]);
    }
    let tmp = ImageF32 {
        width: w,
        height: h,
        data: tmp,
    };

    // Vertical pass: reflected row indices, folded kernel.
    let mut dst = Vec::with_capacity(w * h);
    for y in 0..h {
        let pairs: Vec<(&[f32], &[f32])> = (1..=ry)
            .map(|k| {
                let up = reflect101(y as isize - k as isize, h);
                let down = reflect101(y as isize + k as isize, h);
                (tmp.row(up), tmp.row(down))
            })
            .collect();
        fold_taps(&mut dst, tmp.row(y), &pairs, &ky[ry..]);
    }
    ImageF32 {
        width: w,
        height: h,
        data: dst,
    }
}

/// Appends one output row of a symmetric filter to `out`:
/// `half[0]·centre + Σ_k half[k]·(lo_k + hi_k)`, accumulated in float in that order. Works on
/// blocks of 16 pixels so the sums stay in registers (most of SIFT's time is spent here).
fn fold_taps(out: &mut Vec<f32>, centre: &[f32], pairs: &[(&[f32], &[f32])], half: &[f32]) {
    const LANES: usize = 16;
    let n = centre.len();
    let mut x = 0;
    while x + LANES <= n {
        let block = |s: &[f32]| -> [f32; LANES] { s[x..x + LANES].try_into().expect("16 lanes") };
        let mut acc = block(centre).map(|v| v * half[0]);
        for (&(lo, hi), &c) in pairs.iter().zip(&half[1..]) {
            let (lo, hi) = (block(lo), block(hi));
            for l in 0..LANES {
                acc[l] += (lo[l] + hi[l]) * c;
            }
        }
        out.extend_from_slice(&acc);
        x += LANES;
    }
    for i in x..n {
        let mut acc = centre[i] * half[0];
        for (&(lo, hi), &c) in pairs.iter().zip(&half[1..]) {
            acc += (lo[i] + hi[i]) * c;
        }
        out.push(acc);
    }
}

/// `resize(gray, 2W x 2H, INTER_LINEAR)` of the 8-bit image converted to float: every output
/// pixel mixes its two nearest source pixels per axis with weights 3/4 and 1/4
/// (`fx = (dx + 0.5)/2 - 0.5`), and the outermost output rows/columns copy the edge.
/// All products are exact in float32, so the order of operations does not matter.
pub fn upsample2x(img: &GrayImage) -> ImageF32 {
    let (h, w) = img.dim();
    let (w2, h2) = (2 * w, 2 * h);
    // Per output index: source indices and weights along one axis.
    let taps = |n: usize, d: usize| -> (usize, usize, f32) {
        let f = (d as f64 + 0.5) * 0.5 - 0.5;
        let s = f.floor();
        if s < 0.0 {
            (0, 0, 0.0)
        } else if s as usize >= n - 1 {
            (n - 1, n - 1, 0.0)
        } else {
            (s as usize, s as usize + 1, (f - s) as f32)
        }
    };
    let xt: Vec<_> = (0..w2).map(|d| taps(w, d)).collect();
    // Horizontal pass into float rows, then vertical mix.
    let mut horiz = ImageF32::zeros(w2, h);
    for y in 0..h {
        let out = &mut horiz.data[y * w2..(y + 1) * w2];
        for (o, &(a, b, f)) in out.iter_mut().zip(&xt) {
            *o = f32::from(img[[y, a]]) * (1.0 - f) + f32::from(img[[y, b]]) * f;
        }
    }
    let mut dst = ImageF32::zeros(w2, h2);
    for d in 0..h2 {
        let (a, b, f) = taps(h, d);
        let (ra, rb) = (horiz.row(a), horiz.row(b));
        let out = &mut dst.data[d * w2..(d + 1) * w2];
        for ((o, &p), &q) in out.iter_mut().zip(ra).zip(rb) {
            *o = p * (1.0 - f) + q * f;
        }
    }
    dst
}

/// OpenCV 5's `enable_precise_upscale`: `warpAffine` with the inverse map `(x/2, y/2)`,
/// bilinear, `BORDER_REFLECT`. Even output pixels copy a source pixel, odd ones average the
/// two neighbours (the last one reflects onto itself), so there is no half-pixel shift.
/// All values are exact in float32.
pub fn upsample2x_precise(img: &GrayImage) -> ImageF32 {
    let (h, w) = img.dim();
    let (w2, h2) = (2 * w, 2 * h);
    let pair = |d: usize, n: usize| (d / 2, (d / 2 + d % 2).min(n - 1));
    let mut dst = ImageF32::zeros(w2, h2);
    for y in 0..h2 {
        let (ya, yb) = pair(y, h);
        for x in 0..w2 {
            let (xa, xb) = pair(x, w);
            let s = |yy: usize, xx: usize| f32::from(img[[yy, xx]]);
            dst.data[y * w2 + x] = 0.25 * (s(ya, xa) + s(ya, xb)) + 0.25 * (s(yb, xa) + s(yb, xb));
        }
    }
    dst
}

/// `resize(src, Size(W/2, H/2), INTER_NEAREST)`: pixel `(2x, 2y)`.
pub fn downsample_nearest(src: &ImageF32) -> ImageF32 {
    let (w, h) = (src.width / 2, src.height / 2);
    let mut dst = ImageF32::zeros(w, h);
    for y in 0..h {
        let row = src.row(2 * y);
        for (x, o) in dst.data[y * w..(y + 1) * w].iter_mut().enumerate() {
            *o = row[2 * x];
        }
    }
    dst
}

/// The incremental blur sigmas of one octave (`buildGaussianPyramid`, in double):
/// `sig[0] = σ`, `sig[i] = sqrt((σ k^i)² - (σ k^(i-1))²)` with `k = 2^(1/nOctaveLayers)`.
pub fn octave_sigmas(sigma: f64, n_octave_layers: usize) -> Vec<f64> {
    let k = 2f64.powf(1.0 / n_octave_layers as f64);
    let mut sig = vec![sigma; n_octave_layers + 3];
    for (i, s) in sig.iter_mut().enumerate().skip(1) {
        let prev = k.powf((i - 1) as f64) * sigma;
        let total = prev * k;
        *s = (total * total - prev * prev).sqrt();
    }
    sig
}

/// The Gaussian pyramid, `octaves[o][i]`, `i` in `0..nOctaveLayers+3`. Octave 0 starts at
/// `base`; octave `o` starts at image `nOctaveLayers` of octave `o-1`, halved by
/// [`downsample_nearest`]; image `i` is image `i-1` blurred by `octave_sigmas()[i]`.
pub fn gaussian_pyramid(
    base: ImageF32,
    n_octaves: usize,
    n_octave_layers: usize,
    sigma: f64,
) -> Vec<Vec<ImageF32>> {
    let sig = octave_sigmas(sigma, n_octave_layers);
    let mut pyr: Vec<Vec<ImageF32>> = Vec::with_capacity(n_octaves);
    let mut base = Some(base);
    for o in 0..n_octaves {
        let first = match (pyr.last(), base.take()) {
            (_, Some(b)) => b,
            (Some(prev), None) => downsample_nearest(&prev[n_octave_layers]),
            (None, None) => unreachable!("octave 0 takes the base image"),
        };
        let mut octave = vec![first];
        for s in &sig[1..] {
            let next = gaussian_blur(octave.last().expect("octave is never empty"), *s);
            octave.push(next);
        }
        debug_assert_eq!(octave.len(), n_octave_layers + 3, "octave {o}");
        pyr.push(octave);
    }
    pyr
}

/// The difference-of-Gaussians pyramid: `D_i = G_{i+1} - G_i` per octave (`buildDoGPyramid`).
pub fn dog_pyramid(gauss: &[Vec<ImageF32>]) -> Vec<Vec<ImageF32>> {
    gauss
        .iter()
        .map(|octave| {
            octave
                .windows(2)
                .map(|pair| {
                    let (a, b) = (&pair[0], &pair[1]);
                    let data = b.data.iter().zip(&a.data).map(|(&q, &p)| q - p).collect();
                    ImageF32 {
                        width: a.width,
                        height: a.height,
                        data,
                    }
                })
                .collect()
        })
        .collect()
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
    fn octave_sigmas_are_the_documented_increments() {
        let s = octave_sigmas(1.6, 3);
        let want = [1.6, 1.2262735, 1.5450077, 1.9465878, 2.452547, 3.0900155];
        for (a, b) in s.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn upsample2x_uses_quarter_weights_and_clamped_edges() {
        let img = GrayImage::from_shape_vec((2, 3), vec![0, 40, 80, 100, 140, 180]).unwrap();
        let up = upsample2x(&img);
        assert_eq!((up.width, up.height), (6, 4));
        // First row: edge copy, then 3/4-1/4 mixes, then edge copy.
        assert_eq!(up.row(0), &[0.0, 10.0, 30.0, 50.0, 70.0, 80.0]);
        // Row 1 mixes source rows 0 and 1 with weights 3/4, 1/4.
        assert_eq!(up.at(0, 1), 25.0);
        assert_eq!(up.at(5, 3), 180.0);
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
