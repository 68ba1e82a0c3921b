//! The Middlebury flow colour code (Baker et al., ICCV 2007), exactly as `flow_vis` 0.1 and
//! RAFT's `core/utils/flow_viz.py` compute it: hue = flow direction on a 55-colour wheel,
//! saturation = magnitude relative to the normalization radius.
//!
//! Normalization: by the largest flow radius + 1e-5 (flow_vis's `flow_to_color`), or by a
//! fixed `max_flow` (pixels beyond it are darkened by 0.75, the wheel's "out of range"
//! branch). flow_vis's `clip_flow` argument (which clips u and v to `[0, clip]`) is *not*
//! reproduced. Unknown flow (`|u|` or `|v|` > 1e9, NaN, or marked invalid) is black and does
//! not count towards the largest radius, as in Middlebury's `flowToColor`.

use crate::data::io::UNKNOWN_FLOW_THRESH;
use ndarray::{Array2, Array3, ArrayView2, ArrayView3};

/// Segment lengths of the wheel: red-yellow, yellow-green, green-cyan, cyan-blue,
/// blue-magenta, magenta-red.
const SEGMENTS: [usize; 6] = [15, 6, 4, 11, 13, 6];
/// Number of colours on the wheel (55).
pub const NCOLS: usize = 55;
/// Added to the largest radius before normalizing (flow_vis's `epsilon`).
const EPSILON: f32 = 1e-5;

/// The 55 x 3 colour wheel in 0..=255 (flow_vis `make_colorwheel`): within each segment one
/// channel ramps `floor(255 * i / n)` up or `255 - floor(255 * i / n)` down.
pub fn colorwheel() -> [[f64; 3]; NCOLS] {
    let mut wheel = [[0.0; 3]; NCOLS];
    let ramp = |i: usize, n: usize| (255.0 * i as f64 / n as f64).floor();
    // (channel held at 255, ramping channel, ramp rises?) per segment.
    let plan = [
        (0, 1, true),
        (1, 0, false),
        (1, 2, true),
        (2, 1, false),
        (2, 0, true),
        (0, 2, false),
    ];
    let mut col = 0;
    for (&n, &(full, ramped, rising)) in SEGMENTS.iter().zip(plan.iter()) {
        for i in 0..n {
            wheel[col + i][full] = 255.0;
            wheel[col + i][ramped] = if rising {
                ramp(i, n)
            } else {
                255.0 - ramp(i, n)
            };
        }
        col += n;
    }
    wheel
}

/// Colours already-normalized flow (flow_vis `flow_uv_to_colors`): the direction
/// `atan2(-v, -u) / pi` picks a fractional wheel position `fk = (a + 1) / 2 * 54`, colours of
/// neighbouring entries are blended linearly, then desaturated towards white by the radius
/// (`1 - r (1 - c)` for r <= 1) or darkened (`0.75 c`) beyond; output `floor(255 c)`.
/// Angles and radii are computed in f32 and colours in f64, as numpy does for f32 flow.
pub fn normalized_uv_to_color(u: f32, v: f32, wheel: &[[f64; 3]; NCOLS]) -> [u8; 3] {
    let rad = (u * u + v * v).sqrt();
    let a = (-v).atan2(-u) / std::f32::consts::PI;
    let fk = (a + 1.0) / 2.0 * (NCOLS - 1) as f32;
    let k0 = (fk.floor() as usize).min(NCOLS - 1);
    let k1 = if k0 + 1 == NCOLS { 0 } else { k0 + 1 };
    let f = f64::from(fk) - k0 as f64;
    let rad = f64::from(rad);
    let mut rgb = [0u8; 3];
    for (i, out) in rgb.iter_mut().enumerate() {
        let col = (1.0 - f) * wheel[k0][i] / 255.0 + f * wheel[k1][i] / 255.0;
        let col = if rad <= 1.0 {
            1.0 - rad * (1.0 - col)
        } else {
            col * 0.75
        };
        *out = (255.0 * col).floor().clamp(0.0, 255.0) as u8;
    }
    rgb
}

/// Whether a flow vector is known: finite, `|u|, |v| <= 1e9`.
fn is_known(u: f32, v: f32) -> bool {
    u.abs() <= UNKNOWN_FLOW_THRESH && v.abs() <= UNKNOWN_FLOW_THRESH
}

