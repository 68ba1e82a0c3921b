//! Pictures of evaluated pairs, drawn with `crate::viz`: flow colours (prediction and ground
//! truth on one colour scale), the paper's key-point match picture (frame 1's key points,
//! their predicted matches in green and their true matches in blue) and the key-point error
//! picture (frame 1, each key point's error a coloured dot). Which files, named how.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use ndarray::ArrayView3;

use super::evaluate::PairOutput;
use crate::data::datasets::Sample;
use crate::viz::flow_png::{valid_radius, write_flow_png};
use crate::viz::keypoint_errors::{write_keypoint_errors_png, ErrorPicture};
use crate::viz::matches::{mask_points, matches_from_flow, write_matches_png, Match};

/// The largest ground-truth flow radius over valid pixels (a shared colour scale), `None` for
/// an all-zero or all-invalid flow.
pub fn gt_radius(sample: &Sample) -> Option<f32> {
    valid_radius(&sample.flow.view(), &sample.valid.view())
}

/// `sample`'s frame-1 key points (its mask), each matched under the predicted flow `[2, H, W]`
/// and scored against the true flow.
fn keypoint_matches(sample: &Sample, flow_chw: &ArrayView3<f32>) -> Vec<Match> {
    let points = sample.mask1.as_ref().map(mask_points).unwrap_or_default();
    let pred = flow_chw.view().permuted_axes([1, 2, 0]);
    matches_from_flow(
        &points,
        &pred,
        Some(&sample.flow.view()),
        Some(&sample.valid.view()),
    )
}

/// Writes the match picture of `sample`'s frame-1 key points under the predicted flow
/// `[2, H, W]`.
pub fn write_matches(path: &Path, sample: &Sample, flow_chw: &ArrayView3<f32>) -> Result<()> {
    let matches = keypoint_matches(sample, flow_chw);
    write_matches_png(path, &sample.img1.view(), &sample.img2.view(), &matches)
        .with_context(|| format!("writing {}", path.display()))
}

/// Writes `sample`'s frame 1 with each key point's end-point error under the predicted flow
/// `[2, H, W]` as a coloured dot (at most
/// [`MAX_DOTS`](crate::viz::keypoint_errors::MAX_DOTS), a colour bar in px), titled `title`.
/// Returns what was drawn.
pub fn write_keypoint_errors(
    path: &Path,
    sample: &Sample,
    flow_chw: &ArrayView3<f32>,
    title: &str,
) -> Result<ErrorPicture> {
    let matches = keypoint_matches(sample, flow_chw);
    write_keypoint_errors_png(path, &sample.img1.view(), &matches, title)
        .with_context(|| format!("writing {}", path.display()))
}

/// For pair `index` and one detector: `dir/NNNN_flow_gt.png`, `dir/NNNN_flow_pred_<det>.png`
/// (both on the ground truth's colour scale) and `dir/NNNN_matches_<det>.png`. Returns the
/// files.
pub fn write_pair_viz(
    dir: &Path,
    index: usize,
    detector: &str,
    sample: &Sample,
    out: &PairOutput,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let scale = gt_radius(sample);
    let mut files = Vec::new();
    let gt = dir.join(format!("{index:04}_flow_gt.png"));
    write_flow_png(&gt, &sample.flow.view(), Some(&sample.valid.view()), scale)?;
    files.push(gt);
    let pred = dir.join(format!("{index:04}_flow_pred_{detector}.png"));
    let hw2 = out.flow.view().permuted_axes([1, 2, 0]);
    write_flow_png(&pred, &hw2, None, scale)?;
    files.push(pred);
    let matches = dir.join(format!("{index:04}_matches_{detector}.png"));
    write_matches(&matches, sample, &out.flow.view())?;
    files.push(matches);
    Ok(files)
}
