//! The paper's three detectors behind one name, and the frame -> mask step of the official
//! `scripts/maskGenerate.py` (`cv.imread(path, 0)`, detect with OpenCV's defaults, 255 at every
//! point) for a frame already decoded to RGB.

use ndarray::Array3;

use super::gftt::{detect_gftt, GfttError, GfttParams};
use super::gray::{rgb_to_gray, GrayFormula};
use super::mask::points_to_mask;
use super::orb::{detect_orb, OrbParams};
use super::sift::{detect_sift, SiftParams};
use super::{GrayImage, KeyPoint};

/// The detectors of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Detector {
    /// `cv.ORB_create()`.
    Orb,
    /// `cv.SIFT_create()`.
    Sift,
    /// `cv.goodFeaturesToTrack(img, 500, 0.01, 10)`.
    Gftt,
}

impl Detector {
    /// The official `MASK_TYPE` folder name.
    pub fn mask_type(self) -> &'static str {
        match self {
            Detector::Orb => "orb",
            Detector::Sift => "sift",
            Detector::Gftt => "goodfeature",
        }
    }
}

/// Runs `detector` with OpenCV's defaults on a gray image.
pub fn detect(detector: Detector, img: &GrayImage) -> Result<Vec<KeyPoint>, GfttError> {
    Ok(match detector {
        Detector::Orb => detect_orb(&img.view(), &OrbParams::default()),
        Detector::Gftt => detect_gftt(&img.view(), &GfttParams::default())?,
        Detector::Sift => detect_sift(img, &SiftParams::default()),
    })
}

/// An RGB frame `[H, W, 3]` -> gray with `formula` (the one `cv.imread(path, 0)` applies to the
/// frame's file type) -> `detector` -> the `H x W` mask (255 at `(int(y), int(x))`).
///
/// ```
/// use focusflow::data::keypoints::detect::{detect, detect_mask, Detector};
/// use focusflow::data::keypoints::gray::{rgb_to_gray, GrayFormula};
/// use ndarray::Array3;
///
/// // A bright rectangle on a dark frame, clear of ORB's 31-px border: its corners are key points.
/// let (h, w) = (128, 160);
/// let frame = Array3::<u8>::from_shape_fn((h, w, 3), |(y, x, _)| {
///     if (44..84).contains(&y) && (50..110).contains(&x) { 220 } else { 20 }
/// });
/// // `cv.imread(path, 0)` of a PNG converts with libpng's formula.
/// let formula = GrayFormula::LibpngTruncated;
/// let mask = detect_mask(&frame, Detector::Orb, formula).unwrap();
/// assert_eq!(mask.dim(), (h, w));
/// assert!(mask.iter().all(|&v| v == 0 || v == 255));
///
/// // The mask marks the pixel of every detected point (several may share one), nothing else.
/// let gray = rgb_to_gray(frame.as_slice().unwrap(), w, h, formula);
/// let points = detect(Detector::Orb, &gray).unwrap();
/// assert!(!points.is_empty());
/// for p in &points {
///     assert_eq!(mask[[p.y as usize, p.x as usize]], 255);
/// }
/// let marked = mask.iter().filter(|&&v| v == 255).count();
/// assert!(marked >= 1 && marked <= points.len());
/// ```
pub fn detect_mask(
    rgb: &Array3<u8>,
    detector: Detector,
    formula: GrayFormula,
) -> Result<GrayImage, GfttError> {
    let (h, w, _) = rgb.dim();
    let rgb = rgb.as_standard_layout();
    let flat = rgb.as_slice().expect("standard layout is contiguous");
    let gray = rgb_to_gray(flat, w, h, formula);
    Ok(points_to_mask(&detect(detector, &gray)?, h, w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::keypoints::gray::GrayMode;

    #[test]
    fn mask_marks_exactly_the_detected_points() {
        // a bright rectangle on a dark background, clear of ORB's 31-px border: corners for
        // every detector
        let mut rgb = Array3::<u8>::from_elem((128, 160, 3), 20);
        for y in 44..84 {
            for x in 50..110 {
                rgb[[y, x, 0]] = 230;
                rgb[[y, x, 1]] = 200;
                rgb[[y, x, 2]] = 180;
            }
        }
        let formula = GrayFormula::for_path(GrayMode::Imread, std::path::Path::new("f.ppm"));
        let (h, w, _) = rgb.dim();
        let flat = rgb.as_standard_layout().as_slice().unwrap().to_vec();
        let gray = rgb_to_gray(&flat, w, h, formula);
        for det in [Detector::Orb, Detector::Sift, Detector::Gftt] {
            let pts = detect(det, &gray).unwrap();
            let mask = detect_mask(&rgb, det, formula).unwrap();
            assert_eq!(mask, points_to_mask(&pts, h, w), "{det:?}");
            assert!(!pts.is_empty(), "{det:?} finds the square's corners");
        }
    }
}
