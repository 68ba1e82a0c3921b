//! Key-point errors on frame 1: each key point a dot coloured by its end-point error (the
//! distance between its predicted and true match, in px), on a grey copy of frame 1, with a
//! colour bar in px and a title. Where the paper's match picture ([`super::matches`]) draws a
//! line per key point across both frames, which a few hundred key points turn into a tangle,
//! this one stays readable: at most [`MAX_DOTS`] dots, an even, deterministic subsample.

use std::path::Path;

use image::RgbImage;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::canvas::{tick_label, PlotError, INK, INK_RGB};
use super::matches::Match;
use super::text::Text;
use ndarray::ArrayView3;

/// At most this many key points are drawn.
pub const MAX_DOTS: usize = 150;
/// The frame is enlarged by a whole factor to about this width (never shrunk).
const TARGET_WIDTH: usize = 768;
/// Rows above the frame for the title.
pub const TITLE_BAND: usize = 36;
/// Rows below the frame for the note on what is shown.
pub const NOTE_BAND: usize = 28;
/// Columns right of the frame for the colour bar, its ticks and its label.
pub const BAR_PANEL: usize = 110;
/// The colour bar: its width, and its offset from the frame's right edge.
const BAR_W: usize = 18;
const BAR_GAP: usize = 16;
/// Dot radius in pixels of the picture.
const DOT_RADIUS: i32 = 5;

/// What the picture shows, for its caption and the tests.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorPicture {
    pub image: RgbImage,
    /// Key points drawn.
    pub shown: usize,
    /// Key points with a known ground truth (the subsample is taken from these).
    pub total: usize,
    /// The colour bar's top value (px); larger errors take its colour.
    pub vmax: f64,
    /// Mean error over all `total` key points (px).
    pub mean: f64,
    /// Where the colour bar is: `(x0, y_top, x1, y_bottom)`, picture pixels, inclusive.
    pub bar: (usize, usize, usize, usize),
}

/// `n` indices out of `0..total`, evenly spread and in order (all of them when `total <= n`).
pub fn subsample(total: usize, n: usize) -> Vec<usize> {
    if total <= n {
        return (0..total).collect();
    }
    // centre of each of n equal slices: distinct because total > n
    (0..n).map(|i| (2 * i + 1) * total / (2 * n)).collect()
}

/// The colour of `t` in `[0, 1]` (clamped): blue (small error) through pale yellow to red
/// (large), ColorBrewer's RdYlBu reversed.
pub fn error_colour(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [44.0, 123.0, 182.0],
        [171.0, 217.0, 233.0],
        [255.0, 255.0, 191.0],
        [253.0, 174.0, 97.0],
        [215.0, 25.0, 28.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let f = t * (STOPS.len() - 1) as f64;
    let i = (f.floor() as usize).min(STOPS.len() - 2);
    let w = f - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (STOPS[i][k] * (1.0 - w) + STOPS[i + 1][k] * w).round() as u8;
    }
    c
}

/// A round step of about `span / 4`: 1, 2 or 5 times a power of ten.
fn nice_step(span: f64) -> f64 {
    let raw = (span / 4.0).max(1e-9);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * p)
}

/// The colour bar's top: the 95th percentile of `errors` rounded up to a tick, so one outlier
/// does not wash out the rest (larger ones saturate, the top tick reads `>=`).
fn scale_top(errors: &[f64]) -> f64 {
    let mut e: Vec<f64> = errors.iter().copied().filter(|v| v.is_finite()).collect();
    if e.is_empty() {
        return 1.0;
    }
    e.sort_by(f64::total_cmp);
    let p95 = e[((e.len() - 1) as f64 * 0.95).round() as usize].max(1e-3);
    let step = nice_step(p95);
    (p95 / step).ceil() * step
}

