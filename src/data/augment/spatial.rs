//! The spatial pieces of RAFT's augmentors: `cv2.resize(..., fx, fy, INTER_LINEAR)`, the sparse
//! re-gridding of KITTI flow, key-point masks moved as points, flips and crops.
//!
//! All resampling uses OpenCV's pixel-centre convention: output pixel `x'` samples the source
//! at `(x' + 0.5) / fx - 0.5`, so a source pixel `x` lands in output pixel
//! `floor((x + 0.5) * fx)`. Sparse flow and key points are moved with that same map, so they stay
//! on the pixel the image content moved to. (RAFT's `resize_sparse_flow_map` uses
//! `round(x * fx)` instead, up to half a scaled pixel off the image grid, and its `xx > 0` test
//! also drops row and column 0; neither quirk is reproduced.)

use ndarray::{s, Array2, Array3, ArrayView3, Axis};

/// OpenCV's destination size for `cv2.resize(src, None, fx, fy)`: `saturate_cast<int>(n * f)`,
/// which rounds half to even.
pub fn scaled_len(n: usize, f: f64) -> usize {
    (n as f64 * f).round_ties_even().max(0.0) as usize
}

/// One axis of OpenCV's `INTER_LINEAR` map: for each output index, the two source indices and
/// the weight of the second (borders replicate, as `cv::resize` clamps `sx` to `[0, n-1]`).
fn linear_taps(n_in: usize, n_out: usize, f: f64) -> Vec<(usize, usize, f32)> {
    (0..n_out)
        .map(|d| {
            let src = (d as f64 + 0.5) / f - 0.5;
            let i = src.floor();
            let frac = src - i;
            if i < 0.0 {
                (0, 0, 0.0)
            } else if i as usize >= n_in - 1 {
                (n_in - 1, n_in - 1, 0.0)
            } else {
                (i as usize, i as usize + 1, frac as f32)
            }
        })
        .collect()
}

/// Bilinear resize of an `[H, W, C]` array by factors `(fx, fy)`, in f32.
pub fn resize_linear_f32(src: ArrayView3<f32>, fx: f64, fy: f64) -> Array3<f32> {
    let (h, w, c) = src.dim();
    let (h1, w1) = (scaled_len(h, fy), scaled_len(w, fx));
    let ys = linear_taps(h, h1, fy);
    let xs = linear_taps(w, w1, fx);
    let mut out = Array3::<f32>::zeros((h1, w1, c));
    for (oy, &(y0, y1, wy)) in ys.iter().enumerate() {
        for (ox, &(x0, x1, wx)) in xs.iter().enumerate() {
            for ch in 0..c {
                let top = src[[y0, x0, ch]] * (1.0 - wx) + src[[y0, x1, ch]] * wx;
                let bot = src[[y1, x0, ch]] * (1.0 - wx) + src[[y1, x1, ch]] * wx;
                out[[oy, ox, ch]] = top * (1.0 - wy) + bot * wy;
            }
        }
    }
    out
}

/// Bilinear resize of an 8-bit image, rounded back to bytes (OpenCV rounds its fixed-point sum).
pub fn resize_linear_u8(src: &Array3<u8>, fx: f64, fy: f64) -> Array3<u8> {
    let f = src.mapv(|v| v as f32);
    resize_linear_f32(f.view(), fx, fy).mapv(|v| v.round().clamp(0.0, 255.0) as u8)
}

/// Where source pixel `(x, y)` lands after scaling by `(fx, fy)` into an `h1 x w1` grid.
pub fn scale_point(
    x: usize,
    y: usize,
    fx: f64,
    fy: f64,
    h1: usize,
    w1: usize,
) -> Option<(usize, usize)> {
    let x1 = ((x as f64 + 0.5) * fx).floor();
    let y1 = ((y as f64 + 0.5) * fy).floor();
    (x1 >= 0.0 && y1 >= 0.0 && (x1 as usize) < w1 && (y1 as usize) < h1)
        .then_some((x1 as usize, y1 as usize))
}

/// Sparse flow re-gridding (RAFT's `resize_sparse_flow_map`): every valid pixel moves to its
/// scaled position carrying its flow times `(fx, fy)`; nothing is interpolated, validity
/// included. Later pixels overwrite earlier ones that land on the same cell, as numpy's fancy
/// assignment does.
pub fn resize_sparse_flow(
    flow: &Array3<f32>,
    valid: &Array2<bool>,
    fx: f64,
    fy: f64,
) -> (Array3<f32>, Array2<bool>) {
    let (h, w, _) = flow.dim();
    let (h1, w1) = (scaled_len(h, fy), scaled_len(w, fx));
    let mut flow1 = Array3::<f32>::zeros((h1, w1, 2));
    let mut valid1 = Array2::from_elem((h1, w1), false);
    for ((y, x), &v) in valid.indexed_iter() {
        if !v {
            continue;
        }
        if let Some((x1, y1)) = scale_point(x, y, fx, fy, h1, w1) {
            flow1[[y1, x1, 0]] = flow[[y, x, 0]] * fx as f32;
            flow1[[y1, x1, 1]] = flow[[y, x, 1]] * fy as f32;
            valid1[[y1, x1]] = true;
        }
    }
    (flow1, valid1)
}

