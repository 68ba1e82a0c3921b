//! Key-point detectors that reproduce OpenCV 4.7's defaults, and the paper's input-mask patterns.

/// One detected key point, as OpenCV's `cv::KeyPoint` reports it (level-0 pixel coordinates).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KeyPoint {
    /// Column, sub-pixel.
    pub x: f32,
    /// Row, sub-pixel.
    pub y: f32,
    /// Detector response (FAST/Harris score, DoG contrast, min eigenvalue).
    pub response: f32,
    /// Diameter of the meaningful neighbourhood.
    pub size: f32,
}

/// An 8-bit grayscale image, row-major, `[height, width]`.
pub type GrayImage = ndarray::Array2<u8>;

pub mod bench;
pub mod detect;
pub mod fast;
pub mod gftt;
pub mod gray;
pub mod mask;
pub mod orb;
pub mod patterns;
pub mod resize;
pub mod sift;
pub mod tree;
