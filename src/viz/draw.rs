//! Minimal raster drawing on `[H, W, 3]` u8 RGB canvases: blended pixels, clipped lines,
//! circles. Coordinates are pixel centres in (x, y) = (column, row); anything outside the
//! canvas (or non-finite) is clipped silently, so callers may pass any point.

use ndarray::{s, Array3, ArrayView3};

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Blends `color` into pixel (x, y) with opacity `alpha` in [0, 1]; out-of-canvas is a no-op.
pub fn blend_pixel(canvas: &mut Array3<u8>, x: i64, y: i64, color: Rgb, alpha: f32) {
    let (h, w, _) = canvas.dim();
    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
        return;
    }
    let a = alpha.clamp(0.0, 1.0);
    for (c, &value) in color.iter().enumerate() {
        let old = f32::from(canvas[[y as usize, x as usize, c]]);
        canvas[[y as usize, x as usize, c]] = (old + a * (f32::from(value) - old)).round() as u8;
    }
}

/// Clips the segment p0-p1 to the rectangle [lo.0, hi.0] x [lo.1, hi.1] (Liang-Barsky), in
/// f64 so far-away endpoints keep sub-pixel precision. Returns `None` when nothing of it is
/// inside or an endpoint is not finite.
fn clip_segment(
    p0: [f64; 2],
    p1: [f64; 2],
    lo: [f64; 2],
    hi: [f64; 2],
) -> Option<([f64; 2], [f64; 2])> {
    if !p0.iter().chain(p1.iter()).all(|v| v.is_finite()) {
        return None;
    }
    let d = [p1[0] - p0[0], p1[1] - p0[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        for (p, q) in [
            (-d[axis], p0[axis] - lo[axis]),
            (d[axis], hi[axis] - p0[axis]),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else if p < 0.0 {
                t0 = t0.max(q / p);
            } else {
                t1 = t1.min(q / p);
            }
        }
    }
    (t0 <= t1).then(|| {
        let at = |t: f64| [p0[0] + t * d[0], p0[1] + t * d[1]];
        (at(t0), at(t1))
    })
}

/// Draws a 1-pixel line from `p0` to `p1` (DDA: one pixel per step along the major axis),
/// blended with opacity `alpha`.
pub fn draw_line(canvas: &mut Array3<u8>, p0: [f32; 2], p1: [f32; 2], color: Rgb, alpha: f32) {
    let (h, w, _) = canvas.dim();
    let wide = |p: [f32; 2]| [f64::from(p[0]), f64::from(p[1])];
    // Clip to the pixel centres, so rounding never steps outside nor skips the border pixel.
    let hi = [w as f64 - 1.0, h as f64 - 1.0];
    let Some((a, b)) = clip_segment(wide(p0), wide(p1), [0.0, 0.0], hi) else {
        return;
    };
    let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as i64;
    for i in 0..=steps {
        let t = if steps == 0 {
            0.0
        } else {
            i as f64 / steps as f64
        };
        let x = (a[0] + t * (b[0] - a[0])).round() as i64;
        let y = (a[1] + t * (b[1] - a[1])).round() as i64;
        blend_pixel(canvas, x, y, color, alpha);
    }
}

/// Draws a filled disc of `radius` pixels around `center` (pixels whose centre is within
/// `radius + 0.5`).
pub fn draw_disc(canvas: &mut Array3<u8>, center: [f32; 2], radius: f32, color: Rgb) {
    draw_annulus(canvas, center, -1.0, radius + 0.5, color);
}

/// Draws a circle outline of `radius` pixels, about 1.5 px thick.
pub fn draw_circle(canvas: &mut Array3<u8>, center: [f32; 2], radius: f32, color: Rgb) {
    draw_annulus(canvas, center, radius - 0.75, radius + 0.75, color);
}

/// Colours pixels whose centre lies at distance in (inner, outer] from `center`.
fn draw_annulus(canvas: &mut Array3<u8>, center: [f32; 2], inner: f32, outer: f32, color: Rgb) {
    let (h, w, _) = canvas.dim();
    if !(center[0].is_finite() && center[1].is_finite() && outer.is_finite()) {
        return;
    }
    let x_lo = (center[0] - outer).floor().max(0.0) as i64;
    let y_lo = (center[1] - outer).floor().max(0.0) as i64;
    let x_hi = (center[0] + outer).ceil().min(w as f32 - 1.0) as i64;
    let y_hi = (center[1] + outer).ceil().min(h as f32 - 1.0) as i64;
    for y in y_lo..=y_hi {
        for x in x_lo..=x_hi {
            let d = ((x as f32 - center[0]).powi(2) + (y as f32 - center[1]).powi(2)).sqrt();
            if d > inner && d <= outer {
                blend_pixel(canvas, x, y, color, 1.0);
            }
        }
    }
}

/// Places frames side by side on a white canvas `gap` pixels apart (heights may differ; the
/// canvas is as tall as the tallest). Returns the canvas and each frame's x offset.
pub fn side_by_side(frames: &[ArrayView3<u8>], gap: usize) -> (Array3<u8>, Vec<usize>) {
    let height = frames.iter().map(|f| f.dim().0).max().unwrap_or(0);
    let width =
        frames.iter().map(|f| f.dim().1).sum::<usize>() + gap * frames.len().saturating_sub(1);
    let mut canvas = Array3::from_elem((height, width, 3), 255u8);
    let mut offsets = Vec::with_capacity(frames.len());
    let mut x = 0;
    for frame in frames {
        let (h, w, _) = frame.dim();
        canvas.slice_mut(s![0..h, x..x + w, ..]).assign(frame);
        offsets.push(x);
        x += w + gap;
    }
    (canvas, offsets)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn painted(canvas: &Array3<u8>) -> Vec<(usize, usize)> {
        let (h, w, _) = canvas.dim();
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if canvas[[y, x, 0]] != 0 {
                    out.push((x, y));
                }
            }
        }
        out
    }

    #[test]
    fn lines_are_connected_and_hit_both_endpoints() {
        let mut c = Array3::zeros((6, 8, 3));
        draw_line(&mut c, [1.0, 1.0], [6.0, 3.0], [255, 0, 0], 1.0);
        let px = painted(&c);
        assert!(px.contains(&(1, 1)) && px.contains(&(6, 3)));
        assert_eq!(
            px.len(),
            6,
            "one pixel per column along the major axis: {px:?}"
        );
        let mut xs: Vec<usize> = px.iter().map(|p| p.0).collect();
        xs.sort_unstable();
        assert_eq!(xs, vec![1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn lines_are_clipped_not_panicking() {
        let mut c = Array3::zeros((5, 5, 3));
        draw_line(&mut c, [-1e9, 2.0], [1e9, 2.0], [255, 0, 0], 1.0);
        assert_eq!(painted(&c), (0..5).map(|x| (x, 2)).collect::<Vec<_>>());
        let mut c = Array3::zeros((5, 5, 3));
        draw_line(&mut c, [f32::NAN, 0.0], [3.0, 3.0], [255, 0, 0], 1.0);
        draw_line(&mut c, [-3.0, -1.0], [-1.0, -3.0], [255, 0, 0], 1.0);
        assert!(painted(&c).is_empty());
    }

    #[test]
    fn disc_circle_and_blend() {
        let mut c = Array3::zeros((9, 9, 3));
        draw_disc(&mut c, [4.0, 4.0], 1.0, [255, 0, 0]);
        // radius 1 (+0.5): the centre and its 4 neighbours; diagonals are at 1.41 < 1.5 too.
        assert_eq!(painted(&c).len(), 9);
        let mut c = Array3::zeros((9, 9, 3));
        draw_circle(&mut c, [4.0, 4.0], 3.0, [255, 0, 0]);
        assert!(c[[4, 4, 0]] == 0 && c[[4, 7, 0]] == 255 && c[[1, 4, 0]] == 255);
        let mut c = Array3::zeros((1, 1, 3));
        blend_pixel(&mut c, 0, 0, [200, 100, 0], 0.5);
        assert_eq!(c.as_slice().unwrap(), &[100, 50, 0]);
        blend_pixel(&mut c, -1, 0, [255, 255, 255], 1.0);
        draw_disc(&mut c, [1e30, f32::INFINITY], 3.0, [255, 0, 0]);
        assert_eq!(c.as_slice().unwrap(), &[100, 50, 0]);
    }

    #[test]
    fn side_by_side_places_frames_with_a_white_gap() {
        let a = Array3::from_elem((2, 3, 3), 10u8);
        let b = Array3::from_elem((3, 2, 3), 20u8);
        let (c, offsets) = side_by_side(&[a.view(), b.view()], 1);
        assert_eq!(c.dim(), (3, 6, 3));
        assert_eq!(offsets, vec![0, 4]);
        assert_eq!(
            (c[[0, 0, 0]], c[[0, 3, 0]], c[[2, 0, 0]], c[[2, 5, 0]]),
            (10, 255, 255, 20)
        );
    }
}
