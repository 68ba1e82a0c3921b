//! Grayscale conversions that are bit-exact with OpenCV 4.7, and the file loader that picks one.
//!
//! OpenCV has three different RGB -> gray formulas, and which one runs depends on how the image
//! was read (`shared/reference/OPENCV_DEFAULTS.md`, "Grayscale input"):
//!
//! * `cv.cvtColor(bgr, COLOR_BGR2GRAY)` (8U): `Y = (9798 R + 19235 G + 3735 B + 2^14) >> 15`.
//! * `cv.imread(png, IMREAD_GRAYSCALE)`: libpng's `png_set_rgb_to_gray(1, .299, .587)`, which
//!   truncates: `Y = (9797 R + 19234 G + 3737 B) >> 15` (and `Y = R` when `R = G = B`).
//! * `cv.imread(ppm, IMREAD_GRAYSCALE)`: OpenCV's own `icvCvt_BGR2Gray_8u_C3C1R`,
//!   `Y = (4899 R + 9617 G + 1868 B + 2^13) >> 14`.
//!
//! The official `scripts/maskGenerate.py` of FocusFlow reads every frame with
//! `cv.imread(path, 0)` and hands that to the detectors, so the default here is
//! [`GrayMode::Imread`]: FlyingChairs (`.ppm`) gets the 14-bit formula, Sintel, KITTI and
//! FlyingThings3D (`.png`) get libpng's truncation. [`GrayMode::CvtColor`] reproduces
//! `cv.cvtColor(cv.imread(path), cv.COLOR_BGR2GRAY)` instead.
//!
//! Not reproduced: for JPEG files `imread(path, 0)` returns libjpeg's decoded luma plane, which a
//! different JPEG decoder cannot give bit-exactly; JPEGs therefore always use the cvtColor formula.
//! PNG alpha is stripped without compositing, as OpenCV's PNG reader does (`png_set_strip_alpha`).

use std::path::{Path, PathBuf};

use image::DynamicImage;

use super::GrayImage;

/// Which OpenCV reading path to reproduce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum GrayMode {
    /// `cv.imread(path, 0)`, the paper's script: the formula depends on the file type.
    #[default]
    Imread,
    /// `cv.cvtColor(cv.imread(path), cv.COLOR_BGR2GRAY)` for every file type.
    CvtColor,
}

/// One of OpenCV's three fixed-point RGB -> gray formulas.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GrayFormula {
    /// `cvtColor(BGR2GRAY)`: 15-bit weights, rounded.
    CvtColor15,
    /// libpng `png_set_rgb_to_gray`: 15-bit weights, truncated.
    LibpngTruncated,
    /// OpenCV's PxM reader: 14-bit weights, rounded.
    Pnm14,
}

impl GrayFormula {
    /// Gray value of one RGB pixel.
    pub fn apply(self, r: u8, g: u8, b: u8) -> u8 {
        let (r, g, b) = (u32::from(r), u32::from(g), u32::from(b));
        let y = match self {
            GrayFormula::CvtColor15 => (9798 * r + 19235 * g + 3735 * b + (1 << 14)) >> 15,
            GrayFormula::LibpngTruncated => (9797 * r + 19234 * g + 3737 * b) >> 15,
            GrayFormula::Pnm14 => (4899 * r + 9617 * g + 1868 * b + (1 << 13)) >> 14,
        };
        // Each weight triple sums to 2^shift, so y <= 255.
        y as u8
    }

    /// The formula `mode` uses for a file with this path (by its extension, case-insensitive).
    pub fn for_path(mode: GrayMode, path: &Path) -> GrayFormula {
        if mode == GrayMode::CvtColor {
            return GrayFormula::CvtColor15;
        }
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("png") => GrayFormula::LibpngTruncated,
            Some("ppm") | Some("pnm") | Some("pgm") | Some("pbm") => GrayFormula::Pnm14,
            _ => GrayFormula::CvtColor15,
        }
    }
}

/// Why an image could not be turned into an 8-bit gray image.
#[derive(Debug, thiserror::Error)]
pub enum GrayError {
    /// The file could not be opened or decoded.
    #[error("cannot read image {path}: {error}")]
    Read {
        path: PathBuf,
        /// Shown in the message, so not repeated as a `source`.
        error: image::ImageError,
    },
    /// The file holds more than 8 bits per channel, which the detectors do not accept.
    #[error("image {path} has {bits} bits per channel; only 8-bit images are supported")]
    NotEightBit { path: PathBuf, bits: u16 },
    /// The image has no pixels.
    #[error("image {path} is empty ({width}x{height})")]
    Empty {
        path: PathBuf,
        width: u32,
        height: u32,
    },
}