/// Colours a `[H, W, 2]` flow field as `[H, W, 3]` RGB. `valid` (optional, `[H, W]`) blacks out
/// pixels such as KITTI's missing ground truth; `max_flow` fixes the normalization radius
/// (default: the largest known radius + 1e-5).
///
/// # Panics
/// If `flow` is not `[H, W, 2]` or `valid` is not `[H, W]` (shapes come from code; the CLI
/// checks what it reads).
pub fn flow_to_color(
    flow: &ArrayView3<f32>,
    valid: Option<&ArrayView2<bool>>,
    max_flow: Option<f32>,
) -> Array3<u8> {
    let (h, w, c) = flow.dim();
    assert_eq!(
        c,
        2,
        "flow_to_color: flow must be [H, W, 2], got {:?}",
        flow.shape()
    );
    let known = Array2::from_shape_fn((h, w), |(y, x)| {
        is_known(flow[[y, x, 0]], flow[[y, x, 1]]) && valid.map(|m| m[[y, x]]) != Some(false)
    });
    if let Some(m) = valid {
        assert_eq!(
            m.dim(),
            (h, w),
            "flow_to_color: valid {:?} vs flow {:?}",
            m.shape(),
            flow.shape()
        );
    }
    let norm = max_flow.unwrap_or_else(|| {
        let rad_max = known
            .indexed_iter()
            .filter(|(_, &k)| k)
            .map(|((y, x), _)| (flow[[y, x, 0]].powi(2) + flow[[y, x, 1]].powi(2)).sqrt())
            .fold(0.0f32, f32::max);
        rad_max + EPSILON
    });
    let wheel = colorwheel();
    let mut image = Array3::<u8>::zeros((h, w, 3));
    for ((y, x), &k) in known.indexed_iter() {
        if k {
            let rgb =
                normalized_uv_to_color(flow[[y, x, 0]] / norm, flow[[y, x, 1]] / norm, &wheel);
            for (i, &value) in rgb.iter().enumerate() {
                image[[y, x, i]] = value;
            }
        }
    }
    image
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::io::{read_flo, read_rgb};
    use ndarray::array;
    use std::path::Path;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name)
    }

    fn max_channel_diff(a: &Array3<u8>, b: &Array3<u8>) -> u8 {
        assert_eq!(a.dim(), b.dim());
        a.iter()
            .zip(b.iter())
            .map(|(&p, &q)| p.abs_diff(q))
            .max()
            .unwrap()
    }

    #[test]
    fn wheel_has_55_colours_with_the_middlebury_anchors() {
        let wheel = colorwheel();
        assert_eq!(SEGMENTS.iter().sum::<usize>(), NCOLS);
        assert_eq!(wheel[0], [255.0, 0.0, 0.0]); // red
        assert_eq!(wheel[1], [255.0, 17.0, 0.0]); // floor(255 / 15)
        assert_eq!(wheel[15], [255.0, 255.0, 0.0]); // yellow
        assert_eq!(wheel[21], [0.0, 255.0, 0.0]); // green
        assert_eq!(wheel[25], [0.0, 255.0, 255.0]); // cyan
        assert_eq!(wheel[36], [0.0, 0.0, 255.0]); // blue
        assert_eq!(wheel[49], [255.0, 0.0, 255.0]); // magenta
        assert_eq!(wheel[54], [255.0, 0.0, 43.0]); // 255 - floor(255 * 5 / 6)
    }

    #[test]
    fn matches_flow_vis_on_the_fixture_within_one_level() {
        // scripts/fixtures/make_flowviz_fixture.py: flow_vis.flow_to_color(flow).
        let flow = read_flo(&fixture("flow_viz_input.flo")).unwrap();
        let expected = read_rgb(&fixture("flow_viz_expected.ppm")).unwrap();
        let got = flow_to_color(&flow.view(), None, None);
        assert!(max_channel_diff(&got, &expected) <= 1);
        // Zero flow is white; +x (pixel (1, 0), flow (3, 0)) is a pale red, +y (pixel (3, 0),
        // flow (0, 3)) a pale orange-yellow.
        let px = |x: usize| [got[[0, x, 0]], got[[0, x, 1]], got[[0, x, 2]]];
        assert_eq!(px(0), [255, 255, 255]);
        let [r, g, b] = px(1);
        assert!(r == 255 && g == b && g < 200, "{:?}", px(1));
        let [r, g, b] = px(3);
        assert!(r == 255 && g > b + 20 && b < 200, "{:?}", px(3));
    }

    #[test]
    fn fixed_max_flow_matches_flow_vis_including_out_of_range_pixels() {
        // flow_vis.flow_uv_to_colors(u / 4, v / 4): 400 of 768 pixels lie beyond 4 px.
        let flow = read_flo(&fixture("flow_viz_input.flo")).unwrap();
        let expected = read_rgb(&fixture("flow_viz_max4_expected.ppm")).unwrap();
        let got = flow_to_color(&flow.view(), None, Some(4.0));
        assert!(max_channel_diff(&got, &expected) <= 1);
    }

    #[test]
    fn unknown_and_invalid_flow_is_black_and_ignored_by_the_normalization() {
        let flow = array![[[2.0f32, 0.0], [1e10, 0.0], [f32::NAN, 0.0], [0.0, 50.0]]];
        let valid = array![[true, true, true, false]];
        let got = flow_to_color(&flow.view(), Some(&valid.view()), None);
        for x in 1..4 {
            assert_eq!(
                got.slice(ndarray::s![0, x, ..]),
                array![0u8, 0, 0],
                "pixel {x}"
            );
        }
        // The only known pixel defines the radius: r = 2 / (2 + 1e-5) just below 1, fully
        // saturated wheel colour at angle atan2(-0, -2) = -pi -> wheel[0] = red.
        assert_eq!(got.slice(ndarray::s![0, 0, ..]), array![255u8, 0, 0]);
    }
}
