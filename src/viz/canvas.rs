//! What every chart shares: the picture size, the title band, the legend row, tick-label
//! formatting, colours, and writing the PNG. The charts themselves (`plot.rs`, `bar.rs`) draw
//! into the area below the legend with plotters' bitmap backend.

use std::ops::Range;
use std::path::Path;

use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::font;
use super::text::{text_width, Text};

/// Picture width in pixels.
pub const W: u32 = 800;
/// Picture height in pixels.
pub const H: u32 = 480;
/// Rows `0..TITLE_BAND` hold the title (left white without one).
pub const TITLE_BAND: u32 = 34;
/// Rows `TITLE_BAND..TITLE_BAND + LEGEND_BAND` hold the legend row.
pub const LEGEND_BAND: u32 = 24;
/// Legend swatches are filled rectangles of this size, in the series' colour.
pub const SWATCH: (i32, i32) = (18, 10);

/// The words around a chart.
#[derive(Clone, Copy, Debug, Default)]
pub struct Plot<'a> {
    /// Drawn centred above the chart; empty for none.
    pub title: &'a str,
    /// Under the x axis.
    pub x_label: &'a str,
    /// Beside the y axis, rotated.
    pub y_label: &'a str,
    /// A logarithmic y axis (line and scatter plots; points with `y <= 0` are left out).
    /// Bar charts always use a linear axis from zero.
    pub log_y: bool,
}

/// A chart that could not be drawn or saved.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed while drawing.
    #[error("drawing the chart: {0}")]
    Draw(String),
    /// The PNG could not be written (the cause is shown in the message, so not repeated as a
    /// `source`).
    #[error("writing the PNG: {0}")]
    Image(image::ImageError),
}

impl From<image::ImageError> for PlotError {
    fn from(e: image::ImageError) -> Self {
        PlotError::Image(e)
    }
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

/// One entry of the legend row.
pub struct LegendItem<'a> {
    pub label: &'a str,
    pub color: [u8; 3],
}

/// The legend of `(label, colour)` pairs, in order.
pub fn legend<'a>(items: impl IntoIterator<Item = (&'a str, [u8; 3])>) -> Vec<LegendItem<'a>> {
    items
        .into_iter()
        .map(|(label, color)| LegendItem { label, color })
        .collect()
}

/// The plotters colour of `c`.
pub fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// `c` blended towards white, `keep` of the colour remaining (for the faint raw curve under a
/// smoothed one).
pub fn faint(c: [u8; 3], keep: f64) -> RGBColor {
    let f = |v: u8| (v as f64 * keep + 255.0 * (1.0 - keep)).round() as u8;
    RGBColor(f(c[0]), f(c[1]), f(c[2]))
}

/// Text colour of titles, labels and ticks.
pub const INK: RGBColor = RGBColor(30, 30, 30);
/// [`INK`] as bytes, for [`Text`].
pub const INK_RGB: [u8; 3] = [30, 30, 30];
/// Legend text size (px).
pub const LEGEND_SIZE: f64 = 15.0;

/// The embedded font at `size` px in `color`.
pub fn text_style(size: f64, color: RGBColor) -> TextStyle<'static> {
    (font::family(), size).into_font().color(&color)
}

/// A tick label: at most 4 significant digits, no trailing zeros, scientific for very large or
/// very small magnitudes.
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".into();
    }
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// Draws the title and the legend row on a white `W`x`H` picture, lets `body` draw the chart in
/// the area below them, and saves the PNG at `path`.
pub fn render<F>(path: &Path, plot: &Plot, legend: &[LegendItem], body: F) -> Result<(), PlotError>
where
    F: FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), PlotError>,
{
    render_sized(path, plot, legend, (W, H), body)
}

/// [`render`] on a `width` x `height` picture.
pub fn render_sized<F>(
    path: &Path,
    plot: &Plot,
    legend: &[LegendItem],
    (width, height): (u32, u32),
    body: F,
) -> Result<(), PlotError>
where
    F: FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), PlotError>,
{
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        if !plot.title.is_empty() {
            root.draw(
                &Text::new(
                    plot.title,
                    (width as i32 / 2, TITLE_BAND as i32 / 2 + 2),
                    22.0,
                    INK_RGB,
                )
                .anchored(HPos::Center, VPos::Center),
            )?;
        }
        draw_legend(&root, legend, width)?;
        let (_, chart_area) = root.split_vertically(TITLE_BAND + LEGEND_BAND);
        body(&chart_area)?;
        root.present()?;
    }
    let img = RgbImage::from_raw(width, height, buf).expect("buffer of width*height*3 bytes");
    img.save(path)?;
    Ok(())
}

