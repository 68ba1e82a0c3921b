//! SIFT's scale space as OpenCV 4.7 builds it (`sift.dispatch.cpp`): the x2 up-sampled base
//! image, the Gaussian pyramid (`nOctaveLayers + 3` images per octave) and the
//! difference-of-Gaussians pyramid (`nOctaveLayers + 2` per octave), all float32 on 0..255.

use super::super::GrayImage;
use super::filter::gaussian_blur;
use super::image_f32::ImageF32;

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
    fn precise_upsample_is_pixel_centred_with_reflected_edge() {
        let img = GrayImage::from_shape_vec((2, 3), vec![0, 40, 80, 100, 140, 180]).unwrap();
        let up = upsample2x_precise(&img);
        assert_eq!((up.width, up.height), (6, 4));
        // Even pixels copy the source, odd ones average; the last column reflects onto itself.
        assert_eq!(up.row(0), &[0.0, 20.0, 40.0, 60.0, 80.0, 80.0]);
        assert_eq!(up.row(1), &[50.0, 70.0, 90.0, 110.0, 130.0, 130.0]);
        assert_eq!(up.row(3), up.row(2));
    }

    #[test]
    fn nearest_downsample_takes_even_pixels_and_floors_the_size() {
        let mut img = ImageF32::zeros(5, 3);
        img.data
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = i as f32);
        let d = downsample_nearest(&img);
        assert_eq!((d.width, d.height), (2, 1));
        assert_eq!(d.data, vec![0.0, 2.0]);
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
}
