//! What every chart shares: the picture size, the title band, the legend row, tick-label
//! formatting, colours, and writing the PNG. The charts themselves (`plot.rs`, `bar.rs`) draw
//! into the area below the legend with plotters' bitmap backend.

use std::path::Path;

use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::font;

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
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        if !plot.title.is_empty() {
            let style = text_style(22.0, INK).pos(Pos::new(HPos::Center, VPos::Center));
            root.draw_text(
                plot.title,
                &style,
                (W as i32 / 2, TITLE_BAND as i32 / 2 + 2),
            )?;
        }
        draw_legend(&root, legend)?;
        let (_, chart_area) = root.split_vertically(TITLE_BAND + LEGEND_BAND);
        body(&chart_area)?;
        root.present()?;
    }
    let img = RgbImage::from_raw(W, H, buf).expect("buffer of W*H*3 bytes");
    img.save(path)?;
    Ok(())
}

/// One centred row: a swatch then the label, for each item.
fn draw_legend(
    root: &DrawingArea<BitMapBackend, Shift>,
    items: &[LegendItem],
) -> Result<(), PlotError> {
    let items: Vec<&LegendItem> = items.iter().filter(|i| !i.label.is_empty()).collect();
    if items.is_empty() {
        return Ok(());
    }
    let style = text_style(15.0, INK).pos(Pos::new(HPos::Left, VPos::Center));
    let (gap, pad) = (22, 6);
    let widths: Vec<i32> = items
        .iter()
        .map(|i| {
            root.estimate_text_size(i.label, &style)
                .map(|(w, _)| w as i32)
        })
        .collect::<Result<_, _>>()?;
    let total: i32 =
        widths.iter().map(|w| SWATCH.0 + pad + w).sum::<i32>() + gap * (items.len() as i32 - 1);
    let mut x = (W as i32 - total).max(0) / 2;
    let y = (TITLE_BAND + LEGEND_BAND / 2) as i32;
    for (item, w) in items.iter().zip(widths) {
        root.draw(&Rectangle::new(
            [(x, y - SWATCH.1 / 2), (x + SWATCH.0, y + SWATCH.1 / 2)],
            rgb(item.color).filled(),
        ))?;
        root.draw_text(item.label, &style, (x + SWATCH.0 + pad, y))?;
        x += SWATCH.0 + pad + w + gap;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