/// Draws the key-point errors of `matches` (frame-1 positions, predicted and true matches) on
/// `frame1` (`[H, W, 3]` RGB). Key points without ground truth are left out.
pub fn draw_keypoint_errors(
    frame1: &ArrayView3<u8>,
    matches: &[Match],
    title: &str,
) -> Result<ErrorPicture, PlotError> {
    let (fh, fw, _) = frame1.dim();
    let s = (TARGET_WIDTH / fw.max(1)).max(1);
    let (pw, ph) = (fw * s, fh * s);
    let (width, height) = (pw + BAR_PANEL, TITLE_BAND + ph + NOTE_BAND);
    let known: Vec<([f32; 2], f64)> = matches
        .iter()
        .filter_map(|m| {
            m.ground_truth.map(|g| {
                let (dx, dy) = (m.predicted[0] - g[0], m.predicted[1] - g[1]);
                (m.query, ((dx * dx + dy * dy) as f64).sqrt())
            })
        })
        .collect();
    let errors: Vec<f64> = known.iter().map(|k| k.1).collect();
    let vmax = scale_top(&errors);
    let mean = if errors.is_empty() {
        f64::NAN
    } else {
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let mut shown: Vec<([f32; 2], f64)> = subsample(known.len(), MAX_DOTS)
        .into_iter()
        .map(|i| known[i])
        .collect();
    // the largest errors last, on top
    shown.sort_by(|a, b| a.1.total_cmp(&b.1));

    // white picture; frame 1 in grey, lightened, so the coloured dots stand out
    let mut buf = vec![255u8; width * height * 3];
    for y in 0..ph {
        for x in 0..pw {
            let p = frame1.slice(ndarray::s![y / s, x / s, ..]);
            let g = 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64;
            let v = (70.0 + 0.6 * g).round() as u8;
            let o = ((TITLE_BAND + y) * width + x) * 3;
            buf[o..o + 3].fill(v);
        }
    }
    let bar_x0 = pw + BAR_GAP;
    // below the bar's name, above the frame's bottom edge
    let (bar_top, bar_bottom) = (TITLE_BAND + 30, TITLE_BAND + ph.saturating_sub(8).max(40));
    {
        let root =
            BitMapBackend::with_buffer(&mut buf, (width as u32, height as u32)).into_drawing_area();
        if !title.is_empty() {
            let at = (width as i32 / 2, TITLE_BAND as i32 / 2);
            root.draw(&Text::new(title, at, 19.0, INK_RGB).anchored(HPos::Center, VPos::Center))?;
        }
        let off = |p: [f32; 2]| {
            (
                ((p[0] + 0.5) * s as f32) as i32,
                TITLE_BAND as i32 + ((p[1] + 0.5) * s as f32) as i32,
            )
        };
        for (q, e) in &shown {
            let c = error_colour(e / vmax);
            let at = off(*q);
            root.draw(&Circle::new(at, DOT_RADIUS + 1, BLACK.filled()))?;
            root.draw(&Circle::new(
                at,
                DOT_RADIUS,
                RGBColor(c[0], c[1], c[2]).filled(),
            ))?;
        }
        // colour bar: vmax at the top, 0 at the bottom
        let span = (bar_bottom - bar_top).max(1) as f64;
        for y in bar_top..=bar_bottom {
            let c = error_colour((bar_bottom - y) as f64 / span);
            root.draw(&PathElement::new(
                vec![
                    (bar_x0 as i32, y as i32),
                    ((bar_x0 + BAR_W - 1) as i32, y as i32),
                ],
                RGBColor(c[0], c[1], c[2]),
            ))?;
        }
        root.draw(&Rectangle::new(
            [
                (bar_x0 as i32 - 1, bar_top as i32 - 1),
                ((bar_x0 + BAR_W) as i32, bar_bottom as i32 + 1),
            ],
            INK,
        ))?;
        let step = nice_step(vmax);
        let saturated = errors.iter().any(|&e| e > vmax);
        let ticks = (vmax / step).round() as usize;
        for k in 0..=ticks {
            let v = k as f64 * step;
            let y = bar_bottom as i32 - (v / vmax * span).round() as i32;
            let x = (bar_x0 + BAR_W) as i32;
            root.draw(&PathElement::new(vec![(x, y), (x + 4, y)], INK))?;
            let label = if k == ticks && saturated {
                format!("≥{}", tick_label(v))
            } else {
                tick_label(v)
            };
            root.draw(&Text::new(&label, (x + 7, y), 14.0, INK_RGB))?;
        }
        let at = ((bar_x0 + BAR_W / 2 + 10) as i32, bar_top as i32 - 10);
        let unit = Text::new("EPE (px)", at, 14.0, INK_RGB).anchored(HPos::Center, VPos::Bottom);
        root.draw(&unit)?;
        let note = if known.is_empty() {
            "no key point with a known ground truth".to_string()
        } else {
            let which = if shown.len() < known.len() {
                format!(
                    "{} of {} key points (evenly subsampled)",
                    shown.len(),
                    known.len()
                )
            } else {
                format!("all {} key points", known.len())
            };
            format!(
                "{which}; mean error over all {}: {} px",
                known.len(),
                tick_label(mean)
            )
        };
        let at = (6, (TITLE_BAND + ph + NOTE_BAND / 2) as i32);
        root.draw(&Text::new(&note, at, 14.0, INK_RGB))?;
        root.present()?;
    }
    let image =
        RgbImage::from_raw(width as u32, height as u32, buf).expect("buffer of width*height*3");
    Ok(ErrorPicture {
        image,
        shown: shown.len(),
        total: known.len(),
        vmax,
        mean,
        bar: (bar_x0, bar_top, bar_x0 + BAR_W - 1, bar_bottom),
    })
}

/// [`draw_keypoint_errors`], saved as PNG at `path`.
pub fn write_keypoint_errors_png(
    path: &Path,
    frame1: &ArrayView3<u8>,
    matches: &[Match],
    title: &str,
) -> Result<ErrorPicture, PlotError> {
    let pic = draw_keypoint_errors(frame1, matches, title)?;
    pic.image.save(path)?;
    Ok(pic)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// Ink of antialiased text (thin strokes cover pixels partly).
    fn dark(p: &image::Rgb<u8>) -> bool {
        p.0.iter().all(|&v| v < 160)
    }

    /// `n` key points on a grid over a `h x w` frame, the error growing with the index.
    fn grid_matches(n: usize, h: usize, w: usize) -> Vec<Match> {
        (0..n)
            .map(|i| {
                let q = [(i * 7 % w) as f32, (i * 7 / w * 3 % h) as f32];
                let e = i as f32 / n as f32 * 4.0;
                Match {
                    query: q,
                    predicted: [q[0] + 1.0 + e, q[1]],
                    ground_truth: Some([q[0] + 1.0, q[1]]),
                }
            })
            .collect()
    }

    #[test]
    fn subsample_is_even_capped_and_deterministic() {
        let s = subsample(1000, MAX_DOTS);
        assert_eq!(s.len(), MAX_DOTS);
        assert!(s.windows(2).all(|w| w[0] < w[1]), "distinct, in order");
        assert!(s[0] < 1000 / MAX_DOTS && *s.last().unwrap() >= 1000 - 1000 / MAX_DOTS);
        assert_eq!(s, subsample(1000, MAX_DOTS));
        assert_eq!(subsample(151, 150).len(), 150);
        assert_eq!(subsample(40, 150), (0..40).collect::<Vec<_>>());
    }

    #[test]
    fn colours_run_blue_to_red_and_clamp() {
        assert_eq!(error_colour(0.0), [44, 123, 182]);
        assert_eq!(error_colour(1.0), [215, 25, 28]);
        assert_eq!(error_colour(7.0), error_colour(1.0));
        assert_eq!(error_colour(-1.0), error_colour(0.0));
        assert_eq!(error_colour(f64::NAN), error_colour(1.0));
        assert_eq!(error_colour(0.5), [255, 255, 191]);
    }

    #[test]
    fn picture_caps_dots_and_has_title_colour_bar_and_size() {
        let (h, w) = (48, 64);
        let frame = Array3::from_shape_fn((h, w, 3), |(y, x, c)| ((x * 3 + y * 5 + c) % 256) as u8);
        let mut m = grid_matches(900, h, w);
        m.push(Match {
            query: [1.0, 1.0],
            predicted: [2.0, 2.0],
            ground_truth: None,
        });
        let pic = draw_keypoint_errors(&frame.view(), &m, "RAFT L_p: key-point error").unwrap();
        let s = TARGET_WIDTH / w;
        let (pw, ph) = (w * s, h * s);
        assert_eq!(
            pic.image.dimensions(),
            (
                (pw + BAR_PANEL) as u32,
                (TITLE_BAND + ph + NOTE_BAND) as u32
            )
        );
        assert_eq!(
            (pic.shown, pic.total),
            (MAX_DOTS, 900),
            "no ground truth: left out"
        );
        // errors run 0..4 px; the 95th percentile 3.8 rounds up to the tick 4
        assert_eq!(pic.vmax, 4.0);
        assert!((pic.mean - 2.0).abs() < 0.01, "{}", pic.mean);
        let px = |x: usize, y: usize| pic.image.get_pixel(x as u32, y as u32).0;
        // the colour bar: red at the top, blue at the bottom, in its column only
        let (x0, top, x1, bottom) = pic.bar;
        assert_eq!(px((x0 + x1) / 2, top), error_colour(1.0));
        assert_eq!(px((x0 + x1) / 2, bottom), error_colour(0.0));
        assert!(x0 >= pw && x1 < pw + BAR_PANEL);
        // tick labels right of the bar, a title above the frame, a note below
        let ink = |xs: std::ops::Range<usize>, ys: std::ops::Range<usize>| {
            ys.flat_map(|y| xs.clone().map(move |x| (x, y)))
                .filter(|&(x, y)| dark(pic.image.get_pixel(x as u32, y as u32)))
                .count()
        };
        assert!(ink(x1 + 6..pw + BAR_PANEL, top..bottom) > 40, "tick labels");
        assert!(ink(0..pw, 0..TITLE_BAND) > 100, "title");
        assert!(
            ink(0..pw, TITLE_BAND + ph..TITLE_BAND + ph + NOTE_BAND) > 100,
            "note"
        );
        // dots: pixels of a colour-map colour inside the frame (the grey frame has none)
        let coloured = (TITLE_BAND..TITLE_BAND + ph)
            .flat_map(|y| (0..pw).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let c = px(x, y);
                c[0] != c[1] || c[1] != c[2]
            })
            .count();
        let r = DOT_RADIUS as usize;
        assert!(coloured > MAX_DOTS * r * r, "{coloured} coloured pixels");
        assert!(
            coloured < (MAX_DOTS + 1) * 4 * (r + 1) * (r + 1),
            "{coloured}: more dots?"
        );
    }

    #[test]
    fn a_synthetic_pair_renders_readably() {
        // a demo-sized synthetic frame, 400 key points with a smooth error field (0.2-3 px)
        let (h, w) = (192, 256);
        let (img1, _, _) = crate::data::synthetic::synth_pair(h, w, 3, 0);
        let m: Vec<Match> = (0..400)
            .map(|i| {
                let q = [((i * 37) % w) as f32, ((i * 53) % h) as f32];
                let e = 0.2 + 2.8 * (0.5 + 0.5 * (q[0] / 40.0).sin() * (q[1] / 30.0).cos());
                Match {
                    query: q,
                    predicted: [q[0] + 2.0 + e, q[1] - 1.0],
                    ground_truth: Some([q[0] + 2.0, q[1] - 1.0]),
                }
            })
            .collect();
        let path = std::env::temp_dir().join(format!("ff-kperr-{}.png", std::process::id()));
        let pic = write_keypoint_errors_png(
            &path,
            &img1.view(),
            &m,
            "RAFT L_p: end-point error at ORB key points",
        )
        .unwrap();
        assert_eq!((pic.shown, pic.total), (MAX_DOTS, 400));
        assert_eq!(
            pic.image.dimensions(),
            (
                768 + BAR_PANEL as u32,
                (TITLE_BAND + 576 + NOTE_BAND) as u32
            )
        );
        assert!(pic.vmax >= 2.8 && pic.vmax <= 3.5, "{}", pic.vmax);
        let read = image::open(&path).unwrap().to_rgb8();
        assert_eq!(read, pic.image, "the PNG holds the picture");
        if std::env::var_os("FF_KEEP_PNG").is_none() {
            std::fs::remove_file(&path).unwrap();
        }
    }

    #[test]
    fn a_dot_has_the_colour_of_its_error() {
        let frame = Array3::from_elem((40, 50, 3), 128u8);
        let m = [
            Match {
                query: [10.0, 20.0],
                predicted: [13.0, 24.0],
                ground_truth: Some([10.0, 20.0]),
            },
            Match {
                query: [40.0, 10.0],
                predicted: [40.0, 10.0],
                ground_truth: Some([40.0, 10.0]),
            },
        ];
        let pic = draw_keypoint_errors(&frame.view(), &m, "").unwrap();
        let s = TARGET_WIDTH / 50;
        let at = |q: [f32; 2]| {
            let (x, y) = (
                ((q[0] + 0.5) * s as f32) as u32,
                TITLE_BAND as u32 + ((q[1] + 0.5) * s as f32) as u32,
            );
            pic.image.get_pixel(x, y).0
        };
        // errors 5 and 0 px: the scale tops at the next tick of 2, 6 px; the second dot blue
        assert_eq!(pic.vmax, 6.0);
        assert_eq!(at(m[0].query), error_colour(5.0 / 6.0));
        assert_eq!(at(m[1].query), error_colour(0.0));
        assert_eq!((pic.shown, pic.total), (2, 2));
        let none = draw_keypoint_errors(&frame.view(), &[], "x").unwrap();
        assert_eq!((none.shown, none.total), (0, 0));
        assert!(none.mean.is_nan());
    }
}
