//! A flow field written as a colour PNG, and the colour scale that a ground truth and its
//! predictions share.

use std::path::Path;

use anyhow::{Context, Result};
use ndarray::{ArrayView2, ArrayView3};

use super::flow_color::flow_to_color;
use crate::data::io::write_png_rgb;

/// The largest radius of a `[H, W, 2]` flow over the pixels where `valid` holds, `None` for
/// an all-zero or all-invalid flow.
pub fn valid_radius(flow: &ArrayView3<f32>, valid: &ArrayView2<bool>) -> Option<f32> {
    let r = flow
        .outer_iter()
        .zip(valid.outer_iter())
        .flat_map(|(row, valid)| {
            row.outer_iter()
                .zip(valid)
                .filter(|(_, &ok)| ok)
                .map(|(uv, _)| uv[0].hypot(uv[1]))
                .collect::<Vec<_>>()
        })
        .fold(0.0f32, f32::max);
    (r > 0.0).then_some(r)
}

/// Writes a `[H, W, 2]` flow as a colour PNG (`valid` blacks out unknown pixels; `max_flow`
/// fixes the colour scale, see [`flow_to_color`]).
pub fn write_flow_png(
    path: &Path,
    flow: &ArrayView3<f32>,
    valid: Option<&ArrayView2<bool>>,
    max_flow: Option<f32>,
) -> Result<()> {
    write_png_rgb(path, &flow_to_color(flow, valid, max_flow).view())
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, Array3};

    #[test]
    fn the_radius_counts_valid_pixels_only() {
        let mut flow = Array3::<f32>::zeros((2, 3, 2));
        flow[[0, 1, 0]] = 3.0;
        flow[[0, 1, 1]] = 4.0;
        flow[[1, 2, 0]] = 10.0;
        let mut valid = Array2::from_elem((2, 3), true);
        valid[[1, 2]] = false;
        assert_eq!(valid_radius(&flow.view(), &valid.view()), Some(5.0));
        valid[[0, 1]] = false;
        assert_eq!(valid_radius(&flow.view(), &valid.view()), None);
    }
}