/// Converts an interleaved RGB8 buffer (`width * height * 3` bytes) with `formula`.
pub fn rgb_to_gray(rgb: &[u8], width: usize, height: usize, formula: GrayFormula) -> GrayImage {
    let mut out = GrayImage::zeros((height, width));
    for (dst, px) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        *dst = formula.apply(px[0], px[1], px[2]);
    }
    out
}

/// Converts a decoded image: gray inputs are taken as they are, colour inputs (alpha dropped)
/// go through `formula`. Fails on 16-bit and float images.
pub fn dynamic_to_gray(
    img: &DynamicImage,
    formula: GrayFormula,
    path: &Path,
) -> Result<GrayImage, GrayError> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(GrayError::Empty {
            path: path.to_path_buf(),
            width: img.width(),
            height: img.height(),
        });
    }
    let bits = img.color().bits_per_pixel() / u16::from(img.color().channel_count());
    if bits != 8 {
        return Err(GrayError::NotEightBit {
            path: path.to_path_buf(),
            bits,
        });
    }
    Ok(match img {
        DynamicImage::ImageLuma8(g) => {
            GrayImage::from_shape_vec((h, w), g.as_raw().clone()).expect("luma buffer is w*h")
        }
        DynamicImage::ImageLumaA8(g) => {
            let v: Vec<u8> = g.as_raw().chunks_exact(2).map(|p| p[0]).collect();
            GrayImage::from_shape_vec((h, w), v).expect("luma-alpha buffer is 2*w*h")
        }
        DynamicImage::ImageRgb8(c) => rgb_to_gray(c.as_raw(), w, h, formula),
        other => rgb_to_gray(other.to_rgb8().as_raw(), w, h, formula),
    })
}

/// Reads `path` as OpenCV would under `mode` (see the module doc).
pub fn load_gray(path: &Path, mode: GrayMode) -> Result<GrayImage, GrayError> {
    let img = image::open(path).map_err(|error| GrayError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    dynamic_to_gray(&img, GrayFormula::for_path(mode, path), path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_match_hand_computed_values() {
        // (R, G, B) = (10, 200, 30):
        // cvtColor: 9798*10 + 19235*200 + 3735*30 + 16384 = 4_073_414, >> 15 = 124 (124.31).
        // libpng:   9797*10 + 19234*200 + 3737*30 = 4_056_880, >> 15 = 123 (123.81, truncated).
        // PxM:      4899*10 + 9617*200 + 1868*30 + 8192 = 2_036_622, >> 14 = 124 (124.31).
        assert_eq!(GrayFormula::CvtColor15.apply(10, 200, 30), 124);
        assert_eq!(GrayFormula::LibpngTruncated.apply(10, 200, 30), 123);
        assert_eq!(GrayFormula::Pnm14.apply(10, 200, 30), 124);
        // (0, 77, 143): cvtColor 2_031_584 >> 15 = 61 (61.999), PxM 1_015_825 >> 14 = 62 (62.001).
        assert_eq!(GrayFormula::CvtColor15.apply(0, 77, 143), 61);
        assert_eq!(GrayFormula::Pnm14.apply(0, 77, 143), 62);
    }

    #[test]
    fn equal_channels_give_the_channel_value() {
        for v in 0..=255u8 {
            for f in [
                GrayFormula::CvtColor15,
                GrayFormula::LibpngTruncated,
                GrayFormula::Pnm14,
            ] {
                assert_eq!(f.apply(v, v, v), v, "{f:?} at {v}");
            }
        }
    }

    #[test]
    fn formula_follows_the_file_type() {
        let m = GrayMode::Imread;
        assert_eq!(
            GrayFormula::for_path(m, Path::new("a/b.PNG")),
            GrayFormula::LibpngTruncated
        );
        assert_eq!(
            GrayFormula::for_path(m, Path::new("00001_img1.ppm")),
            GrayFormula::Pnm14
        );
        assert_eq!(
            GrayFormula::for_path(m, Path::new("x.jpg")),
            GrayFormula::CvtColor15
        );
        assert_eq!(
            GrayFormula::for_path(GrayMode::CvtColor, Path::new("x.ppm")),
            GrayFormula::CvtColor15
        );
    }

    #[test]
    fn sixteen_bit_and_empty_images_are_rejected() {
        let p = Path::new("x.png");
        let img16 = DynamicImage::ImageRgb16(image::ImageBuffer::new(2, 2));
        assert!(matches!(
            dynamic_to_gray(&img16, GrayFormula::CvtColor15, p),
            Err(GrayError::NotEightBit { bits: 16, .. })
        ));
        let empty = DynamicImage::ImageRgb8(image::ImageBuffer::new(0, 3));
        assert!(matches!(
            dynamic_to_gray(&empty, GrayFormula::CvtColor15, p),
            Err(GrayError::Empty { .. })
        ));
    }
}