/// Key-point mask rescaling: each non-zero pixel becomes a 255 at its scaled position, so the
/// mask stays a set of single binary points (no interpolation, no blur).
pub fn resize_point_mask(mask: &Array2<u8>, fx: f64, fy: f64) -> Array2<u8> {
    let (h, w) = mask.dim();
    let (h1, w1) = (scaled_len(h, fy), scaled_len(w, fx));
    let mut out = Array2::<u8>::zeros((h1, w1));
    for ((y, x), &m) in mask.indexed_iter() {
        if m != 0 {
            if let Some((x1, y1)) = scale_point(x, y, fx, fy, h1, w1) {
                out[[y1, x1]] = 255;
            }
        }
    }
    out
}

/// The official FocusFlow mask resize, `cv2.resize(mask, None, fx, fy, INTER_LINEAR)` on the
/// 8-bit mask like the frames: a 255 key point spreads into a small grey blob. The losses and
/// input patterns then take `mask > 0` where they need a binary mask.
pub fn resize_linear_mask(mask: &Array2<u8>, fx: f64, fy: f64) -> Array2<u8> {
    let m3 = mask.view().insert_axis(Axis(2)).to_owned();
    resize_linear_u8(&m3, fx, fy).index_axis_move(Axis(2), 0)
}

/// `a[:, ::-1]` (axis 1) or `a[::-1, :]` (axis 0), made contiguous.
pub fn flip3<T: Clone>(a: &Array3<T>, axis: usize) -> Array3<T> {
    let mut v = a.view();
    v.invert_axis(Axis(axis));
    v.as_standard_layout().into_owned()
}

/// 2-D version of [`flip3`].
pub fn flip2<T: Clone>(a: &Array2<T>, axis: usize) -> Array2<T> {
    let mut v = a.view();
    v.invert_axis(Axis(axis));
    v.as_standard_layout().into_owned()
}

/// Flips a flow field: the array is mirrored and the component along the mirrored axis negated
/// (`flow[:, ::-1] * [-1, 1]`, `flow[::-1, :] * [1, -1]`).
pub fn flip_flow(flow: &Array3<f32>, axis: usize) -> Array3<f32> {
    let mut out = flip3(flow, axis);
    let comp = if axis == 1 { 0 } else { 1 };
    out.index_axis_mut(Axis(2), comp).mapv_inplace(|v| -v);
    out
}

/// `a[y0:y0+ch, x0:x0+cw]` (the caller guarantees the window fits).
pub fn crop3<T: Clone>(a: &Array3<T>, y0: usize, x0: usize, ch: usize, cw: usize) -> Array3<T> {
    a.slice(s![y0..y0 + ch, x0..x0 + cw, ..]).to_owned()
}

/// 2-D version of [`crop3`].
pub fn crop2<T: Clone>(a: &Array2<T>, y0: usize, x0: usize, ch: usize, cw: usize) -> Array2<T> {
    a.slice(s![y0..y0 + ch, x0..x0 + cw]).to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_size_follows_opencv_rounding() {
        assert_eq!(scaled_len(384, 1.5), 576);
        assert_eq!(scaled_len(5, 0.5), 2); // 2.5 rounds half to even
        assert_eq!(scaled_len(7, 0.5), 4); // 3.5 -> 4
    }

    #[test]
    fn linear_resize_of_a_ramp_stays_a_ramp() {
        // A horizontal ramp v = x, upsampled by 2 (interior): v' = (x' + 0.5) / 2 - 0.5.
        let src = Array3::from_shape_fn((3, 6, 1), |(_, x, _)| x as f32);
        let out = resize_linear_f32(src.view(), 2.0, 2.0);
        assert_eq!(out.dim(), (6, 12, 1));
        for x in 1..11 {
            let want = (x as f32 + 0.5) / 2.0 - 0.5;
            assert!(
                (out[[2, x, 0]] - want).abs() < 1e-6,
                "x={x}: {}",
                out[[2, x, 0]]
            );
        }
        assert_eq!(out[[0, 0, 0]], 0.0); // replicated border
        assert_eq!(out[[0, 11, 0]], 5.0);
    }

    #[test]
    fn sparse_resize_moves_values_without_interpolating() {
        let mut flow = Array3::<f32>::zeros((4, 4, 2));
        let mut valid = Array2::from_elem((4, 4), false);
        flow[[1, 2, 0]] = 3.0;
        flow[[1, 2, 1]] = -1.0;
        valid[[1, 2]] = true;
        let (f1, v1) = resize_sparse_flow(&flow, &valid, 2.0, 1.5);
        assert_eq!(v1.dim(), (6, 8));
        assert_eq!(v1.iter().filter(|&&v| v).count(), 1);
        // x: floor(2.5 * 2) = 5, y: floor(1.5 * 1.5) = 2.
        assert!(v1[[2, 5]]);
        assert_eq!(f1[[2, 5, 0]], 6.0);
        assert_eq!(f1[[2, 5, 1]], -1.5);
    }

    #[test]
    fn flips_negate_the_matching_component() {
        let flow =
            Array3::from_shape_fn((2, 3, 2), |(y, x, c)| (10 * y + x) as f32 + c as f32 * 0.5);
        let h = flip_flow(&flow, 1);
        assert_eq!(h[[0, 0, 0]], -flow[[0, 2, 0]]);
        assert_eq!(h[[0, 0, 1]], flow[[0, 2, 1]]);
        let v = flip_flow(&flow, 0);
        assert_eq!(v[[0, 1, 0]], flow[[1, 1, 0]]);
        assert_eq!(v[[0, 1, 1]], -flow[[1, 1, 1]]);
    }
}
