//! Words on the charts, laid out glyph by glyph with the embedded font ([`super::font`]).
//!
//! plotters 0.3.7 draws `ab_glyph` text with each glyph's ink at the pen position, dropping
//! the glyph's left side bearing (`px_bounds().min.x`): letters with a wide bearing move left,
//! ones with a negative bearing move right, by up to two pixels at chart sizes. A space is
//! about 4 px there, so "RAFT pre-trained" read "RAF Tpre-trained" (the gap before `T` as wide
//! as the space after it). [`Text`] places every glyph at the pen position plus its bearing, as
//! a text layout should; the charts use it for titles, legends, axis names and category names.
//! Tick numbers stay plotters' (digits share one bearing, so they space evenly).

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, GlyphId, PxScale, ScaleFont};
use plotters::element::{Drawable, PointCollection};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters_backend::{BackendColor, BackendCoord, DrawingErrorKind};

use super::font::DEJAVU_SANS;

/// The embedded font, parsed once.
fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        // the bytes are a valid TTF checked in; a failure here is a build defect
        FontRef::try_from_slice(DEJAVU_SANS).expect("the embedded DejaVu Sans subset parses")
    })
}

/// One line of text at a point, anchored there by `anchor`, optionally turned a quarter
/// anticlockwise (a y-axis name, read bottom to top).
#[derive(Clone)]
pub struct Text {
    text: String,
    pos: (i32, i32),
    /// Pixel size, as plotters' font size (the font's ascent-to-descent height).
    size: f32,
    color: [u8; 3],
    anchor: (HPos, VPos),
    vertical: bool,
}

impl Text {
    /// `text` at `pos`, `size` px, in `color`, left-aligned and vertically centred.
    pub fn new(text: &str, pos: (i32, i32), size: f64, color: [u8; 3]) -> Self {
        Text {
            text: text.to_string(),
            pos,
            size: size as f32,
            color,
            anchor: (HPos::Left, VPos::Center),
            vertical: false,
        }
    }

    /// The same text anchored at `h`, `v` of its box.
    pub fn anchored(self, h: HPos, v: VPos) -> Self {
        Text {
            anchor: (h, v),
            ..self
        }
    }

    /// The same text turned a quarter anticlockwise.
    pub fn vertical(self) -> Self {
        Text {
            vertical: true,
            ..self
        }
    }
}

/// Where each glyph's ink goes: `(glyph, pen x)` in order, and the line's advance width and
/// height in pixels.
pub struct Layout {
    pub glyphs: Vec<(GlyphId, f32)>,
    pub width: f32,
    pub height: f32,
}

/// The glyphs of `text` at `size` px: pen positions advance by each glyph's advance plus the
/// font's kerning (the subset has no `kern` table, so none).
pub fn layout(text: &str, size: f32) -> Layout {
    let f = font().as_scaled(PxScale::from(size));
    let (mut x, mut prev) = (0.0f32, None);
    let mut glyphs = Vec::new();
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            x += f.kern(p, id);
        }
        glyphs.push((id, x));
        x += f.h_advance(id);
        prev = Some(id);
    }
    Layout {
        glyphs,
        width: x,
        height: f.ascent() - f.descent(),
    }
}

/// The advance width of `text` at `size` px.
pub fn text_width(text: &str, size: f64) -> i32 {
    layout(text, size as f32).width.ceil() as i32
}

/// `text` broken at spaces into lines no wider than `max_width` px at `size` (a single word
/// wider than that keeps a line of its own): category names under narrow bar groups.
pub fn wrap_words(text: &str, size: f64, max_width: i32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(line) if text_width(&format!("{line} {word}"), size) <= max_width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// Each ink pixel of `text` laid out with its box's top-left at (0, 0): `(x, y, coverage)`.
pub fn coverage(text: &str, size: f32) -> (Vec<(i32, i32, f32)>, Layout) {
    let lay = layout(text, size);
    let f = font().as_scaled(PxScale::from(size));
    let ascent = f.ascent();
    let mut out = Vec::new();
    for &(id, x) in &lay.glyphs {
        let glyph = id.with_scale_and_position(PxScale::from(size), point(x, ascent));
        if let Some(g) = font().outline_glyph(glyph) {
            // the bounds carry the bearing: this is what plotters leaves out
            let b = g.px_bounds();
            g.draw(|gx, gy, c| {
                if c > 0.0 {
                    out.push((b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32, c));
                }
            });
        }
    }
    (out, lay)
}

impl<'a> PointCollection<'a, (i32, i32)> for &'a Text {
    type Point = &'a (i32, i32);
    type IntoIter = std::iter::Once<&'a (i32, i32)>;
    fn point_iter(self) -> Self::IntoIter {
        std::iter::once(&self.pos)
    }
}

