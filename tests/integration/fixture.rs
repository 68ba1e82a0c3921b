//! Reading the committed PyTorch fixtures, shared by the parity tests.

use std::path::{Path, PathBuf};

use focusflow::autograd::params::{SafetensorsFile, StoredTensor};
use focusflow::autograd::Float;
use focusflow::data::io::image::write_png_rgb;
use ndarray::{ArrayD, Axis, Ix3, IxDyn};

/// Tensor `key` of a fixture as floats (integer tensors converted); panics naming a missing key.
pub fn float<F: Float>(f: &SafetensorsFile, key: &str) -> ArrayD<F> {
    let t = f
        .tensors
        .get(key)
        .unwrap_or_else(|| panic!("fixture has no {key}"));
    match t {
        StoredTensor::I64(a) => a.mapv(|v| F::cast(v as f64)),
        t => t.to_float::<F>().expect("float tensor"),
    }
}

/// Image 0 of the `[N, 3, H, W]` 0..255 tensor `key` written as the RGB PNG `dir/key.png`.
pub fn fixture_png(f: &SafetensorsFile, key: &str, dir: &Path) -> PathBuf {
    let hwc = float::<f32>(f, key)
        .index_axis(Axis(0), 0)
        .permuted_axes(IxDyn(&[1, 2, 0]))
        .mapv(|v| v as u8)
        .into_dimensionality::<Ix3>()
        .expect("3-D");
    let p = dir.join(format!("{key}.png"));
    write_png_rgb(&p, &hwc.view()).expect("write png");
    p
}

/// `focusflow infer --model MODEL --weights W --img1 A --img2 B --out OUT` with every other
/// flag at its command-line default (callers change fields with `..` struct update).
pub fn pair_infer_args(
    model: &str,
    weights: PathBuf,
    [img1, img2]: [PathBuf; 2],
    out: PathBuf,
) -> focusflow::cli::infer::InferArgs {
    focusflow::cli::infer::InferArgs {
        model: model.into(),
        fusion: "1x1conv".into(),
        fnet_only: false,
        encoder: "basic".into(),
        weights,
        img1: Some(img1),
        img2: Some(img2),
        mask1: None,
        frames: None,
        pairs: focusflow::cli::infer_frames::PairsArg::Consecutive,
        detector: None,
        iters: 12,
        alternate_corr: false,
        pwc_convention: None,
        pwc_warp: None,
        out,
        viz: None,
    }
}
