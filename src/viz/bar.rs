//! Grouped bar charts with error bars, for the study's tables: one group per row of a table
//! (e.g. a loss type), one bar per series in each group (e.g. RAFT, FocusRAFT), the bar's height
//! the mean over seeds and its error bar the spread (mean ± spread).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::canvas::{axis_names, legend, render, rgb, text_style, tick_label, INK, INK_RGB, W};
pub use super::canvas::{Plot, PlotError};
use super::text::{wrap_words, Text};

/// Size and line height of the category names (px).
const CATEGORY_SIZE: f64 = 14.0;
const CATEGORY_LINE: i32 = 17;

/// One bar: its height and the half-length of its error bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Height; NaN (a missing cell) leaves the bar out.
    pub mean: f64,
    /// The error bar spans `mean - spread ..= mean + spread`; zero (one seed) or non-finite draws
    /// none.
    pub spread: f64,
}

impl Bar {
    /// A missing value: no bar is drawn.
    pub const MISSING: Bar = Bar {
        mean: f64::NAN,
        spread: 0.0,
    };
}

/// The bars of one category, in the order of the series.
#[derive(Clone, Copy, Debug)]
pub struct BarGroup<'a> {
    /// Written under the group on the x axis.
    pub category: &'a str,
    /// `bars[j]` belongs to `series[j]`; missing trailing entries are missing values.
    pub bars: &'a [Bar],
}

/// One series of bars: its legend label and colour.
#[derive(Clone, Copy, Debug)]
pub struct BarSeries<'a> {
    pub label: &'a str,
    pub color: [u8; 3],
}

/// Fraction of a group's width taken by its bars (the rest separates the groups).
const GROUP_FILL: f64 = 0.8;
const WHISKER: RGBColor = RGBColor(40, 40, 40);

/// The x range `[left, right]` of bar `j` of `k` in group `i` (group `i` spans `i..i + 1`).
fn bar_span(i: usize, j: usize, k: usize) -> (f64, f64) {
    let w = GROUP_FILL / k as f64;
    let left = i as f64 + (1.0 - GROUP_FILL) / 2.0 + j as f64 * w;
    (left + 0.06 * w, left + 0.94 * w)
}

