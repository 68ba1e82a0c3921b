//! PWC-Net's context network (`Refiner` of sniklaus/pytorch-pwc `run.py`): seven 3x3
//! convolutions `netMain.0` ... `netMain.12` with dilations 1, 2, 4, 8, 16, 1, 1 (padding =
//! dilation), widths 128, 128, 128, 96, 64, 32, 2, LeakyReLU(0.1) between them, applied to
//! the level-two decoder's features (565 channels); its output is added to the level-two flow.

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::Conv2d;
use crate::nets::pwcnet::extractor::{conv3, SLOPE};

/// Input channels: `81 + 32 + 2 + 2 + 128 + 128 + 96 + 64 + 32`.
pub const REFINER_IN: usize = 565;

#[derive(Clone, Debug)]
pub struct Refiner {
    convs: Vec<Conv2d>,
}

impl Refiner {
    /// Registers `netMain.{0,2,...,12}` under `vb` (= `netRefiner`).
    pub fn new<F: Float>(vb: &VarBuilder<F>) -> Self {
        let widths = [REFINER_IN, 128, 128, 128, 96, 64, 32, 2];
        let dilations = [1, 2, 4, 8, 16, 1, 1];
        let main = vb.pp("netMain");
        let convs = (0..7)
            .map(|i| conv3(&main.pp(2 * i), widths[i], widths[i + 1], 1, dilations[i]))
            .collect();
        Refiner { convs }
    }

    /// `netMain(feat)`: the flow residual `[N, 2, H, W]`.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, feat: &Var<F>) -> Var<F> {
        let last = self.convs.len() - 1;
        self.convs
            .iter()
            .enumerate()
            .fold(feat.clone(), |y, (i, conv)| {
                let y = conv.forward(ctx, &y);
                if i < last {
                    y.leaky_relu(SLOPE)
                } else {
                    y
                }
            })
    }
}
