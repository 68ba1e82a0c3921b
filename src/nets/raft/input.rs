//! The checks of a RAFT-family forward pass's input: image shapes, `flow_init`, and the
//! key-point masks a CCE reads (repeated to its channels and normalised).

use ndarray::{ArrayD, Axis, IxDyn};

use super::{normalize, CceConfig, Masks, RaftError, RaftInput};
use crate::autograd::Float;

/// Checks the shapes of a forward pass's input (shared by every host net built on RAFT's
/// encoders); returns the masks `(query, reference)` normalised when the net has a CCE.
pub(crate) fn validate_input<F: Float>(
    input: &RaftInput<F>,
    cce: Option<&CceConfig>,
) -> Result<Masks<F>, RaftError> {
    validate_input_sized(input, cce, None)
}

/// As [`validate_input`]; with `min_side = Some(m)` any height and width of at least `m` is
/// accepted instead of multiples of 8 (FlowFormer's Twins encoders floor the 1/8 grid, so
/// `flow_init` is then `[B, 2, floor(H / 8), floor(W / 8)]`).
pub(crate) fn validate_input_sized<F: Float>(
    input: &RaftInput<F>,
    cce: Option<&CceConfig>,
    min_side: Option<usize>,
) -> Result<Masks<F>, RaftError> {
    let (a, b) = (input.image1.shape(), input.image2.shape());
    if a.len() != 4 || a[1] != 3 {
        return Err(RaftError::BadShape {
            what: "image1",
            channels: "3".into(),
            shape: a.to_vec(),
        });
    }
    if a != b {
        return Err(RaftError::PairMismatch {
            a: a.to_vec(),
            b: b.to_vec(),
        });
    }
    let (n, h, w) = (a[0], a[2], a[3]);
    match min_side {
        Some(_) if n == 0 => {
            return Err(RaftError::BadShape {
                what: "image1",
                channels: "3 (B >= 1)".into(),
                shape: a.to_vec(),
            });
        }
        Some(min) if h < min || w < min => {
            return Err(RaftError::TooSmall { h, w, min });
        }
        None if h == 0 || w == 0 || h % 8 != 0 || w % 8 != 0 || n == 0 => {
            return Err(RaftError::NotDivisibleBy8 { h, w });
        }
        _ => {}
    }
    if input.iters == 0 {
        return Err(RaftError::NoIterations);
    }
    if let Some(fi) = &input.flow_init {
        if fi.shape() != [n, 2, h / 8, w / 8] {
            return Err(RaftError::BadShape {
                what: "flow_init",
                channels: format!("2 (B={n}, H/8={}, W/8={})", h / 8, w / 8),
                shape: fi.shape().to_vec(),
            });
        }
    }
    let Some(cce) = cce else {
        return match input.mask1 {
            None if input.mask2.is_none() => Ok(None),
            _ => Err(RaftError::Mask(
                "this model takes no mask (it has no CCE)".into(),
            )),
        };
    };
    let Some(m) = &input.mask1 else {
        return Err(RaftError::Mask(
            "FocusRAFT needs the key-point mask of frame 1".into(),
        ));
    };
    let q = mask_channels(m, "mask1", n, cce.mask_channels, h, w)?;
    let reference = match &input.mask2 {
        Some(m2) => mask_channels(m2, "mask2", n, cce.mask_channels, h, w)?,
        None => ArrayD::from_elem(IxDyn(&[n, cce.mask_channels, h, w]), F::cast(255.0)),
    };
    Ok(Some((normalize(&q), normalize(&reference))))
}

/// Checks a mask is `[n, 1 or c, h, w]` and repeats a single channel to `c`.
fn mask_channels<F: Float>(
    m: &ArrayD<F>,
    what: &str,
    n: usize,
    c: usize,
    h: usize,
    w: usize,
) -> Result<ArrayD<F>, RaftError> {
    let s = m.shape();
    if s.len() != 4 || s[0] != n || s[2] != h || s[3] != w || (s[1] != 1 && s[1] != c) {
        return Err(RaftError::Mask(format!(
            "{what} must be [{n}, 1 or {c}, {h}, {w}], got {s:?}"
        )));
    }
    if s[1] == c {
        return Ok(m.clone());
    }
    let views: Vec<_> = (0..c).map(|_| m.view()).collect();
    Ok(ndarray::concatenate(Axis(1), &views).expect("repeat mask channels"))
}