/// Draws grouped bars with error bars and saves a PNG. The y axis is linear and includes zero
/// (`plot.log_y` is not used); the x axis names each group's category.
pub fn bar_chart(
    path: &Path,
    plot: &Plot,
    series: &[BarSeries],
    groups: &[BarGroup],
) -> Result<(), PlotError> {
    let k = series.len().max(1);
    let cells = || {
        groups.iter().enumerate().flat_map(move |(i, g)| {
            g.bars
                .iter()
                .take(k)
                .enumerate()
                .filter(|(_, b)| b.mean.is_finite())
                .map(move |(j, b)| (i, j, *b))
        })
    };
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (_, _, b) in cells() {
        let s = if b.spread.is_finite() {
            b.spread.abs()
        } else {
            0.0
        };
        (lo, hi) = (lo.min(b.mean - s), hi.max(b.mean + s));
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let pad = (hi - lo) * 0.08;
    let yr = if lo < 0.0 { lo - pad } else { 0.0 }..if hi > 0.0 { hi + pad } else { 0.0 };
    let legend = legend(series.iter().map(|s| (s.label, s.color)));
    let n = groups.len().max(1) as f64;
    // category names wrap to their group's width (the plotting area is the canvas less the
    // margins and the y label area below), and the label area grows by a line per extra line
    let group_px = ((W as f64 - 8.0 - 24.0 - 70.0) / n * 0.95) as i32;
    let names: Vec<Vec<String>> = groups
        .iter()
        .map(|g| wrap_words(g.category, CATEGORY_SIZE, group_px))
        .collect();
    let rows = names.iter().map(Vec::len).max().unwrap_or(1).max(1) as i32;
    render(path, plot, &legend, |area| {
        let mut chart = ChartBuilder::on(area)
            .margin_left(8)
            .margin_right(24)
            .margin_top(6)
            .margin_bottom(6)
            .x_label_area_size(56 + CATEGORY_LINE * (rows - 1))
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n, yr.clone())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .label_style(text_style(13.0, INK))
            .y_label_formatter(&|v| tick_label(*v))
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(TRANSPARENT)
            .axis_style(RGBColor(90, 90, 90))
            .draw()?;
        for (i, j, b) in cells() {
            let (l, r) = bar_span(i, j, k);
            let color = series.get(j).map_or([120, 120, 120], |s| s.color);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(l, 0.0), (r, b.mean)],
                rgb(color).filled(),
            )))?;
            if b.spread.is_finite() && b.spread > 0.0 {
                let (c, cap) = ((l + r) / 2.0, (r - l) / 4.0);
                let (y0, y1) = (b.mean - b.spread, b.mean + b.spread);
                let style = WHISKER.stroke_width(2);
                chart.draw_series([
                    PathElement::new(vec![(c, y0), (c, y1)], style),
                    PathElement::new(vec![(c - cap, y0), (c + cap, y0)], style),
                    PathElement::new(vec![(c - cap, y1), (c + cap, y1)], style),
                ])?;
            }
        }
        // category names under the axis, centred on their group, one line under another
        let (ox, oy) = area.get_base_pixel();
        for (i, lines) in names.iter().enumerate() {
            let (x, bottom) = chart.backend_coord(&(i as f64 + 0.5, yr.start));
            for (l, line) in lines.iter().enumerate() {
                let at = (x - ox, bottom - oy + 6 + CATEGORY_LINE * l as i32);
                let text = Text::new(line, at, CATEGORY_SIZE, INK_RGB);
                area.draw(&text.anchored(HPos::Center, VPos::Top))?;
            }
        }
        let pixels = chart.plotting_area().get_pixel_range();
        axis_names(area, pixels, plot.x_label, plot.y_label)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::canvas::{H, LEGEND_BAND, TITLE_BAND, W};
    use super::*;

    const RAFT: [u8; 3] = [40, 90, 200];
    const FOCUS: [u8; 3] = [220, 60, 40];

    /// Runs of adjacent pixel columns below the legend holding colour `c`, each with its tallest
    /// column's count of `c` pixels: one entry per bar, left to right.
    fn bars_of(img: &image::RgbImage, c: [u8; 3]) -> Vec<u32> {
        let col = |x: u32| {
            (TITLE_BAND + LEGEND_BAND..H)
                .filter(|&y| img.get_pixel(x, y).0 == c)
                .count() as u32
        };
        let mut out = Vec::new();
        let mut run = 0;
        for x in 0..W {
            let n = col(x);
            if n > 0 {
                run = run.max(n);
            } else if run > 0 {
                out.push(run);
                run = 0;
            }
        }
        out
    }

    #[test]
    fn bar_heights_are_proportional_and_nan_bars_are_skipped() {
        let rows = [
            [
                Bar {
                    mean: 1.0,
                    spread: 0.1,
                },
                Bar {
                    mean: 2.0,
                    spread: 0.0,
                },
            ],
            [
                Bar {
                    mean: 3.0,
                    spread: 0.3,
                },
                Bar::MISSING,
            ],
            [
                Bar {
                    mean: 1.5,
                    spread: 0.2,
                },
                Bar {
                    mean: 4.0,
                    spread: 0.5,
                },
            ],
        ];
        let names = ["L_p", "L_cpcl", "L_mix"];
        let groups: Vec<BarGroup> = rows
            .iter()
            .zip(names)
            .map(|(r, c)| BarGroup {
                category: c,
                bars: r,
            })
            .collect();
        let series = [
            BarSeries {
                label: "RAFT",
                color: RAFT,
            },
            BarSeries {
                label: "FocusRAFT",
                color: FOCUS,
            },
        ];
        let plot = Plot {
            title: "EPE by loss",
            x_label: "loss",
            y_label: "EPE (mean ± std)",
            log_y: false,
        };
        let path = std::env::temp_dir().join(format!("ff-bar-{}.png", std::process::id()));
        bar_chart(&path, &plot, &series, &groups).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        let raft = bars_of(&img, RAFT);
        let focus = bars_of(&img, FOCUS);
        assert_eq!(raft.len(), 3, "RAFT bars {raft:?}");
        assert_eq!(
            focus.len(),
            2,
            "FocusRAFT bars {focus:?} (the NaN one left out)"
        );
        let per_unit = raft[0] as f64;
        for (h, v) in raft.iter().chain(&focus).zip([1.0, 3.0, 1.5, 2.0, 4.0]) {
            assert!(
                (*h as f64 - v * per_unit).abs() <= 2.0,
                "bar of {v}: {h} px, unit {per_unit} px"
            );
        }
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn long_category_names_wrap_within_their_group() {
        let path = std::env::temp_dir().join(format!("ff-bar-wrap-{}.png", std::process::id()));
        let series = [BarSeries {
            label: "a",
            color: RAFT,
        }];
        let bars = [Bar {
            mean: 2.0,
            spread: 0.0,
        }];
        let names = [
            "RAFT",
            "FocusRAFT, official (Kaiming fusion)",
            "FocusRAFT, fusion started at zero",
            "FocusRAFT, zero fusion, peak rate 4e-4",
            "FocusRAFT, zero fusion, warm-up 30%",
        ];
        let groups: Vec<BarGroup> = names
            .iter()
            .map(|&category| BarGroup {
                category,
                bars: &bars,
            })
            .collect();
        bar_chart(&path, &Plot::default(), &series, &groups).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        std::fs::remove_file(&path).unwrap();
        // the bars' columns and the axis (the bars' bottom row)
        let plot = TITLE_BAND + LEGEND_BAND..H; // below the legend's swatch
        let cols: Vec<u32> = (0..W)
            .filter(|&x| plot.clone().any(|y| img.get_pixel(x, y).0 == RAFT))
            .collect();
        let bottom = plot
            .filter(|&y| cols.iter().any(|&x| img.get_pixel(x, y).0 == RAFT))
            .max()
            .unwrap();
        let ink = |x: u32, y: u32| img.get_pixel(x, y).0.iter().all(|&v| v < 110);
        let band = bottom + 4..H;
        // the column halfway between two neighbouring bars is the groups' border: no name crosses
        let edges: Vec<(u32, u32)> = cols
            .windows(2)
            .filter(|w| w[1] > w[0] + 1)
            .map(|w| (w[0], w[1]))
            .collect();
        assert_eq!(edges.len(), names.len() - 1, "{edges:?}");
        for (right, left) in edges {
            let border = (right + left) / 2;
            assert!(
                !band.clone().any(|y| ink(border, y)),
                "a category name crosses x = {border}"
            );
        }
        // the long names took more than one line: ink spans more than one line's height
        let (l, r) = (cols[cols.len() / 2] - 40, cols[cols.len() / 2] + 40);
        let rows: Vec<u32> = band.filter(|&y| (l..r).any(|x| ink(x, y))).collect();
        assert!(
            rows.last().unwrap() - rows[0] > CATEGORY_LINE as u32,
            "{rows:?}"
        );
    }

    #[test]
    fn empty_and_negative_charts_draw() {
        let path = std::env::temp_dir().join(format!("ff-bar-neg-{}.png", std::process::id()));
        let series = [BarSeries {
            label: "a",
            color: RAFT,
        }];
        bar_chart(&path, &Plot::default(), &series, &[]).unwrap();
        let bars = [Bar {
            mean: -2.0,
            spread: f64::NAN,
        }];
        let groups = [BarGroup {
            category: "neg",
            bars: &bars,
        }];
        bar_chart(&path, &Plot::default(), &series, &groups).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(bars_of(&img, RAFT).len(), 1);
        std::fs::remove_file(&path).unwrap();
    }
}
