//! Dominant gradient orientations of a key point (Lowe 2004, section 5), as OpenCV 4.7's
//! `calcOrientationHist` and the peak loop of `findScaleSpaceExtrema` compute them. Every
//! histogram peak within 80 % of the highest becomes its own key point, so this decides how
//! many (same-position) key points an extremum yields.

use super::image_f32::{cv_round, ImageF32};

/// Number of orientation bins (`SIFT_ORI_HIST_BINS`).
pub const ORI_HIST_BINS: usize = 36;
/// Gaussian window sigma, in units of the key point's octave scale (`SIFT_ORI_SIG_FCTR`).
pub const ORI_SIG_FCTR: f32 = 1.5;
/// Window radius, in units of the octave scale (`SIFT_ORI_RADIUS` = 3 * 1.5).
pub const ORI_RADIUS: f32 = 4.5;
/// A peak at least this fraction of the maximum makes a key point (`SIFT_ORI_PEAK_RATIO`).
pub const ORI_PEAK_RATIO: f32 = 0.8;

/// OpenCV's `fastAtan2(y, x)` in degrees, `[0, 360)`: a degree-7 odd polynomial in
/// `min(|x|,|y|) / max(|x|,|y|)`, then mirrored into the right octant.
#[allow(clippy::excessive_precision)] // OpenCV's coefficients, as written there
pub fn fast_atan2_deg(y: f32, x: f32) -> f32 {
    const DEG: f32 = (180.0 / std::f64::consts::PI) as f32;
    let p1 = 0.9997878412794807_f32 * DEG;
    let p3 = -0.3258083974640975_f32 * DEG;
    let p5 = 0.1555786518463281_f32 * DEG;
    let p7 = -0.04432655554792128_f32 * DEG;
    let eps = f64::EPSILON as f32;
    let (ax, ay) = (x.abs(), y.abs());
    let poly = |c: f32| {
        let c2 = c * c;
        (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c
    };
    let mut a = if ax >= ay {
        poly(ay / (ax + eps))
    } else {
        90.0 - poly(ax / (ay + eps))
    };
    if x < 0.0 {
        a = 180.0 - a;
    }
    if y < 0.0 {
        a = 360.0 - a;
    }
    a
}

/// The smoothed 36-bin histogram of gradient orientations around pixel `(x, y)` of the
/// Gaussian image `img`: radius `radius`, each sample weighted by its magnitude and by
/// `exp(-(i² + j²) / (2σ²))`, binned at `cvRound(ori * 36/360)`, then smoothed circularly
/// with `[1 4 6 4 1] / 16`. Pixels on the image's outer ring are skipped. Returns the
/// histogram and its maximum.
pub fn orientation_histogram(
    img: &ImageF32,
    x: usize,
    y: usize,
    radius: i64,
    sigma: f32,
) -> ([f32; ORI_HIST_BINS], f32) {
    let n = ORI_HIST_BINS as i64;
    let expf_scale = -1.0 / (2.0 * sigma * sigma);
    let bins_per_degree = n as f32 / 360.0;
    let mut raw = [0.0f32; ORI_HIST_BINS];
    let (w, h) = (img.width as i64, img.height as i64);
    for i in -radius..=radius {
        let yy = y as i64 + i;
        if yy <= 0 || yy >= h - 1 {
            continue;
        }
        let (up, row, down) = (
            img.row(yy as usize - 1),
            img.row(yy as usize),
            img.row(yy as usize + 1),
        );
        for j in -radius..=radius {
            let xx = x as i64 + j;
            if xx <= 0 || xx >= w - 1 {
                continue;
            }
            let xu = xx as usize;
            let dx = row[xu + 1] - row[xu - 1];
            let dy = up[xu] - down[xu];
            let weight = (((i * i + j * j) as f32) * expf_scale).exp();
            let ori = fast_atan2_deg(dy, dx);
            let mag = (dx * dx + dy * dy).sqrt();
            let mut bin = cv_round(f64::from(bins_per_degree * ori));
            if bin >= n {
                bin -= n;
            }
            if bin < 0 {
                bin += n;
            }
            raw[bin as usize] += weight * mag;
        }
    }
    let at = |k: i64| raw[k.rem_euclid(n) as usize];
    let mut hist = [0.0f32; ORI_HIST_BINS];
    for (k, out) in hist.iter_mut().enumerate() {
        let k = k as i64;
        *out = (at(k - 2) + at(k + 2)) * (1.0 / 16.0)
            + (at(k - 1) + at(k + 1)) * (4.0 / 16.0)
            + at(k) * (6.0 / 16.0);
    }
    let max = hist.iter().copied().fold(hist[0], f32::max);
    (hist, max)
}

/// The key point angles from a histogram: every bin strictly above both circular neighbours
/// and `>= 0.8 * max`, refined by a parabola through the three bins, reported as OpenCV does,
/// `360 - 10 * bin` degrees (0 instead of 360).
pub fn dominant_angles(hist: &[f32; ORI_HIST_BINS], max: f32) -> Vec<f32> {
    let n = ORI_HIST_BINS;
    let mag_thr = max * ORI_PEAK_RATIO;
    let mut angles = Vec::new();
    for j in 0..n {
        let l = if j > 0 { j - 1 } else { n - 1 };
        let r = if j < n - 1 { j + 1 } else { 0 };
        if hist[j] > hist[l] && hist[j] > hist[r] && hist[j] >= mag_thr {
            let mut bin =
                j as f32 + 0.5 * (hist[l] - hist[r]) / (hist[l] - 2.0 * hist[j] + hist[r]);
            if bin < 0.0 {
                bin += n as f32;
            } else if bin >= n as f32 {
                bin -= n as f32;
            }
            let mut angle = 360.0 - (360.0 / n as f32) * bin;
            if (angle - 360.0).abs() < f32::EPSILON {
                angle = 0.0;
            }
            angles.push(angle);
        }
    }
    angles
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_within_its_documented_error_in_every_quadrant() {
        for k in 0..720 {
            let t = (k as f64 + 0.3) * std::f64::consts::PI / 360.0;
            let (y, x) = (t.sin() as f32 * 3.0, t.cos() as f32 * 3.0);
            let want = t.to_degrees();
            let got = f64::from(fast_atan2_deg(y, x));
            // OpenCV documents about 0.3 degrees of accuracy.
            assert!((got - want).abs() < 0.02, "angle {want}: {got}");
        }
        assert_eq!(fast_atan2_deg(0.0, 0.0), 0.0);
    }

    #[test]
    fn a_linear_ramp_has_one_peak_at_its_gradient_direction() {
        // Intensity rising with x: dx > 0, dy = 0, so every sample votes for 0 degrees.
        let mut img = ImageF32::zeros(41, 41);
        for y in 0..41 {
            for x in 0..41 {
                img.data[y * 41 + x] = 2.0 * x as f32;
            }
        }
        let (hist, max) = orientation_histogram(&img, 20, 20, 6, 2.0);
        assert_eq!(max, hist[0]);
        assert!((hist[1] - hist[35]).abs() < 1e-3 * max && hist[1] > 0.0);
        assert_eq!(dominant_angles(&hist, max), vec![0.0]);
    }

    #[test]
    fn two_peaks_above_eighty_percent_give_two_angles() {
        let mut hist = [0.0f32; ORI_HIST_BINS];
        hist[9] = 10.0; // 90 degrees of gradient -> reported as 270
        hist[8] = 5.0;
        hist[10] = 5.0;
        hist[27] = 8.5; // second peak above 0.8 * 10
        hist[20] = 7.0; // a peak below 0.8 * 10: ignored
        let angles = dominant_angles(&hist, 10.0);
        assert_eq!(angles.len(), 2);
        assert!((angles[0] - 270.0).abs() < 1e-4, "{angles:?}");
        assert!((angles[1] - 90.0).abs() < 1e-4, "{angles:?}");
    }
}