/// Writes the axis names of a chart whose plotting area spans `pixels` (backend pixels, as
/// `plotting_area().get_pixel_range()`) inside `area`: the x name centred under it at the
/// area's bottom, the y name turned anticlockwise, centred beside it at the area's left edge.
pub fn axis_names(
    area: &DrawingArea<BitMapBackend, Shift>,
    pixels: (Range<i32>, Range<i32>),
    x_label: &str,
    y_label: &str,
) -> Result<(), PlotError> {
    let (ox, oy) = area.get_base_pixel();
    let (_, h) = area.dim_in_pixel();
    let (xs, ys) = pixels;
    if !x_label.is_empty() {
        let at = ((xs.start + xs.end) / 2 - ox, h as i32 - 6);
        area.draw(
            &Text::new(x_label, at, AXIS_NAME_SIZE, INK_RGB).anchored(HPos::Center, VPos::Bottom),
        )?;
    }
    if !y_label.is_empty() {
        let at = (6, (ys.start + ys.end) / 2 - oy);
        area.draw(
            &Text::new(y_label, at, AXIS_NAME_SIZE, INK_RGB)
                .anchored(HPos::Center, VPos::Top)
                .vertical(),
        )?;
    }
    Ok(())
}

/// Axis name size (px).
pub const AXIS_NAME_SIZE: f64 = 16.0;

/// Legend swatch-to-label padding and the gap between entries (px).
const LEGEND_PAD: i32 = 6;
const LEGEND_GAP: i32 = 22;

/// Where the legend row puts each entry on a picture `width` wide: `(label, swatch x, label
/// x)`, the row centred. Empty labels are left out; labels are drawn exactly as given.
pub fn legend_entries<'a>(items: &[LegendItem<'a>], width: u32) -> Vec<(&'a str, i32, i32)> {
    let items: Vec<&LegendItem> = items.iter().filter(|i| !i.label.is_empty()).collect();
    let widths: Vec<i32> = items
        .iter()
        .map(|i| text_width(i.label, LEGEND_SIZE))
        .collect();
    let total: i32 = widths
        .iter()
        .map(|w| SWATCH.0 + LEGEND_PAD + w)
        .sum::<i32>()
        + LEGEND_GAP * (items.len() as i32 - 1).max(0);
    let mut x = (width as i32 - total).max(0) / 2;
    let mut out = Vec::new();
    for (item, w) in items.iter().zip(widths) {
        out.push((item.label, x, x + SWATCH.0 + LEGEND_PAD));
        x += SWATCH.0 + LEGEND_PAD + w + LEGEND_GAP;
    }
    out
}

/// One centred row: a swatch then the label, for each item.
fn draw_legend(
    root: &DrawingArea<BitMapBackend, Shift>,
    items: &[LegendItem],
    width: u32,
) -> Result<(), PlotError> {
    let y = (TITLE_BAND + LEGEND_BAND / 2) as i32;
    let colours = items
        .iter()
        .filter(|i| !i.label.is_empty())
        .map(|i| i.color);
    for ((label, x, tx), color) in legend_entries(items, width).into_iter().zip(colours) {
        root.draw(&Rectangle::new(
            [(x, y - SWATCH.1 / 2), (x + SWATCH.0, y + SWATCH.1 / 2)],
            rgb(color).filled(),
        ))?;
        root.draw(&Text::new(label, (tx, y), LEGEND_SIZE, INK_RGB))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legend_labels_keep_their_spaces_and_do_not_overlap() {
        let labels = [
            "RAFT pre-trained",
            "RAFT L_p",
            "RAFT L_mix",
            "FocusRAFT L_mix",
        ];
        let items = legend(labels.iter().map(|&l| (l, [0, 0, 0])));
        let e = legend_entries(&items, W);
        let drawn: Vec<&str> = e.iter().map(|x| x.0).collect();
        assert_eq!(drawn, labels, "labels drawn as given, spaces kept");
        for (k, w) in e.windows(2).enumerate() {
            let end = w[0].2 + text_width(labels[k], LEGEND_SIZE);
            assert_eq!(
                w[1].1 - end,
                LEGEND_GAP,
                "entry {k} ends {LEGEND_GAP} px before the next"
            );
        }
        // the row is centred
        let last = e.last().unwrap();
        let right = last.2 + text_width(last.0, LEGEND_SIZE);
        assert!((e[0].1 - (W as i32 - right)).abs() <= 1);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(2.5), "2.5");
        assert_eq!(tick_label(1200.0), "1200");
        assert_eq!(tick_label(0.30000000004), "0.3");
        assert_eq!(tick_label(-1e-15), "0");
        assert_eq!(tick_label(250000.0), "2.5e5");
        assert_eq!(tick_label(-3.0), "-3");
    }
}
