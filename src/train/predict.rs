//! A model's flow for one validation sample, as the official `evaluate.py` runs it: padded to
//! a multiple of 8 (`InputPadder`), no gradient, cropped back; and a model's evaluation on a
//! split through [`crate::eval::evaluate::evaluate_with`].

use anyhow::Result;
use ndarray::{s, Array4, ArrayView3, Axis};

use super::config::Config;
use super::model::FlowModel;
use crate::autograd::Tape;
use crate::data::datasets::Sample;
use crate::eval::evaluate::{evaluate_with, official_iters, EvalReport, PairOutput, Predictor};
use crate::eval::sets::{EvalDataset, ValidationSet};

/// Where RAFT's `InputPadder` puts the padding up to a multiple of 8.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadMode {
    /// Split evenly top/bottom and left/right (`mode='sintel'`, also used for Chairs).
    Centered,
    /// Left/right evenly, all of the height at the bottom (`mode='kitti'`).
    Kitti,
}

/// Runs `model` on one sample (no gradient), padding to a multiple of 8 by edge replication
/// and cropping back, as RAFT's `InputPadder` in its Sintel mode.
pub fn predict_sample(model: &FlowModel, sample: &Sample, iters: usize) -> Result<PairOutput> {
    predict_padded(model, sample, iters, PadMode::Centered)
}

/// A sample padded for the network: frames and key-point mask `[1, C, H8, W8]` (0..255) and
/// the `(top, left)` offset of the original pixels.
pub(crate) struct Padded {
    pub img1: Array4<f32>,
    pub img2: Array4<f32>,
    pub mask1: Option<Array4<f32>>,
    pub top: usize,
    pub left: usize,
}

/// Pads a sample to multiples of 8 as RAFT's `InputPadder.pad` (official
/// `ff-raft/FF_RAFT_Core/utils/utils.py`): `F.pad(x, ..., mode='replicate')` on every input,
/// the key-point mask included, so a key point on the border is repeated into the padding.
pub(crate) fn pad_sample(sample: &Sample, pad: PadMode) -> Padded {
    let (h, w, _) = sample.img1.dim();
    let (ph, pw) = (h.div_ceil(8) * 8, w.div_ceil(8) * 8);
    let top = match pad {
        PadMode::Centered => (ph - h) / 2,
        PadMode::Kitti => 0,
    };
    let left = (pw - w) / 2;
    let replicate = |img: ArrayView3<u8>| {
        let c = img.dim().2;
        Array4::from_shape_fn((1, c, ph, pw), |(_, k, y, x)| {
            let yy = (y as isize - top as isize).clamp(0, h as isize - 1) as usize;
            let xx = (x as isize - left as isize).clamp(0, w as isize - 1) as usize;
            img[[yy, xx, k]] as f32
        })
    };
    Padded {
        img1: replicate(sample.img1.view()),
        img2: replicate(sample.img2.view()),
        mask1: sample
            .mask1
            .as_ref()
            .map(|m| replicate(m.view().insert_axis(Axis(2)))),
        top,
        left,
    }
}

/// Iterations to evaluate `dataset` with: the `--iters` flag, else `CRITERION.VAL_ITERS` when
/// not 0, else [`official_iters`].
pub fn eval_iters(config: &Config, dataset: EvalDataset, flag: Option<usize>) -> usize {
    match (flag, config.criterion.val_iters) {
        (Some(n), _) => n,
        (None, 0) => official_iters(dataset),
        (None, n) => n,
    }
}

/// [`predict_sample`] with a choice of [`PadMode`].
pub fn predict_padded(
    model: &FlowModel,
    sample: &Sample,
    iters: usize,
    pad: PadMode,
) -> Result<PairOutput> {
    let (h, w, _) = sample.img1.dim();
    let Padded {
        img1,
        img2,
        mask1,
        top,
        left,
    } = pad_sample(sample, pad);
    let tape = Tape::no_grad();
    let ctx = model.store.ctx(&tape, false);
    let pred = model.predict(&ctx, &img1, &img2, mask1.as_ref(), iters)?;
    let flow = pred.flows.last().expect("at least one prediction").value();
    let flow = flow
        .slice(s![0, .., top..top + h, left..left + w])
        .to_owned();
    let features = pred
        .features
        .value()
        .index_axis(Axis(0), 0)
        .to_owned()
        .into_dimensionality()?;
    Ok(PairOutput { flow, features })
}

/// Evaluates `model` on every pair of `set` (see [`evaluate_with`]).
pub fn evaluate(
    model: &FlowModel,
    set: &ValidationSet,
    iters: usize,
    progress: bool,
) -> Result<EvalReport> {
    let pad = if set.sparse {
        PadMode::Kitti
    } else {
        PadMode::Centered
    };
    let net = Predictor {
        name: &model.name,
        uses_mask: model.uses_mask(),
    };
    evaluate_with(
        set,
        net,
        progress,
        |s| predict_padded(model, s, iters, pad),
        |_, _, _, _| Ok(()),
    )
}

#[cfg(test)]
#[path = "predict_tests.rs"]
mod tests;
