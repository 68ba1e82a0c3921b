//! Line plots (loss curves, optionally smoothed over the faint raw line) and scatter plots (the
//! PCA of key-point vs random-point features), with title, axis labels, tick labels and a legend.
//! Text comes from the embedded font (`font.rs`); the shared frame is in `canvas.rs`.

use std::ops::Range;
use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{faint, legend, render, rgb, text_style, tick_label, INK};
pub use super::canvas::{Plot, PlotError};
use super::smooth::smooth_points;

/// One data series.
#[derive(Clone, Copy, Debug)]
pub struct Series<'a> {
    /// Points `(x, y)`; non-finite ones are left out.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: [u8; 3],
    /// Name in the legend; empty for none.
    pub label: &'a str,
    /// Line plots only: `Some(window)` draws the raw line faint and over it the centred moving
    /// mean over `window` points (`smooth::moving_mean`), in full colour. Scatter plots ignore it.
    pub smooth: Option<usize>,
}

impl<'a> Series<'a> {
    /// A series drawn as is, labelled `label`.
    pub fn new(points: &'a [(f64, f64)], color: [u8; 3], label: &'a str) -> Self {
        Series {
            points,
            color,
            label,
            smooth: None,
        }
    }

    /// The same series with a smoothed line over the raw one.
    pub fn smoothed(self, window: usize) -> Self {
        Series {
            smooth: Some(window),
            ..self
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Lines,
    Dots,
}

/// Draws the series as connected lines and saves a PNG.
pub fn line_plot(path: &Path, plot: &Plot, series: &[Series]) -> Result<(), PlotError> {
    xy_plot(path, plot, series, Kind::Lines)
}

/// Draws the series as dots and saves a PNG.
pub fn scatter_plot(path: &Path, plot: &Plot, series: &[Series]) -> Result<(), PlotError> {
    xy_plot(path, plot, series, Kind::Dots)
}

/// The points of `s` that can be drawn on this plot's axes.
fn usable(s: &Series, log_y: bool) -> Vec<(f64, f64)> {
    s.points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0))
        .collect()
}

/// `lo..hi` widened by `pad` of its length on each side, never empty.
fn padded(lo: f64, hi: f64, pad: f64) -> Range<f64> {
    if lo > hi {
        return 0.0..1.0;
    }
    if hi - lo < 1e-12 * lo.abs().max(1.0) {
        let d = lo.abs().max(1.0) * 0.5;
        return lo - d..hi + d;
    }
    let d = (hi - lo) * pad;
    lo - d..hi + d
}

fn xy_plot(path: &Path, plot: &Plot, series: &[Series], kind: Kind) -> Result<(), PlotError> {
    let log = plot.log_y;
    let pts: Vec<Vec<(f64, f64)>> = series.iter().map(|s| usable(s, log)).collect();
    let ty = |y: f64| if log { y.log10() } else { y };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts.iter().flatten() {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(ty(y)), y1.max(ty(y)));
    }
    let xr = padded(x0, x1, if kind == Kind::Dots { 0.05 } else { 0.0 });
    let yr = padded(y0, y1, 0.05);
    let legend = legend(series.iter().map(|s| (s.label, s.color)));
    render(path, plot, &legend, |area| {
        let mut chart = ChartBuilder::on(area)
            .margin_left(8)
            .margin_right(24)
            .margin_top(6)
            .margin_bottom(6)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(xr.clone(), yr.clone())?;
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(plot.x_label)
            .y_desc(plot.y_label)
            .axis_desc_style(text_style(16.0, INK))
            .label_style(text_style(13.0, INK))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(AXIS);
        if log {
            // plotters' log axis leaves a range under a decade without ticks: ours are drawn below
            mesh.y_labels(0).disable_y_mesh();
        }
        mesh.draw()?;
        if log {
            let (ox, oy) = area.get_base_pixel();
            let style = text_style(13.0, INK).pos(Pos::new(HPos::Right, VPos::Center));
            for t in log_ticks(yr.start, yr.end) {
                let ly = t.log10();
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(xr.start, ly), (xr.end, ly)],
                    GRID,
                )))?;
                let (px, py) = chart.backend_coord(&(xr.start, ly));
                let (px, py) = (px - ox, py - oy);
                area.draw(&PathElement::new(vec![(px - 5, py), (px, py)], AXIS))?;
                area.draw_text(&tick_label(t), &style, (px - 8, py))?;
            }
        }
        for (s, p) in series.iter().zip(&pts) {
            let color = rgb(s.color);
            let tp = |p: &[(f64, f64)]| p.iter().map(|&(x, y)| (x, ty(y))).collect::<Vec<_>>();
            match kind {
                Kind::Dots => {
                    chart.draw_series(
                        tp(p).into_iter().map(|q| Circle::new(q, 3, color.filled())),
                    )?;
                }
                Kind::Lines => match s.smooth.filter(|&w| w > 1) {
                    Some(w) => {
                        let raw = faint(s.color, 0.35).stroke_width(1);
                        chart.draw_series(LineSeries::new(tp(p), raw))?;
                        let smooth = tp(&smooth_points(p, w));
                        chart.draw_series(LineSeries::new(smooth, color.stroke_width(2)))?;
                    }
                    None => {
                        chart.draw_series(LineSeries::new(tp(p), color.stroke_width(2)))?;
                    }
                },
            }
        }
        Ok(())
    })
}

const GRID: RGBColor = RGBColor(225, 225, 225);
const AXIS: RGBColor = RGBColor(90, 90, 90);

