//! PWC-Net's training loss from the config, as the official `ff-pwcnet` (`losses.py` built
//! by `build_losses(cfg)`, called with `sparse = (TRAIN.STAGE == 'kitti')`): the multi-scale
//! EPE of [`MultiscaleEpe`] with `TRAIN.LOSS_MODE` (`pretrain`: L2; anything else, the
//! official YAML's `ft`: `(|d|_1 + LOSS_EPSILON)^LOSS_Q`), `TRAIN.LOSS_WEIGHTS`, and the key-point
//! term of `TRAIN.LOSS_TYPE` (`CPCL`, `MixLoss`).
//!
//! KITTI (sparse): the official loss takes a target of exactly (0, 0) as invalid, downsamples
//! it by the sparse max/min pooling, and sums the EPE over the valid cells only. Our targets
//! carry KITTI's validity separately (invalid pixels hold whatever the PNG decodes to, e.g.
//! -512 px), so the target is first set to (0, 0) where `valid < 0.5`, which is what the
//! official convention assumes.

use anyhow::{bail, Result};
use ndarray::{Array4, Axis};

use super::config::Config;
use crate::autograd::Var;
use crate::losses::multiscale::{EpeMode, KeypointTerm, MultiscaleEpe};
use crate::losses::{Cpcl, CpclMode, FlowTarget};
use crate::nets::pwcnet::InputConvention;

/// The [`MultiscaleEpe`] of `config.TRAIN` (keys validated by [`Config::validate`]) for a
/// network of `convention`: the targets are divided by its flow unit (sniklaus: 20 px;
/// official FocusPWC: 1, its `losses.py` compares pixels with pixels).
pub fn multiscale_loss(config: &Config, convention: InputConvention) -> Result<MultiscaleEpe> {
    let t = &config.train;
    if t.cpcl_mode == "paper" && t.loss_type != "EPELoss" {
        // the key-point term here is the official `ff-pwcnet/losses/losses.py` CPCL (get_kernel
        // weights, `sum(alpha)` denominator, scaled by h * w); the paper defines no PWC form
        bail!(
            "TRAIN.CPCL_MODE = \"paper\" is defined for the RAFT and FlowFormer sequence losses \
             only; PWC-Net's multi-scale {} follows the official ff-pwcnet losses.py: \
             set TRAIN.CPCL_MODE = \"official\"",
            t.loss_type
        );
    }
    let cpcl = Cpcl {
        kernel_size: t.loss_kernel_size,
        sigma: t.loss_sigma,
        mode: CpclMode::Official,
    };
    let keypoints = match t.loss_type.as_str() {
        "EPELoss" => KeypointTerm::None,
        "CPCL" => KeypointTerm::Cpcl(cpcl),
        "MixLoss" => KeypointTerm::Mix {
            cpcl,
            lambda: t.loss_lamda,
        },
        other => bail!("TRAIN.LOSS_TYPE: unknown loss `{other}`"),
    };
    let mode = match t.loss_mode.as_str() {
        "pretrain" => EpeMode::Pretrain,
        "ft" | "finetune" => EpeMode::Robust {
            q: t.loss_q,
            epsilon: t.loss_epsilon,
        },
        other => bail!("TRAIN.LOSS_MODE: unknown mode `{other}` (pretrain, ft, finetune)"),
    };
    let weights: [f64; 5] = t.loss_weights.as_slice().try_into().map_err(|_| {
        anyhow::anyhow!(
            "TRAIN.LOSS_WEIGHTS must have five weights, got {:?}",
            t.loss_weights
        )
    })?;
    Ok(MultiscaleEpe {
        weights,
        mode,
        sparse: t.stage == "kitti",
        keypoints,
        div_flow: convention.flow_unit(),
    })
}

