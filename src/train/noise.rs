//! RAFT's `ADD_NOISE` (`ff-raft/train.py`): Gaussian noise added to both frames of a batch.

use ndarray::Array4;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// RAFT's `ADD_NOISE`: Gaussian noise of a std drawn from U(0, 5), clamped to 0..255; seeded
/// by the step so a resumed run adds the same noise.
pub fn add_noise(
    img1: Array4<f32>,
    img2: Array4<f32>,
    seed: u64,
    step: usize,
) -> (Array4<f32>, Array4<f32>) {
    use rand::Rng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = ChaCha8Rng::seed_from_u64(
        seed ^ 0x006e_6f69_7365 ^ (step as u64).wrapping_mul(0x9e37_79b9),
    );
    let std: f32 = rng.gen_range(0.0..5.0);
    let mut noisy = |img: Array4<f32>| {
        img.mapv(|v| {
            let z: f32 = StandardNormal.sample(&mut rng);
            (v + std * z).clamp(0.0, 255.0)
        })
    };
    let a = noisy(img1);
    let b = noisy(img2);
    (a, b)
}
