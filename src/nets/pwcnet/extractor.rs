//! PWC-Net's feature pyramid (`Extractor` of sniklaus/pytorch-pwc `run.py`) and FocusPWC's
//! Condition Control Encoder around it (`Extractor` of the official `ff_pwcnet.py`).
//!
//! Six levels `netOne` ... `netSix` of 16, 32, 64, 96, 128, 196 channels, each three 3x3
//! convolutions (the first with stride 2) followed by LeakyReLU(0.1), registered as the
//! `nn.Sequential` indices 0, 2, 4. FocusPWC adds the mirrored `mask_netOne` ... on the mask
//! and `fusion1` ... `fusion6` ([`FusionUnit`]): bidirectional for the first five levels,
//! CFE -> FFE only for the sixth.

use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::cce::{FusionType, FusionUnit};
use crate::nets::layers::{Conv2d, ConvInit};

/// Output channels of the six levels.
pub const LEVEL_CHANNELS: [usize; 6] = [16, 32, 64, 96, 128, 196];
/// The reference's module names of the six levels.
pub const LEVEL_NAMES: [&str; 6] = ["One", "Two", "Thr", "Fou", "Fiv", "Six"];
/// LeakyReLU slope used everywhere in PWC-Net.
pub const SLOPE: f64 = 0.1;

/// `conv3x3(cin, cout, stride, padding = dilation = d)` with PyTorch's default init.
pub(crate) fn conv3<F: Float>(
    vb: &VarBuilder<F>,
    cin: usize,
    cout: usize,
    stride: usize,
    d: usize,
) -> Conv2d {
    let opts = Conv2dOpts::new().stride(stride).padding(d).dilation(d);
    Conv2d::new(vb, cin, cout, (3, 3), opts, true, ConvInit::Default)
}

/// One pyramid: `{prefix}netOne` ... `{prefix}netSix`.
#[derive(Clone, Debug)]
pub struct Pyramid {
    levels: Vec<[Conv2d; 3]>,
}

impl Pyramid {
    pub fn new<F: Float>(vb: &VarBuilder<F>, prefix: &str) -> Self {
        let mut cin = 3;
        let levels = LEVEL_NAMES
            .iter()
            .zip(LEVEL_CHANNELS)
            .map(|(name, c)| {
                let lv = vb.pp(format!("{prefix}net{name}"));
                let convs = [
                    conv3(&lv.pp(0), cin, c, 2, 1),
                    conv3(&lv.pp(2), c, c, 1, 1),
                    conv3(&lv.pp(4), c, c, 1, 1),
                ];
                cin = c;
                convs
            })
            .collect();
        Pyramid { levels }
    }

    /// Runs level `i` (0 = `netOne`) on `x`.
    pub fn level<F: Float>(&self, ctx: &Ctx<F>, i: usize, x: &Var<F>) -> Var<F> {
        self.levels[i]
            .iter()
            .fold(x.clone(), |y, conv| conv.forward(ctx, &y).leaky_relu(SLOPE))
    }
}

/// The feature extractor: a plain pyramid, or FocusPWC's FFE + CFE + FusionUnits.
#[derive(Clone, Debug)]
pub struct Extractor {
    ffe: Pyramid,
    focus: Option<(Pyramid, Vec<FusionUnit>)>,
}

impl Extractor {
    /// Registers under `vb` (= `netExtractor`); `fusion` adds FocusPWC's CCE.
    pub fn new<F: Float>(vb: &VarBuilder<F>, fusion: Option<FusionType>) -> Self {
        let focus = fusion.map(|ty| {
            let fusions = LEVEL_CHANNELS
                .iter()
                .enumerate()
                .map(|(i, &c)| FusionUnit::new(&vb.pp(format!("fusion{}", i + 1)), c, ty, i < 5))
                .collect();
            (Pyramid::new(vb, "mask_"), fusions)
        });
        Extractor {
            ffe: Pyramid::new(vb, ""),
            focus,
        }
    }

    pub fn is_focus(&self) -> bool {
        self.focus.is_some()
    }

    /// The six levels' features of `x` `[N, 3, H, W]` (finest first); FocusPWC fuses the
    /// mask's features (`mask` `[N, 3, H, W]`) into them after every level.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        mask: Option<&Var<F>>,
    ) -> Vec<Var<F>> {
        let mut x = x.clone();
        let mut m = mask.cloned();
        let mut out = Vec::with_capacity(6);
        for i in 0..6 {
            x = self.ffe.level(ctx, i, &x);
            if let (Some((cfe, fusions)), Some(mv)) = (&self.focus, &m) {
                let mv = cfe.level(ctx, i, mv);
                let (mv, xv) = fusions[i].forward(ctx, &mv, &x);
                x = xv;
                m = Some(mv);
            }
            out.push(x.clone());
        }
        out
    }
}