/// PWC-Net's loss on its five flows (finest first, in `convention`'s unit) against `target`
/// (pixels).
pub fn pwc_training_loss(
    config: &Config,
    convention: InputConvention,
    multiscale: &[Var<f32>],
    target: &FlowTarget<f32>,
    mask1: Option<&Array4<f32>>,
) -> Result<Var<f32>> {
    let loss = multiscale_loss(config, convention)?;
    let flow = if loss.sparse {
        let valid = target.valid.mapv(|v| if v >= 0.5 { 1.0f32 } else { 0.0 });
        &target.flow * &valid.insert_axis(Axis(1))
    } else {
        target.flow.clone()
    };
    let mask = mask1.map(|m| m.clone().into_dyn());
    loss.loss(multiscale, &flow, mask.as_ref())
        .map_err(anyhow::Error::msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{ArrayD, IxDyn};

    const SNIKLAUS: InputConvention = InputConvention::Sniklaus;

    /// Zero predictions at the five PWC scales of a 64 x 64 input.
    fn zeros(n: usize) -> Vec<Var<f32>> {
        [16, 8, 4, 2, 1]
            .iter()
            .map(|&s| Var::constant(ArrayD::zeros(IxDyn(&[n, 2, s, s]))))
            .collect()
    }

    fn config(stage: &str, mode: &str) -> Config {
        let mut c = Config::default();
        c.train.stage = stage.into();
        c.train.loss_mode = mode.into();
        c
    }

    #[test]
    fn paper_cpcl_mode_is_rejected_where_a_keypoint_term_is_used() {
        for loss in ["CPCL", "MixLoss"] {
            let mut c = config("chairs", "pretrain");
            c.train.loss_type = loss.into();
            c.train.cpcl_mode = "paper".into();
            let e = multiscale_loss(&c, SNIKLAUS).unwrap_err().to_string();
            assert!(
                e.contains("TRAIN.CPCL_MODE") && e.contains("official"),
                "{e}"
            );
            c.train.cpcl_mode = "official".into();
            assert!(multiscale_loss(&c, SNIKLAUS).is_ok());
        }
        // without a key-point term the mode does not matter
        let mut c = config("chairs", "pretrain");
        c.train.cpcl_mode = "paper".into();
        assert!(multiscale_loss(&c, SNIKLAUS).is_ok());
    }

    #[test]
    fn finetune_mode_is_the_robust_loss_with_the_configured_weights() {
        // Target (20, -40) px = (1, -2) in units of 20 px everywhere: each cell of every
        // scale costs (|1| + |-2| + 0.01)^0.4, weighted by LOSS_WEIGHTS, summed per sample.
        let mut c = config("chairs", "ft");
        c.train.loss_weights = vec![0.1, 0.2, 0.3, 0.4, 0.5];
        let flow = ArrayD::from_shape_fn(IxDyn(&[2, 2, 64, 64]), |i| {
            if i[1] == 0 {
                20.0f32
            } else {
                -40.0
            }
        });
        let target = FlowTarget::new(flow, ArrayD::ones(IxDyn(&[2, 64, 64]))).unwrap();
        let got = pwc_training_loss(&c, SNIKLAUS, &zeros(2), &target, None).unwrap();
        let cells = [256.0, 64.0, 16.0, 4.0, 1.0];
        let want: f64 = cells
            .iter()
            .zip([0.1, 0.2, 0.3, 0.4, 0.5])
            .map(|(n, w)| n * w * 3.01f64.powf(0.4))
            .sum();
        let got = got.value().sum() as f64;
        assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
        // pretrain: |(1, -2)|_2 = sqrt(5) per cell
        let got = pwc_training_loss(
            &config("chairs", "pretrain"),
            SNIKLAUS,
            &zeros(2),
            &target,
            None,
        )
        .unwrap()
        .value()
        .sum() as f64;
        let want: f64 = cells
            .iter()
            .zip([0.005, 0.01, 0.02, 0.08, 0.32])
            .map(|(n, w)| n * w * 5f64.sqrt())
            .sum();
        assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
    }

    #[test]
    fn official_focuspwc_loss_compares_pixels_with_pixels() {
        // A constant (3, -4) px target and zero predictions: the official `losses.py` compares
        // the area-downsampled target unscaled, so each cell costs |(3, -4)|_2 = 5 px; under
        // sniklaus's convention the target is (0.15, -0.2) units of 20 px, 0.25 a cell.
        let flow = ArrayD::from_shape_fn(IxDyn(&[1, 2, 64, 64]), |i| {
            if i[1] == 0 {
                3.0f32
            } else {
                -4.0
            }
        });
        let target = FlowTarget::new(flow, ArrayD::ones(IxDyn(&[1, 64, 64]))).unwrap();
        let c = config("chairs", "pretrain");
        let loss = |conv| {
            pwc_training_loss(&c, conv, &zeros(1), &target, None)
                .unwrap()
                .value()
                .sum() as f64
        };
        // sum over scales of cells x weight: 256 x 0.005 + 64 x 0.01 + ... = 2.88
        let official = loss(InputConvention::FocusFlowOfficial);
        assert!((official - 5.0 * 2.88).abs() < 1e-4, "{official}");
        let sniklaus = loss(SNIKLAUS);
        assert!((sniklaus - 0.25 * 2.88).abs() < 1e-5, "{sniklaus}");
    }

    #[test]
    fn kitti_sparse_targets_count_only_valid_pixels() {
        // One valid pixel (20, 0) px at (5, 9); every other pixel is invalid and holds
        // KITTI's decoded (-512, -512). After zeroing the invalid ones, the sparse max
        // pooling keeps (1, 0) in the one cell containing (5, 9) at every scale, and the
        // other cells are (0, 0) = invalid: the L2 loss of zero predictions is sum(weights).
        let mut flow = ArrayD::from_elem(IxDyn(&[1, 2, 64, 64]), -512.0f32);
        let mut valid = ArrayD::zeros(IxDyn(&[1, 64, 64]));
        flow[[0, 0, 5, 9]] = 20.0;
        flow[[0, 1, 5, 9]] = 0.0;
        valid[[0, 5, 9]] = 1.0;
        let target = FlowTarget::new(flow, valid).unwrap();
        let loss = |dataset: &str| {
            let cfg = config(dataset, "pretrain");
            let loss = pwc_training_loss(&cfg, SNIKLAUS, &zeros(1), &target, None).unwrap();
            loss.value().sum()
        };
        let got = loss("kitti");
        assert!((got - 0.435).abs() < 1e-6, "{got}");
        // The same target outside KITTI is dense: the -512 px pixels dominate.
        let dense = loss("chairs");
        assert!(dense > 100.0, "{dense}");
    }
}
