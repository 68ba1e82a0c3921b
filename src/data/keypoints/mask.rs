//! Key points -> the binary `uint8` mask FocusFlow trains on.
//!
//! The official `scripts/maskGenerate.py` writes `mask[int(y), int(x)] = 255` for every point
//! (Python `int` truncates toward zero; OpenCV's coordinates are all >= 0), so several points in
//! one pixel collapse into one mask pixel.

use super::{GrayImage, KeyPoint};

/// A `height x width` mask with 255 at `(int(y), int(x))` of every point and 0 elsewhere.
/// Points outside the image (which OpenCV never returns) are skipped.
pub fn points_to_mask(points: &[KeyPoint], height: usize, width: usize) -> GrayImage {
    let mut mask = GrayImage::zeros((height, width));
    for p in points {
        // `as usize` truncates toward zero like Python's int() for x >= 0.
        if p.x >= 0.0 && p.y >= 0.0 && p.x.is_finite() && p.y.is_finite() {
            let (x, y) = (p.x as usize, p.y as usize);
            if x < width && y < height {
                mask[[y, x]] = 255;
            }
        }
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kp(x: f32, y: f32) -> KeyPoint {
        KeyPoint {
            x,
            y,
            response: 1.0,
            size: 7.0,
        }
    }

    #[test]
    fn truncates_and_collapses_duplicates() {
        let pts = [kp(2.9, 1.2), kp(2.1, 1.99), kp(0.0, 3.5), kp(4.0, 0.0)];
        let m = points_to_mask(&pts, 4, 5);
        let on: Vec<(usize, usize)> = m
            .indexed_iter()
            .filter(|(_, &v)| v == 255)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(on, vec![(0, 4), (1, 2), (3, 0)]);
        assert_eq!(m.iter().filter(|&&v| v != 0 && v != 255).count(), 0);
    }

    #[test]
    fn outside_points_are_skipped() {
        let m = points_to_mask(&[kp(5.0, 0.0), kp(0.0, 4.2), kp(f32::NAN, 1.0)], 4, 5);
        assert!(m.iter().all(|&v| v == 0));
    }
}
