//! Line plots (loss curves, optionally smoothed over the faint raw line) and scatter plots (the
//! PCA of key-point vs random-point features), with title, axis labels, tick labels and a legend.
//! Text comes from the embedded font (`font.rs`); the shared frame is in `canvas.rs`.

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::canvas::{
    axis_names, faint, legend, render_sized, rgb, text_style, tick_label, H, INK, INK_RGB, W,
};
pub use super::canvas::{Plot, PlotError};
use super::smooth::smooth_points;
use super::text::Text;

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
    xy_plot(path, plot, series, Kind::Lines, None)
}

/// Draws the series as dots and saves a PNG.
pub fn scatter_plot(path: &Path, plot: &Plot, series: &[Series]) -> Result<(), PlotError> {
    xy_plot(path, plot, series, Kind::Dots, None)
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

/// A second panel beside the full chart, zoomed on `x` (e.g. the fine-tuning steps at the right
/// end of a training curve, where short runs would hide under each other).
#[derive(Clone, Debug)]
pub struct Zoom<'a> {
    /// The zoomed x range; the y range fits the points inside it.
    pub x: Range<f64>,
    /// The panel's caption.
    pub title: &'a str,
    /// The panel's x axis name.
    pub x_label: &'a str,
}

/// [`line_plot`] with a zoomed second panel on the right (the picture is wider, [`ZOOM_W`]);
/// the full panel shades the zoomed span.
pub fn line_plot_with_zoom(
    path: &Path,
    plot: &Plot,
    series: &[Series],
    zoom: &Zoom,
) -> Result<(), PlotError> {
    xy_plot(path, plot, series, Kind::Lines, Some(zoom))
}

/// Width of a picture with a zoom panel.
pub const ZOOM_W: u32 = 1200;
/// Share of that width the full panel takes.
const FULL_SHARE: f64 = 0.6;

/// What each series draws, on one axis convention: raw points and, if smoothed, the smoothed
/// line (both `(x, y)` before the log transform).
struct Lines {
    raw: Vec<(f64, f64)>,
    smooth: Option<Vec<(f64, f64)>>,
    color: [u8; 3],
}

/// The x and y range (y after the log transform) of the points of `lines` with x in `within`.
fn ranges(
    lines: &[Lines],
    within: Option<&Range<f64>>,
    log: bool,
    x_pad: f64,
) -> (Range<f64>, Range<f64>) {
    let ty = |y: f64| if log { y.log10() } else { y };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for l in lines {
        // the range follows the drawn line: the smoothed one when there is one
        let pts = l.smooth.as_ref().unwrap_or(&l.raw);
        for &(x, y) in pts {
            if within.is_some_and(|r| !(r.start..=r.end).contains(&x)) {
                continue;
            }
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(ty(y)), y1.max(ty(y)));
        }
    }
    let xr = match within {
        Some(r) => r.clone(),
        None => padded(x0, x1, x_pad),
    };
    (xr, padded(y0, y1, 0.05))
}

fn xy_plot(
    path: &Path,
    plot: &Plot,
    series: &[Series],
    kind: Kind,
    zoom: Option<&Zoom>,
) -> Result<(), PlotError> {
    let log = plot.log_y;
    let lines: Vec<Lines> = series
        .iter()
        .map(|s| {
            let raw = usable(s, log);
            let smooth = match (kind, s.smooth.filter(|&w| w > 1)) {
                (Kind::Lines, Some(w)) => Some(smooth_points(&raw, w)),
                _ => None,
            };
            Lines {
                raw,
                smooth,
                color: s.color,
            }
        })
        .collect();
    let x_pad = if kind == Kind::Dots { 0.05 } else { 0.0 };
    // the full panel's y range: every raw point (the faint line shows them all)
    let full = {
        let all: Vec<Lines> = lines
            .iter()
            .map(|l| Lines {
                raw: l.raw.clone(),
                smooth: None,
                color: l.color,
            })
            .collect();
        ranges(&all, None, log, x_pad)
    };
    let legend = legend(series.iter().map(|s| (s.label, s.color)));
    let size = if zoom.is_some() { (ZOOM_W, H) } else { (W, H) };
    render_sized(path, plot, &legend, size, |area| {
        let Some(z) = zoom else {
            return panel(area, plot, &lines, kind, full, None, "", false);
        };
        let (left, right) = area.split_horizontally((size.0 as f64 * FULL_SHARE) as u32);
        panel(&left, plot, &lines, kind, full, Some(&z.x), "", false)?;
        // the zoomed panel draws and fits the smoothed lines only (the raw steps' spread would
        // squeeze them together again), on a linear axis: its span is a fraction of a decade
        let (_, yr) = ranges(&lines, Some(&z.x), false, 0.0);
        let zplot = Plot {
            x_label: z.x_label,
            log_y: false,
            ..*plot
        };
        let panel_range = (z.x.clone(), yr);
        panel(
            &right,
            &zplot,
            &lines,
            kind,
            panel_range,
            None,
            z.title,
            true,
        )
    })
}

