//! SIFT key-point detection reproducing OpenCV 4.7's `cv.SIFT_create()` + `detect` (Lowe
//! 2004; OpenCV's `sift.dispatch.cpp` / `sift.simd.hpp`, float32 pipeline on 0..255).
//!
//! The steps, in order: the x2 up-sampled, blurred base image and the Gaussian and DoG
//! pyramids ([`pyramid`], with OpenCV's float `GaussianBlur` reproduced bit for bit in
//! [`filter`]); DoG extrema with sub-pixel refinement, contrast and edge tests
//! ([`extrema`]); one key point per dominant orientation ([`orientation`]);
//! `KeyPointsFilter::removeDuplicatedSorted`; `retainBest` when `nfeatures > 0`; finally the
//! coordinates are halved back to the input image. Because the up-sampled pixel `X` sits at
//! input coordinate `X/2 - 0.25` but is reported as `X/2`, every point comes out shifted by
//! +0.25 px in x and y, exactly as OpenCV reports it.
//!
//! Single-threaded (no rayon). Measured against OpenCV 4.7 on 16 natural photos: the same
//! points in the same order, positions and sizes within 3e-5 px, angles within 1e-4 degrees.

pub mod extrema;
pub mod filter;
pub mod image_f32;
pub mod orientation;
pub mod pyramid;

use std::cmp::Ordering;

use self::extrema::{layer_extrema, ExtremaParams};
use self::filter::gaussian_blur;
use self::image_f32::{cv_round, ImageF32};
use self::orientation::{dominant_angles, orientation_histogram, ORI_RADIUS, ORI_SIG_FCTR};
use self::pyramid::{dog_pyramid, gaussian_pyramid};
use super::{GrayImage, KeyPoint};

/// The blur the input image is assumed to have already (`SIFT_INIT_SIGMA`).
pub const INIT_SIGMA: f32 = 0.5;

/// `cv::SIFT_create` parameters, with OpenCV's names and defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SiftParams {
    /// Keep only the best `nfeatures` by response (`retainBest`); 0 keeps all.
    pub nfeatures: usize,
    /// DoG layers searched per octave (`nOctaveLayers`).
    pub n_octave_layers: usize,
    /// Minimum `|D(x̂)| * nOctaveLayers` (`contrastThreshold`).
    pub contrast_threshold: f64,
    /// Maximum principal-curvature ratio (`edgeThreshold`).
    pub edge_threshold: f64,
    /// Blur of octave 0's first image (`sigma`).
    pub sigma: f64,
    /// OpenCV 5's pixel-centred up-sampling (`enable_precise_upscale`); 4.7 has only the
    /// legacy resize, which is what FocusFlow's masks used.
    pub enable_precise_upscale: bool,
}

impl Default for SiftParams {
    fn default() -> Self {
        Self {
            nfeatures: 0,
            n_octave_layers: 3,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            sigma: 1.6,
            enable_precise_upscale: false,
        }
    }
}

/// Why a [`SiftParams`] cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SiftParamsError {
    #[error("SIFT nOctaveLayers must be in 1..=32, got {0}")]
    OctaveLayers(usize),
    #[error("SIFT sigma must be positive and finite, got {0}")]
    Sigma(f64),
    #[error("SIFT contrastThreshold and edgeThreshold must be finite, got {0} and {1}")]
    Threshold(f64, f64),
}

impl SiftParams {
    /// Checks the parameters OpenCV would accept and this implementation can run.
    pub fn validate(&self) -> Result<(), SiftParamsError> {
        if !(1..=32).contains(&self.n_octave_layers) {
            return Err(SiftParamsError::OctaveLayers(self.n_octave_layers));
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return Err(SiftParamsError::Sigma(self.sigma));
        }
        if !(self.contrast_threshold.is_finite() && self.edge_threshold.is_finite()) {
            return Err(SiftParamsError::Threshold(
                self.contrast_threshold,
                self.edge_threshold,
            ));
        }
        Ok(())
    }
}

/// A SIFT key point with all the fields OpenCV fills in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SiftKeyPoint {
    /// Position in input-image pixels (with OpenCV's +0.25 px up-sampling shift).
    pub x: f32,
    pub y: f32,
    /// Diameter: `2 * sigma * 2^((layer + xi)/nOctaveLayers)` in input pixels.
    pub size: f32,
    /// Dominant orientation in degrees, `360 - gradient direction`.
    pub angle: f32,
    /// Interpolated `|D|` on the 0..1 scale.
    pub response: f32,
    /// OpenCV's packed octave: low byte the octave as int8 (-1 = up-sampled), then layer,
    /// then the rounded sub-layer offset.
    pub octave: i32,
}

