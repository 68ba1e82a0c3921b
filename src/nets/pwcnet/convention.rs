//! The two PWC-Net conventions: one architecture, trained by its two references with
//! different inputs and flow units, so a checkpoint gives right flows only under its own.
//!
//! | | input images | flows of every level | test-time output |
//! |---|---|---|---|
//! | [`InputConvention::Sniklaus`] | BGR, values / 255 | units of 20 px | `20 x` upsampled level 2 |
//! | [`InputConvention::FocusFlowOfficial`] | RGB 0..255 as given | pixels | upsampled level 2 |
//!
//! Both resize the inputs bilinearly to multiples of 64 and scale the upsampled flow's
//! components by `W / W64`, `H / H64` (sniklaus `run.py` `estimate`; official
//! `FF_PWCNET.preprocess` and `forward(test_mode=True)`).

use ndarray::{ArrayD, Axis};

use crate::autograd::Float;
use crate::nets::cce::FusionType;
use crate::nets::pwcnet::backwarp::Warp;

/// How a PWC-Net sees its images and in what unit it predicts flow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputConvention {
    /// sniklaus/pytorch-pwc `run.py` (`network-default.pytorch`): the PIL image's channels
    /// reversed (`[:, :, ::-1]`, BGR) times `1 / 255`; the network's flows are in units of
    /// 20 px (`Network.forward` returns `20 x` the refined flow).
    Sniklaus,
    /// The official FocusFlow `ff-pwcnet` (`ff_pwcnet.py`, `core/datasets.py`,
    /// `losses/losses.py`): RGB images 0..255 fed as they are (`torch.from_numpy(img)
    /// .permute(2, 0, 1).float()`); every level's flow is compared with the area-downsampled
    /// target unscaled, so it is in pixels of the (resized) full image, and test mode returns
    /// level two upsampled with no factor but `W / W64`, `H / H64`.
    FocusFlowOfficial,
}

impl InputConvention {
    /// The network input from RGB images 0..255 `[B, 3, H, W]`.
    pub fn prepare_image<F: Float>(self, rgb: &ArrayD<F>) -> ArrayD<F> {
        match self {
            InputConvention::Sniklaus => {
                let mut bgr = rgb.clone();
                bgr.invert_axis(Axis(1));
                bgr.mapv(|v| v * F::cast(1.0 / 255.0))
                    .as_standard_layout()
                    .to_owned()
            }
            InputConvention::FocusFlowOfficial => rgb.clone(),
        }
    }

    /// Pixels per unit of the network's flows: 20 (sniklaus) or 1 (official). The estimate
    /// multiplies by it; the multi-scale loss divides the target by it (`div_flow`).
    pub fn flow_unit(self) -> f64 {
        match self {
            InputConvention::Sniklaus => 20.0,
            InputConvention::FocusFlowOfficial => 1.0,
        }
    }
}

impl std::str::FromStr for InputConvention {
    type Err = String;

    /// `sniklaus` or `official` (`MODEL.PWC_CONVENTION`, `infer --pwc-convention`).
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sniklaus" => Ok(InputConvention::Sniklaus),
            "official" => Ok(InputConvention::FocusFlowOfficial),
            other => Err(format!(
                "unknown PWC convention `{other}` (sniklaus: BGR / 255 and flow x 20, as \
                 network-default.pytorch; official: RGB 0..255 and flow in pixels, as the \
                 FocusFlow code's pwcnet / ff_pwcnet checkpoints)"
            )),
        }
    }
}

/// What [`super::PwcNet::new`] builds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PwcConfig {
    /// `Some`: FocusPWC-Net (the CFE pyramid and its fusion units).
    pub fusion: Option<FusionType>,
    pub convention: InputConvention,
    /// How frame two's features are warped (`MODEL.PWC_WARP`, `infer --pwc-warp`).
    pub warp: Warp,
}

impl PwcConfig {
    /// `pwcnet`: sniklaus's network and convention, NVlabs's exact warp (the definition the
    /// released weights, `network-default.pytorch` included, were trained under).
    pub fn pwcnet() -> Self {
        PwcConfig {
            fusion: None,
            convention: InputConvention::Sniklaus,
            warp: Warp::Exact,
        }
    }

    /// `focuspwc`: the official `FF_PWCNET`, its convention and its warp.
    pub fn focuspwc(fusion: FusionType) -> Self {
        PwcConfig {
            fusion: Some(fusion),
            convention: InputConvention::FocusFlowOfficial,
            warp: Warp::FocusFlow,
        }
    }

    /// The same net with `warp`, if given.
    pub fn with_warp(self, warp: Option<Warp>) -> Self {
        PwcConfig {
            warp: warp.unwrap_or(self.warp),
            ..self
        }
    }

    /// The same net under `convention`, if given (e.g. a plain PWC-Net trained by the
    /// official FocusFlow code, whose `pwcnet.py` uses the official convention).
    pub fn with_convention(self, convention: Option<InputConvention>) -> Self {
        PwcConfig {
            convention: convention.unwrap_or(self.convention),
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::IxDyn;

    #[test]
    fn sniklaus_reverses_channels_and_scales_official_feeds_as_is() {
        let rgb = ArrayD::from_shape_fn(IxDyn(&[1, 3, 1, 2]), |i| (100 * i[1] + i[3]) as f64);
        let bgr = InputConvention::Sniklaus.prepare_image(&rgb);
        assert!((bgr[[0, 0, 0, 1]] - 201.0 / 255.0).abs() < 1e-12);
        assert_eq!(bgr[[0, 2, 0, 0]], 0.0);
        assert_eq!(InputConvention::FocusFlowOfficial.prepare_image(&rgb), rgb);
        assert_eq!(InputConvention::Sniklaus.flow_unit(), 20.0);
        assert_eq!(InputConvention::FocusFlowOfficial.flow_unit(), 1.0);
    }

    #[test]
    fn convention_names_parse_and_override() {
        assert_eq!("official".parse(), Ok(InputConvention::FocusFlowOfficial));
        assert_eq!("sniklaus".parse(), Ok(InputConvention::Sniklaus));
        let e = "bgr".parse::<InputConvention>().unwrap_err();
        assert!(e.contains("unknown PWC convention `bgr`"), "{e}");
        let official =
            PwcConfig::pwcnet().with_convention(Some(InputConvention::FocusFlowOfficial));
        assert_eq!(official.convention, InputConvention::FocusFlowOfficial);
        assert_eq!(official.fusion, None);
        assert_eq!(
            PwcConfig::pwcnet().with_convention(None),
            PwcConfig::pwcnet()
        );
    }

    #[test]
    fn each_net_defaults_to_its_reference_warp_and_overrides() {
        assert_eq!(PwcConfig::pwcnet().warp, Warp::Exact);
        let focus = PwcConfig::focuspwc(FusionType::Conv1x1);
        assert_eq!(focus.warp, Warp::FocusFlow);
        assert_eq!(focus.with_warp(None), focus);
        let exact = focus.with_warp(Some(Warp::Exact));
        assert_eq!((exact.warp, exact.fusion), (Warp::Exact, focus.fusion));
    }
}