/// One chart of `lines` in `area` on ranges `(xr, yr)` (y log-transformed if `plot.log_y`):
/// mesh, ticks, axis names, the lines; `shade` marks an x span with a light band, `caption`
/// goes above the chart. `zoomed`: only points inside `xr` are drawn, the smoothed line
/// without its raw one, held inside `yr`.
#[allow(clippy::too_many_arguments)]
fn panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    plot: &Plot,
    lines: &[Lines],
    kind: Kind,
    (xr, yr): (Range<f64>, Range<f64>),
    shade: Option<&Range<f64>>,
    caption: &str,
    zoomed: bool,
) -> Result<(), PlotError> {
    let log = plot.log_y;
    let ty = |y: f64| if log { y.log10() } else { y };
    let mut builder = ChartBuilder::on(area);
    builder
        .margin_left(8)
        .margin_right(24)
        .margin_top(if caption.is_empty() { 6 } else { 24 })
        .margin_bottom(6)
        .x_label_area_size(46)
        .y_label_area_size(70);
    let mut chart = builder.build_cartesian_2d(xr.clone(), yr.clone())?;
    let mut mesh = chart.configure_mesh();
    mesh.label_style(text_style(13.0, INK))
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
    let (ox, oy) = area.get_base_pixel();
    if let Some(s) = shade {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(s.start, yr.start), (s.end, yr.end)],
            SHADE.filled(),
        )))?;
    }
    if log {
        for t in log_ticks(yr.start, yr.end) {
            let ly = t.log10();
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(xr.start, ly), (xr.end, ly)],
                GRID,
            )))?;
            let (px, py) = chart.backend_coord(&(xr.start, ly));
            let (px, py) = (px - ox, py - oy);
            area.draw(&PathElement::new(vec![(px - 5, py), (px, py)], AXIS))?;
            let label = Text::new(&tick_label(t), (px - 8, py), 13.0, INK_RGB);
            area.draw(&label.anchored(HPos::Right, VPos::Center))?;
        }
    }
    let inside = |p: &[(f64, f64)]| -> Vec<(f64, f64)> {
        p.iter()
            .filter(|q| !zoomed || (q.0 >= xr.start && q.0 <= xr.end))
            .map(|&(x, y)| (x, ty(y).clamp(yr.start, yr.end)))
            .collect()
    };
    for l in lines {
        let color = rgb(l.color);
        match kind {
            Kind::Dots => {
                chart.draw_series(
                    inside(&l.raw)
                        .into_iter()
                        .map(|q| Circle::new(q, 3, color.filled())),
                )?;
            }
            Kind::Lines => match &l.smooth {
                Some(smooth) => {
                    if !zoomed {
                        let raw = faint(l.color, 0.35).stroke_width(1);
                        chart.draw_series(LineSeries::new(inside(&l.raw), raw))?;
                    }
                    chart.draw_series(LineSeries::new(inside(smooth), color.stroke_width(2)))?;
                }
                None => {
                    chart.draw_series(LineSeries::new(inside(&l.raw), color.stroke_width(2)))?;
                }
            },
        }
    }
    let pixels = chart.plotting_area().get_pixel_range();
    if !caption.is_empty() {
        let at = ((pixels.0.start + pixels.0.end) / 2 - ox, 4);
        area.draw(&Text::new(caption, at, 15.0, INK_RGB).anchored(HPos::Center, VPos::Top))?;
    }
    axis_names(area, pixels, plot.x_label, plot.y_label)
}

const GRID: RGBColor = RGBColor(225, 225, 225);
/// The band marking a zoomed span on the full panel.
const SHADE: RGBColor = RGBColor(242, 242, 236);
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
#[path = "plot_tests.rs"]
mod tests;
