//! The paper's key-point matching picture (Fig. "Qualitative comparison", panels b and d):
//! the query frame and the reference frame side by side; green points are the key points in
//! the query frame and their predicted matches (point + predicted flow) in the reference
//! frame, joined by green lines; blue points in the reference frame are the ground-truth
//! matches (point + ground-truth flow).

use super::draw::{draw_disc, draw_line, side_by_side, Rgb};
use crate::data::io::{write_png_rgb, Result};
use ndarray::{Array2, Array3, ArrayView2, ArrayView3};
use std::path::Path;

/// Predicted matches, key points and lines (the paper's green).
pub const GREEN: Rgb = [0, 220, 0];
/// Ground-truth matches (the paper's blue).
pub const BLUE: Rgb = [0, 90, 255];
/// White gap between the two frames, in pixels.
const GAP: usize = 8;

/// One key point and where it lands in the reference frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// (x, y) in the query frame (frame 1).
    pub query: [f32; 2],
    /// (x, y) in the reference frame (frame 2) according to the predicted flow.
    pub predicted: [f32; 2],
    /// (x, y) in frame 2 according to the ground truth, when it is known there.
    pub ground_truth: Option<[f32; 2]>,
}

/// `(x, y)` of every positive pixel of a key-point mask, row by row.
pub fn mask_points(mask: &Array2<u8>) -> Vec<[f32; 2]> {
    mask.indexed_iter()
        .filter(|(_, &v)| v > 0)
        .map(|((y, x), _)| [x as f32, y as f32])
        .collect()
}

/// Builds matches for `points` (x, y) from a predicted flow and an optional ground-truth flow,
/// both `[H, W, 2]`, sampled at `(int(x), int(y))` (the pixel the key-point mask marks).
/// Points outside the predicted flow are skipped; ground truth is left out where `valid`
/// (e.g. KITTI's) is false or the point is outside it.
pub fn matches_from_flow(
    points: &[[f32; 2]],
    predicted: &ArrayView3<f32>,
    ground_truth: Option<&ArrayView3<f32>>,
    valid: Option<&ArrayView2<bool>>,
) -> Vec<Match> {
    let (h, w, _) = predicted.dim();
    points
        .iter()
        .filter(|p| p[0] >= 0.0 && p[1] >= 0.0 && p[0] < w as f32 && p[1] < h as f32)
        .map(|&p| {
            let (x, y) = (p[0] as usize, p[1] as usize);
            let moved = |f: &ArrayView3<f32>| [p[0] + f[[y, x, 0]], p[1] + f[[y, x, 1]]];
            let ground_truth = ground_truth.and_then(|gt| {
                let inside = y < gt.dim().0 && x < gt.dim().1;
                let ok =
                    inside && valid.map(|v| v.get((y, x)).copied().unwrap_or(false)) != Some(false);
                ok.then(|| moved(gt))
            });
            Match {
                query: p,
                predicted: moved(predicted),
                ground_truth,
            }
        })
        .collect()
}

/// Draws `matches` between `frame1` and `frame2` (both `[H, W, 3]` RGB): frames side by side,
/// green lines from each query point to its predicted match, green dots at both ends, blue
/// dots at the ground-truth matches. Dot radius scales with the image (>= 2 px).
pub fn draw_matches(
    frame1: &ArrayView3<u8>,
    frame2: &ArrayView3<u8>,
    matches: &[Match],
) -> Array3<u8> {
    let (mut canvas, offsets) = side_by_side(&[frame1.view(), frame2.view()], GAP);
    let dx = offsets[1] as f32;
    let radius = (frame1.dim().0.max(frame1.dim().1) as f32 / 200.0).max(2.0);
    let shift = |p: [f32; 2]| [p[0] + dx, p[1]];
    for m in matches {
        draw_line(&mut canvas, m.query, shift(m.predicted), GREEN, 0.6);
    }
    for m in matches {
        if let Some(gt) = m.ground_truth {
            draw_disc(&mut canvas, shift(gt), radius, BLUE);
        }
    }
    for m in matches {
        draw_disc(&mut canvas, m.query, radius, GREEN);
        draw_disc(&mut canvas, shift(m.predicted), radius, GREEN);
    }
    canvas
}

/// [`draw_matches`], written as PNG.
pub fn write_matches_png(
    path: &Path,
    frame1: &ArrayView3<u8>,
    frame2: &ArrayView3<u8>,
    matches: &[Match],
) -> Result<()> {
    write_png_rgb(path, &draw_matches(frame1, frame2, matches).view())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_sample_flow_at_the_truncated_pixel_and_respect_validity() {
        let mut pred = Array3::<f32>::zeros((4, 5, 2));
        pred[[2, 3, 0]] = 1.5;
        pred[[2, 3, 1]] = -1.0;
        let gt = pred.mapv(|v| v * 2.0);
        let mut valid = Array2::from_elem((4, 5), true);
        valid[[0, 0]] = false;
        let points = [[3.7, 2.2], [0.5, 0.5], [5.0, 1.0], [-0.1, 1.0]];
        let m = matches_from_flow(&points, &pred.view(), Some(&gt.view()), Some(&valid.view()));
        assert_eq!(m.len(), 2, "points outside the frame are skipped");
        assert_eq!(m[0].predicted, [3.7 + 1.5, 2.2 - 1.0]);
        assert_eq!(m[0].ground_truth, Some([3.7 + 3.0, 2.2 - 2.0]));
        assert_eq!(m[1].ground_truth, None, "invalid ground truth is not drawn");
    }

    #[test]
    fn picture_has_both_frames_green_ends_and_blue_ground_truth() {
        let frame1 = Array3::from_elem((40, 50, 3), 30u8);
        let frame2 = Array3::from_elem((40, 50, 3), 60u8);
        let m = [Match {
            query: [10.0, 20.0],
            predicted: [30.0, 20.0],
            ground_truth: Some([30.0, 30.0]),
        }];
        let pic = draw_matches(&frame1.view(), &frame2.view(), &m);
        assert_eq!(pic.dim(), (40, 50 + GAP + 50, 3));
        let px = |x: usize, y: usize| [pic[[y, x, 0]], pic[[y, x, 1]], pic[[y, x, 2]]];
        assert_eq!(px(10, 20), GREEN);
        assert_eq!(px(50 + GAP + 30, 20), GREEN);
        assert_eq!(px(50 + GAP + 30, 30), BLUE);
        assert_eq!(
            px(52, 5),
            [255, 255, 255],
            "the gap between the frames is white"
        );
        assert_eq!(px(5, 5), [30, 30, 30]);
        assert_eq!(px(50 + GAP + 5, 5), [60, 60, 60]);
        // The line crosses frame 1 between the ends, blended 60 % green.
        assert_eq!(px(20, 20), [12, 144, 12]);
    }
}