/// Tick values for a log axis spanning `10^a ..= 10^b`: 1-2-...-9, 1-2-5 or only powers of ten
/// per decade, whichever gives a readable count; 5 evenly spaced (in log) values when fewer
/// than 2 of those fall inside.
fn log_ticks(a: f64, b: f64) -> Vec<f64> {
    let decades = b - a;
    let mults: &[f64] = if decades > 3.5 {
        &[1.0]
    } else if decades > 1.5 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    };
    let step = if decades > 8.0 {
        (decades / 6.0).ceil() as i32
    } else {
        1
    };
    let mut out = Vec::new();
    let mut d = a.floor() as i32;
    while d <= b.ceil() as i32 {
        for m in mults {
            let t = m * 10f64.powi(d);
            if (a..=b).contains(&t.log10()) {
                out.push(t);
            }
        }
        d += step;
    }
    if out.len() < 2 {
        out = (1..=5)
            .map(|i| 10f64.powf(a + (b - a) * i as f64 / 6.0))
            .collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::canvas::{H, LEGEND_BAND, SWATCH, TITLE_BAND, W};
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("ff-plot-{}-{name}.png", std::process::id()))
    }

    fn dark(p: &image::Rgb<u8>) -> bool {
        p.0.iter().all(|&v| v < 100)
    }

    const RED: [u8; 3] = [200, 0, 0];
    const BLUE: [u8; 3] = [40, 90, 200];

    fn curve() -> Vec<(f64, f64)> {
        (0..200)
            .map(|i| {
                (
                    i as f64,
                    2.0 / (1.0 + i as f64 * 0.05) + 0.3 * ((i * 7919) % 13) as f64 / 13.0,
                )
            })
            .collect()
    }

    #[test]
    fn line_plot_has_size_title_and_legend_swatches() {
        let (a, b) = (
            curve(),
            curve().iter().map(|p| (p.0, p.1 * 0.7)).collect::<Vec<_>>(),
        );
        let series = [
            Series::new(&a, RED, "raft").smoothed(11),
            Series::new(&b, BLUE, "focusraft"),
        ];
        let plot = Plot {
            title: "training loss",
            x_label: "step",
            y_label: "loss",
            log_y: false,
        };
        let path = tmp("titled");
        line_plot(&path, &plot, &series).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        let title_ink = (0..TITLE_BAND).flat_map(|y| (0..W).map(move |x| (x, y)));
        let title_ink = title_ink
            .filter(|&(x, y)| dark(img.get_pixel(x, y)))
            .count();
        assert!(title_ink > 50, "{title_ink} dark pixels in the title band");
        // a full swatch-sized block of each series colour in the legend row
        for c in [RED, BLUE] {
            let n = (TITLE_BAND..TITLE_BAND + LEGEND_BAND)
                .flat_map(|y| (0..W).map(move |x| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
                .count() as i32;
            assert!(n >= SWATCH.0 * SWATCH.1, "colour {c:?}: {n} legend pixels");
        }
        // the smoothed red line and its faint raw line are both drawn
        let body = |c: [u8; 3]| {
            img.enumerate_pixels()
                .filter(|(_, y, p)| *y > TITLE_BAND + LEGEND_BAND && p.0 == c)
                .count()
        };
        assert!(body(RED) > 300, "smoothed line: {} pixels", body(RED));
        let pale = faint(RED, 0.35);
        assert!(
            body([pale.0, pale.1, pale.2]) > 100,
            "raw line under the smoothed one"
        );
        std::fs::remove_file(&path).unwrap();

        // the same without a title: the band stays white
        let path = tmp("untitled");
        line_plot(&path, &Plot { title: "", ..plot }, &series).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let ink = (0..TITLE_BAND).flat_map(|y| (0..W).map(move |x| (x, y)));
        assert_eq!(ink.filter(|&(x, y)| dark(img.get_pixel(x, y))).count(), 0);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn log_axis_and_bad_points_are_handled() {
        let pts = [(0.0, 10.0), (1.0, 0.0), (2.0, f64::NAN), (3.0, 0.1)];
        let plot = Plot {
            title: "log",
            log_y: true,
            ..Plot::default()
        };
        let path = tmp("log");
        line_plot(&path, &plot, &[Series::new(&pts, RED, "")]).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert!(img.pixels().filter(|p| p.0 == RED).count() > 100);
        // an empty plot still draws
        line_plot(&path, &plot, &[]).unwrap();
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn log_ticks_fit_the_range() {
        let close = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9 * y)
        };
        let t = log_ticks(0.95f64.log10(), 9.5f64.log10());
        assert!(
            close(&t, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]),
            "{t:?}"
        );
        let t = log_ticks(-2.5, 0.2);
        assert!(
            close(&t, &[0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0]),
            "{t:?}"
        );
        assert!(close(
            &log_ticks(-0.2, 6.3),
            &[1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6]
        ));
        assert_eq!(log_ticks(0.31, 0.39).len(), 5);
    }

    #[test]
    fn scatter_draws_dots_in_their_colours() {
        let a: Vec<(f64, f64)> = (0..50)
            .map(|i| ((i as f64).sin(), (i as f64 * 0.7).cos()))
            .collect();
        let b: Vec<(f64, f64)> = a.iter().map(|p| (p.0 + 3.0, p.1)).collect();
        let plot = Plot {
            title: "PCA",
            x_label: "PC 1",
            y_label: "PC 2",
            log_y: false,
        };
        let path = tmp("scatter");
        scatter_plot(
            &path,
            &plot,
            &[
                Series::new(&a, RED, "key points"),
                Series::new(&b, BLUE, "random"),
            ],
        )
        .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        for c in [RED, BLUE] {
            assert!(img.pixels().filter(|p| p.0 == c).count() > 50 * 10, "{c:?}");
        }
        std::fs::remove_file(&path).unwrap();
    }
}