impl From<SiftKeyPoint> for KeyPoint {
    fn from(k: SiftKeyPoint) -> Self {
        KeyPoint {
            x: k.x,
            y: k.y,
            response: k.response,
            size: k.size,
        }
    }
}

/// The number of octaves: `cvRound(log2(min(W, H)) - 2) + 1` of the x2 base image
/// (`firstOctave = -1`); 9 for a 512x384 input.
pub fn num_octaves(base_width: usize, base_height: usize) -> usize {
    let m = base_width.min(base_height);
    if m == 0 {
        return 0;
    }
    let n = cv_round((m as f64).ln() / 2f64.ln() - 2.0) + 1;
    n.max(0) as usize
}

/// `createInitialImage(img, doubleImageSize = true, sigma)`: the gray image as float, up-sampled
/// x2, then blurred by `sqrt(max(σ² - 4 · 0.5², 0.01))` (float32) so that the base has blur
/// `σ` in up-sampled pixels.
pub fn base_image(img: &GrayImage, params: &SiftParams) -> ImageF32 {
    let sigma = params.sigma as f32;
    let sig_diff = (sigma * sigma - INIT_SIGMA * INIT_SIGMA * 4.0)
        .max(0.01)
        .sqrt();
    let up = if params.enable_precise_upscale {
        pyramid::upsample2x_precise(img)
    } else {
        pyramid::upsample2x(img)
    };
    gaussian_blur(&up, f64::from(sig_diff))
}

/// OpenCV's `KeyPoint12_LessThan`: x asc, y asc, size desc, angle asc, response desc,
/// octave desc.
fn keypoint_order(a: &SiftKeyPoint, b: &SiftKeyPoint) -> Ordering {
    let f = |p: f32, q: f32| p.partial_cmp(&q).unwrap_or(Ordering::Equal);
    f(a.x, b.x)
        .then(f(a.y, b.y))
        .then(f(b.size, a.size))
        .then(f(a.angle, b.angle))
        .then(f(b.response, a.response))
        .then(b.octave.cmp(&a.octave))
}

/// `KeyPointsFilter::removeDuplicatedSorted`: sort by `keypoint_order`, then drop every
/// point equal to its predecessor in (x, y, size, angle).
pub fn remove_duplicated_sorted(kps: &mut Vec<SiftKeyPoint>) {
    kps.sort_by(keypoint_order);
    kps.dedup_by(|b, a| a.x == b.x && a.y == b.y && a.size == b.size && a.angle == b.angle);
}

/// `KeyPointsFilter::retainBest(n)`: keep the points whose response is at least the n-th
/// largest (ties at the cut are all kept). Keeps the current order.
pub fn retain_best(kps: &mut Vec<SiftKeyPoint>, n: usize) {
    if kps.len() <= n {
        return;
    }
    if n == 0 {
        kps.clear();
        return;
    }
    let mut responses: Vec<f32> = kps.iter().map(|k| k.response).collect();
    let (_, cut, _) = responses.select_nth_unstable_by(n - 1, |a, b| b.total_cmp(a));
    let cut = *cut;
    kps.retain(|k| k.response >= cut);
}

/// SIFT detection with every OpenCV key-point field, in OpenCV's output order. Invalid
/// parameters (see [`SiftParams::validate`]) and images too small for one octave give no points.
pub fn detect_sift_keypoints(img: &GrayImage, params: &SiftParams) -> Vec<SiftKeyPoint> {
    if params.validate().is_err() || img.is_empty() {
        return Vec::new();
    }
    let base = base_image(img, params);
    let n_octaves = num_octaves(base.width, base.height);
    if n_octaves == 0 {
        return Vec::new();
    }
    let layers = params.n_octave_layers;
    let gauss = gaussian_pyramid(base, n_octaves, layers, params.sigma);
    let dog = dog_pyramid(&gauss);
    let ep = ExtremaParams {
        n_octave_layers: layers,
        contrast_threshold: params.contrast_threshold as f32,
        edge_threshold: params.edge_threshold as f32,
        sigma: params.sigma as f32,
    };

    let mut kps = Vec::new();
    for (o, octave_dog) in dog.iter().enumerate() {
        for i in 1..=layers {
            for e in layer_extrema(octave_dog, o, i, &ep) {
                // The orientation window scales with the key point's sigma in octave pixels.
                let scl_octv = e.size * 0.5 / (1u32 << o) as f32;
                let radius = cv_round(f64::from(ORI_RADIUS * scl_octv));
                let (hist, max) = orientation_histogram(
                    &gauss[o][e.layer],
                    e.c,
                    e.r,
                    radius,
                    ORI_SIG_FCTR * scl_octv,
                );
                for angle in dominant_angles(&hist, max) {
                    kps.push(SiftKeyPoint {
                        x: e.x,
                        y: e.y,
                        size: e.size,
                        angle,
                        response: e.response,
                        octave: e.octave_code,
                    });
                }
            }
        }
    }
    remove_duplicated_sorted(&mut kps);
    if params.nfeatures > 0 {
        retain_best(&mut kps, params.nfeatures);
    }
    // Back from the x2 base to the input image (firstOctave = -1).
    for k in &mut kps {
        k.x *= 0.5;
        k.y *= 0.5;
        k.size *= 0.5;
        k.octave = (k.octave & !255) | ((k.octave - 1) & 255);
    }
    kps
}

