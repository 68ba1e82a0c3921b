//! The Middlebury flow colour coding (Baker et al. 2011, as RAFT's `flow_viz.py`): hue = flow
//! direction on a 55-colour wheel (RY 15, YG 6, GC 4, CB 11, BM 13, MR 6), saturation = magnitude
//! normalised by the largest magnitude in the field.

use ndarray::{Array3, ArrayView3};

/// The colour wheel: 55 RGB entries.
fn wheel() -> Vec<[f64; 3]> {
    let segs: [(usize, [f64; 3], [f64; 3]); 6] = [
        (15, [255.0, 0.0, 0.0], [0.0, 255.0, 0.0]), // red -> yellow: G rises
        (6, [255.0, 255.0, 0.0], [-255.0, 0.0, 0.0]), // yellow -> green: R falls
        (4, [0.0, 255.0, 0.0], [0.0, 0.0, 255.0]),  // green -> cyan: B rises
        (11, [0.0, 255.0, 255.0], [0.0, -255.0, 0.0]), // cyan -> blue: G falls
        (13, [0.0, 0.0, 255.0], [255.0, 0.0, 0.0]), // blue -> magenta: R rises
        (6, [255.0, 0.0, 255.0], [0.0, 0.0, -255.0]), // magenta -> red: B falls
    ];
    let mut out = Vec::with_capacity(55);
    for (n, start, delta) in segs {
        for i in 0..n {
            let t = (255.0 * i as f64 / n as f64).floor() / 255.0; // the reference's integer steps
            out.push([
                start[0] + delta[0] * t,
                start[1] + delta[1] * t,
                start[2] + delta[2] * t,
            ]);
        }
    }
    out
}

/// Colours flow `[H, W, 2]` (u, v) as RGB `[H, W, 3]`.
pub fn flow_to_rgb(flow: &ArrayView3<f32>) -> Array3<u8> {
    let (h, w, _) = flow.dim();
    let wheel = wheel();
    let ncols = wheel.len() as f64;
    let max_rad = flow
        .outer_iter()
        .flat_map(|row| {
            row.outer_iter()
                .map(|p| (p[0] as f64).hypot(p[1] as f64))
                .collect::<Vec<_>>()
        })
        .fold(0.0f64, f64::max)
        .max(1e-5);
    let mut out = Array3::<u8>::zeros((h, w, 3));
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (
                flow[[y, x, 0]] as f64 / max_rad,
                flow[[y, x, 1]] as f64 / max_rad,
            );
            let rad = u.hypot(v);
            let a = (-v).atan2(-u) / std::f64::consts::PI;
            let fk = (a + 1.0) / 2.0 * (ncols - 1.0);
            let k0 = fk.floor() as usize % wheel.len();
            let k1 = (k0 + 1) % wheel.len();
            let f = fk - fk.floor();
            for c in 0..3 {
                let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
                let col = if rad <= 1.0 {
                    1.0 - rad * (1.0 - col)
                } else {
                    col * 0.75
                };
                out[[y, x, c]] = (255.0 * col).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_flow_is_white_and_directions_differ() {
        let mut f = Array3::<f32>::zeros((1, 3, 2));
        f[[0, 1, 0]] = 1.0; // right
        f[[0, 2, 1]] = 1.0; // down
        let c = flow_to_rgb(&f.view());
        assert_eq!([c[[0, 0, 0]], c[[0, 0, 1]], c[[0, 0, 2]]], [255, 255, 255]);
        assert_ne!(
            [c[[0, 1, 0]], c[[0, 1, 1]], c[[0, 1, 2]]],
            [c[[0, 2, 0]], c[[0, 2, 1]], c[[0, 2, 2]]]
        );
        assert_eq!(wheel().len(), 55);
    }
}
