//! The float32 image every stage of SIFT computes on (OpenCV's `CV_32F` `Mat`, values on
//! 0..255), and OpenCV's `cvRound`, with which every stage turns coordinates into pixels.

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
