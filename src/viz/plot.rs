//! Minimal charts as PNG: line plots (loss curves) and scatter plots (the PCA of key-point vs
//! random-point features). Axes carry numeric tick labels drawn with a built-in 3x5 digit
//! font; series names go in the caption of the report that shows the picture.

use std::path::Path;

use image::{Rgb, RgbImage};

/// One data series.
pub struct Series<'a> {
    /// Points `(x, y)`.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: [u8; 3],
}

const W: u32 = 640;
const H: u32 = 400;
const MARGIN: u32 = 48;

/// Draws the series as connected lines and saves a PNG.
pub fn line_plot(path: &Path, series: &[Series]) -> image::ImageResult<()> {
    plot(path, series, true)
}

/// Draws the series as dots and saves a PNG.
pub fn scatter_plot(path: &Path, series: &[Series]) -> image::ImageResult<()> {
    plot(path, series, false)
}

fn plot(path: &Path, series: &[Series], lines: bool) -> image::ImageResult<()> {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let all = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y1 = y0 + 1.0;
    }
    let (pw, ph) = ((W - 2 * MARGIN) as f64, (H - 2 * MARGIN) as f64);
    let to_px = |x: f64, y: f64| {
        (
            MARGIN as f64 + (x - x0) / (x1 - x0) * pw,
            (H - MARGIN) as f64 - (y - y0) / (y1 - y0) * ph,
        )
    };
    let axis = [90, 90, 90];
    let (l, b) = (MARGIN as f64, (H - MARGIN) as f64);
    line(&mut img, (l, b), (l + pw, b), axis);
    line(&mut img, (l, b), (l, b - ph), axis);
    for i in 0..=4 {
        let t = i as f64 / 4.0;
        let (xv, yv) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        let (px, _) = to_px(xv, y0);
        let (_, py) = to_px(x0, yv);
        line(&mut img, (px, b), (px, b + 4.0), axis);
        line(&mut img, (l - 4.0, py), (l, py), axis);
        text(&mut img, &tick(xv), px as i64 - 8, b as i64 + 8, axis);
        text(&mut img, &tick(yv), 2, py as i64 - 2, axis);
    }
    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| to_px(x, y))
            .collect();
        if lines {
            for w in pts.windows(2) {
                line(&mut img, w[0], w[1], s.color);
            }
        } else {
            for &(x, y) in &pts {
                for dy in -2..=2 {
                    for dx in -2..=2 {
                        put(&mut img, x as i64 + dx, y as i64 + dy, s.color);
                    }
                }
            }
        }
    }
    img.save(path)
}

/// A short tick label: 3 significant digits.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1000.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

/// A straight line by uniform stepping along its longer axis.
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as i64;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        put(
            img,
            (a.0 + t * (b.0 - a.0)).round() as i64,
            (a.1 + t * (b.1 - a.1)).round() as i64,
            c,
        );
    }
}

/// 3x5 glyphs for digits, '.', '-' (rows top to bottom, 3 bits each).
fn glyph(ch: char) -> [u8; 5] {
    match ch {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        _ => [0; 5],
    }
}

/// Draws `s` at 2x scale with its top-left corner at `(x, y)`.
fn text(img: &mut RgbImage, s: &str, x: i64, y: i64, c: [u8; 3]) {
    for (k, ch) in s.chars().enumerate() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        put(
                            img,
                            x + k as i64 * 8 + col * 2 + dx,
                            y + row as i64 * 2 + dy,
                            c,
                        );
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_series_in_their_colours() {
        let path = std::env::temp_dir().join(format!("ff-plot-{}.png", std::process::id()));
        let pts = [(0.0, 1.0), (1.0, 0.5), (2.0, 0.25)];
        line_plot(
            &path,
            &[Series {
                points: &pts,
                color: [200, 0, 0],
            }],
        )
        .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let red = img.pixels().filter(|p| p.0 == [200, 0, 0]).count();
        assert!(red > 100, "the line has {red} pixels");
        // the first point is the top-left corner of the plot area
        assert_eq!(img.get_pixel(MARGIN, MARGIN).0, [200, 0, 0]);
        std::fs::remove_file(&path).unwrap();
    }
}
