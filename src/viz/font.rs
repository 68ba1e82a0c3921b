//! The one font every chart uses: a subset of DejaVu Sans compiled into the binary
//! (`assets/fonts/`, Bitstream Vera licence), so pictures come out the same on a machine with no
//! fonts installed. No system font is ever looked up.

use std::sync::Once;

use plotters::style::FontStyle;

/// The TTF bytes (printable ASCII, Latin-1, Greek and a few signs; see `assets/fonts/README.md`).
pub const DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");

/// The family name the font is registered under with plotters.
const FAMILY: &str = "focusflow-sans";

/// Registers the embedded font with plotters (once per process) and returns its family name,
/// for `(family(), size).into_font()`.
pub fn family() -> &'static str {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // the bytes are a valid TTF checked in; a failure here is a build defect
        if plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).is_err() {
            panic!("the embedded DejaVu Sans subset does not parse");
        }
    });
    FAMILY
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_font_registers_and_measures_text() {
        use plotters::style::IntoFont;
        let font = (family(), 20.0).into_font();
        let (w, h) = font.box_size("Loss ±").unwrap();
        assert!(w > 30 && h > 10, "text box {w}x{h}");
    }
}
