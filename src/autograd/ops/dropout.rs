//! Dropout as `F.dropout(x, p, training)`: in training each element is zeroed with
//! probability `p` and the survivors are scaled by `1 / (1 - p)`, so the expectation is
//! unchanged; in evaluation it is the identity.

use ndarray::{ArrayD, IxDyn};
use rand::Rng;

use crate::autograd::tensor::zip_map;
use crate::autograd::{Float, Var};

impl<F: Float> Var<F> {
    /// `F.dropout(x, p, training)`; the mask is drawn from `rng` (one uniform per element).
    /// `p = 1` zeroes everything, as PyTorch does.
    pub fn dropout(&self, p: f64, training: bool, rng: &mut impl Rng) -> Var<F> {
        assert!(
            (0.0..=1.0).contains(&p),
            "dropout: probability {p} is not in [0, 1]"
        );
        if !training || p == 0.0 {
            return self.clone();
        }
        let scale = if p < 1.0 {
            F::cast(1.0 / (1.0 - p))
        } else {
            F::zero()
        };
        let mask = ArrayD::from_shape_simple_fn(IxDyn(self.shape()), || {
            if rng.gen::<f64>() < p {
                F::zero()
            } else {
                scale
            }
        });
        let y = zip_map(
            &self.value().as_standard_layout().into_owned(),
            &mask,
            |x, m| x * m,
        );
        Var::from_op("dropout", y, &[self], move |g, _| {
            vec![Some(zip_map(
                &g.as_standard_layout().into_owned(),
                &mask,
                |g, m| g * m,
            ))]
        })
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    #[test]
    fn dropout_gradient() {
        let x = random_input(&[2, 3, 5, 7], 61);
        // A fresh generator with the same seed per call: every evaluation uses one mask.
        gradcheck("dropout", &[x], |v| {
            v[0].dropout(0.3, true, &mut ChaCha8Rng::seed_from_u64(62))
        });
    }

    #[test]
    fn drops_about_p_and_rescales_the_rest() {
        let x = Var::constant(ndarray::ArrayD::<f32>::ones(ndarray::IxDyn(&[100, 100])));
        let y = x.dropout(0.25, true, &mut ChaCha8Rng::seed_from_u64(63));
        let zeros = y.value().iter().filter(|&&v| v == 0.0).count();
        assert!((2300..2700).contains(&zeros), "{zeros} of 10000 dropped");
        let scaled = 1.0 / 0.75f32;
        assert!(y
            .value()
            .iter()
            .all(|&v| v == 0.0 || (v - scaled).abs() < 1e-6));
    }

    #[test]
    fn evaluation_is_the_identity() {
        let x = Var::constant(random_input(&[3, 4], 64));
        let mut rng = ChaCha8Rng::seed_from_u64(65);
        assert_eq!(x.dropout(0.5, false, &mut rng).value(), x.value());
        let all = x.dropout(1.0, true, &mut rng);
        assert!(all.value().iter().all(|&v| v == 0.0));
    }
}
