//! Pictures: flow colour wheel, key-point matches, loss curves, PCA scatter.

pub mod draw;
pub mod flow_color;
pub mod matches;