/// SIFT key points of `img` as OpenCV 4.7's `cv.SIFT_create(...).detect(img)` reports them
/// (one entry per dominant orientation, so positions can repeat).
pub fn detect_sift(img: &GrayImage, params: &SiftParams) -> Vec<KeyPoint> {
    detect_sift_keypoints(img, params)
        .into_iter()
        .map(KeyPoint::from)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn octave_count_follows_opencv_rounding() {
        // Inputs 512x384, 621x188 and 512x218 (base images twice as large).
        assert_eq!(num_octaves(1024, 768), 9);
        assert_eq!(num_octaves(1242, 376), 8);
        assert_eq!(num_octaves(1024, 436), 8);
        assert_eq!(num_octaves(2, 2), 0);
    }

    #[test]
    fn duplicates_collapse_and_order_is_opencvs() {
        let k = |x, y, size, angle| SiftKeyPoint {
            x,
            y,
            size,
            angle,
            response: 0.1,
            octave: 0,
        };
        let mut v = vec![
            k(2.0, 1.0, 3.0, 10.0),
            k(1.0, 5.0, 3.0, 10.0),
            k(2.0, 1.0, 4.0, 10.0),
            k(2.0, 1.0, 3.0, 10.0),
            k(2.0, 1.0, 3.0, 5.0),
        ];
        remove_duplicated_sorted(&mut v);
        let got: Vec<_> = v.iter().map(|p| (p.x, p.y, p.size, p.angle)).collect();
        assert_eq!(
            got,
            vec![
                (1.0, 5.0, 3.0, 10.0),
                (2.0, 1.0, 4.0, 10.0),
                (2.0, 1.0, 3.0, 5.0),
                (2.0, 1.0, 3.0, 10.0)
            ]
        );
    }

    #[test]
    fn retain_best_keeps_ties_at_the_cut() {
        let k = |response| SiftKeyPoint {
            x: 0.0,
            y: 0.0,
            size: 1.0,
            angle: 0.0,
            response,
            octave: 0,
        };
        let mut v: Vec<_> = [0.5, 0.2, 0.3, 0.3, 0.1].into_iter().map(k).collect();
        retain_best(&mut v, 2);
        let got: Vec<f32> = v.iter().map(|p| p.response).collect();
        assert_eq!(got, vec![0.5, 0.3, 0.3]);
    }

    #[test]
    fn invalid_params_and_tiny_images_give_no_points() {
        let img = GrayImage::from_elem((40, 40), 7);
        let bad = SiftParams {
            n_octave_layers: 0,
            ..SiftParams::default()
        };
        assert_eq!(bad.validate(), Err(SiftParamsError::OctaveLayers(0)));
        assert!(detect_sift(&img, &bad).is_empty());
        assert!(detect_sift(&GrayImage::zeros((1, 1)), &SiftParams::default()).is_empty());
        assert!(detect_sift(&GrayImage::zeros((0, 5)), &SiftParams::default()).is_empty());
        // A flat image has no extrema at all.
        assert!(detect_sift(&img, &SiftParams::default()).is_empty());
    }

    /// A dark Gaussian blob on a bright background is one DoG minimum at the blob centre;
    /// OpenCV reports it +0.25 px off in x and y because of the legacy up-sampling.
    #[test]
    fn a_blob_is_found_at_its_centre_plus_the_upsampling_shift() {
        let (cx, cy, s) = (40.0f64, 33.0f64, 4.0f64);
        let img = GrayImage::from_shape_fn((70, 80), |(y, x)| {
            let d2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
            (220.0 - 160.0 * (-d2 / (2.0 * s * s)).exp()).round() as u8
        });
        let kps = detect_sift_keypoints(&img, &SiftParams::default());
        let best = kps
            .iter()
            .max_by(|a, b| a.response.total_cmp(&b.response))
            .expect("the blob is detected");
        assert!((f64::from(best.x) - (cx + 0.25)).abs() < 0.05, "{best:?}");
        assert!((f64::from(best.y) - (cy + 0.25)).abs() < 0.05, "{best:?}");
        // Scale: a blob of sigma s is detected near SIFT sigma s, i.e. size ~ 2 s.
        assert!(
            best.size > 1.2 * s as f32 && best.size < 3.5 * s as f32,
            "{best:?}"
        );
    }
}
