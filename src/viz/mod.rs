//! Pictures: flow colour wheel and flow PNGs, key-point matches and errors, loss curves, PCA scatter, bar charts.

pub mod bar;
mod canvas;
pub mod draw;
pub mod flow_color;
pub mod flow_png;
pub mod font;
pub mod keypoint_errors;
pub mod matches;
pub mod plot;
pub mod smooth;
pub mod text;