impl<DB: DrawingBackend> Drawable<DB> for Text {
    fn draw<I: Iterator<Item = BackendCoord>>(
        &self,
        mut points: I,
        backend: &mut DB,
        _: (u32, u32),
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        let Some((px, py)) = points.next() else {
            return Ok(());
        };
        let (ink, lay) = coverage(&self.text, self.size);
        let dx = match self.anchor.0 {
            HPos::Left => 0.0,
            HPos::Center => -lay.width / 2.0,
            HPos::Right => -lay.width,
        };
        let dy = match self.anchor.1 {
            VPos::Top => 0.0,
            VPos::Center => -lay.height / 2.0,
            VPos::Bottom => -lay.height,
        };
        let (dx, dy) = (dx.round() as i32, dy.round() as i32);
        let [r, g, b] = self.color;
        for (x, y, c) in ink {
            let (lx, ly) = (x + dx, y + dy);
            // anticlockwise: the text's x runs up the picture, its y to the right
            let at = if self.vertical {
                (px + ly, py - lx)
            } else {
                (px + lx, py + ly)
            };
            let color = BackendColor {
                alpha: c.min(1.0) as f64,
                rgb: (r, g, b),
            };
            backend.draw_pixel(at, color)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Which columns of `text` rendered at 15 px hold ink.
    fn ink_columns(text: &str) -> Vec<bool> {
        let (ink, lay) = coverage(text, 15.0);
        let mut cols = vec![false; lay.width.ceil() as usize + 4];
        for (x, _, c) in ink {
            if c > 0.4 {
                cols[x.max(0) as usize] = true;
            }
        }
        cols
    }

    /// The blank runs between the first and last ink column: `(start, length)`.
    fn gaps(cols: &[bool]) -> Vec<(usize, usize)> {
        let first = cols.iter().position(|&c| c).unwrap();
        let last = cols.iter().rposition(|&c| c).unwrap();
        let mut out = Vec::new();
        let mut x = first;
        while x <= last {
            if !cols[x] {
                let s = x;
                while !cols[x] {
                    x += 1;
                }
                out.push((s, x - s));
            }
            x += 1;
        }
        out
    }

    #[test]
    fn the_space_is_the_widest_gap_and_letters_keep_their_bearings() {
        for label in ["RAFT pre-trained", "RAFT L_p", "FocusRAFT L_mix"] {
            let g = gaps(&ink_columns(label));
            let widest = g.iter().max_by_key(|g| g.1).unwrap();
            let space_x = layout(label, 15.0).glyphs[label.find(' ').unwrap()].1 as usize;
            assert!(
                widest.1 >= 4 && (widest.0 as i32 - space_x as i32).abs() <= 2,
                "{label}: gaps {g:?}, the space's pen at {space_x}"
            );
            // every other gap (inside a word) is at least 2 px narrower; the one plotters
            // drew before `T` is gone
            let others = g
                .iter()
                .filter(|x| x.0 != widest.0)
                .map(|x| x.1)
                .max()
                .unwrap();
            assert!(widest.1 >= others + 2, "{label}: gaps {g:?}");
            let t = label.find('T').unwrap();
            let t_pen = layout(label, 15.0).glyphs[t].1 as usize;
            assert!(
                g.iter()
                    .all(|x| x.0 + x.1 + 1 < t_pen || x.0 > t_pen + 1 || x.1 <= 1),
                "{label}: a gap before T, {g:?}, T's pen at {t_pen}"
            );
        }
    }

    #[test]
    fn width_is_the_sum_of_advances() {
        let one = layout("RAFT", 15.0).width;
        let space = layout(" ", 15.0).width;
        let two = layout("RAFT RAFT", 15.0).width;
        assert!((two - (2.0 * one + space)).abs() < 1e-3);
        assert!(space > 3.5 && space < 5.5, "{space}");
        assert_eq!(text_width("", 15.0), 0);
    }

    #[test]
    fn wrapping_keeps_the_words_and_the_width() {
        let text = "FocusRAFT, zero fusion, peak rate 4e-4";
        let lines = wrap_words(text, 14.0, 130);
        assert!(lines.len() >= 2, "{lines:?}");
        assert_eq!(lines.join(" "), text);
        for l in &lines {
            assert!(text_width(l, 14.0) <= 130, "{l:?}");
        }
        // wide enough: one line; a word wider than the limit stands alone
        assert_eq!(wrap_words(text, 14.0, 1000), [text]);
        assert_eq!(
            wrap_words("a FocusRAFT b", 14.0, 20),
            ["a", "FocusRAFT", "b"]
        );
        assert!(wrap_words("  ", 14.0, 50).is_empty());
    }

    #[test]
    fn text_draws_where_anchored_and_turns() {
        let (w, h) = (120u32, 120u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let t =
                Text::new("Loss", (60, 30), 16.0, [0, 0, 0]).anchored(HPos::Center, VPos::Center);
            root.draw(&t).unwrap();
            let v = Text::new("EPE", (20, 90), 16.0, [0, 0, 0])
                .anchored(HPos::Center, VPos::Center)
                .vertical();
            root.draw(&v).unwrap();
            root.present().unwrap();
        }
        let dark = |x: u32, y: u32| buf[((y * w + x) * 3) as usize] < 128;
        let bbox = |xs: std::ops::Range<u32>, ys: std::ops::Range<u32>| {
            let pts: Vec<(u32, u32)> = ys
                .flat_map(|y| xs.clone().map(move |x| (x, y)))
                .filter(|&(x, y)| dark(x, y))
                .collect();
            let x0 = pts.iter().map(|p| p.0).min().unwrap();
            let x1 = pts.iter().map(|p| p.0).max().unwrap();
            let y0 = pts.iter().map(|p| p.1).min().unwrap();
            let y1 = pts.iter().map(|p| p.1).max().unwrap();
            (x0, x1, y0, y1)
        };
        // horizontal, centred on (60, 30): wider than tall, centre within 3 px
        let (x0, x1, y0, y1) = bbox(30..90, 10..50);
        assert!(x1 - x0 > y1 - y0);
        assert!(((x0 + x1) as i32 / 2 - 60).abs() <= 3 && ((y0 + y1) as i32 / 2 - 30).abs() <= 4);
        // vertical, centred on (20, 90): taller than wide
        let (x0, x1, y0, y1) = bbox(0..45, 60..120);
        assert!(y1 - y0 > x1 - x0, "{x0} {x1} {y0} {y1}");
        assert!(((y0 + y1) as i32 / 2 - 90).abs() <= 3);
    }
}
