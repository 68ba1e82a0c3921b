//! Pictures: flow colour wheel, key-point matches, loss curves, PCA scatter.
pub mod flow_color;
