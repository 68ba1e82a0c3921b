//! The reference every speed figure is held against: a 1024^3 sgemm's GFLOP/s on the current
//! pool (`bench ops` interleaves it with each case; `bench model` measures it before and after
//! the step runs), and the timing helpers both benchmarks use.

use std::time::Instant;

use ndarray::Array2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::autograd::gemm::{matmul_into, Par};
use crate::autograd::tensor::uniform;

/// A seeded `n x n` matrix, uniform in [-1, 1).
fn random_matrix(n: usize, seed: u64) -> Array2<f32> {
    uniform(&[n, n], -1.0, 1.0, &mut ChaCha8Rng::seed_from_u64(seed))
        .into_dimensionality()
        .expect("2-D")
}

/// Seconds taken by one call of `f`.
pub(crate) fn once(f: &mut dyn FnMut()) -> f64 {
    let start = Instant::now();
    f();
    start.elapsed().as_secs_f64()
}

/// Median, min and max of a set of times.
pub(crate) fn stats(mut t: Vec<f64>) -> (f64, f64, f64) {
    t.sort_by(|a, b| a.total_cmp(b));
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

/// The 1024^3 sgemm every case is compared with.
pub(crate) struct Sgemm {
    pub(crate) a: Array2<f32>,
    pub(crate) b: Array2<f32>,
    c: Array2<f32>,
}

const SGEMM_N: usize = 1024;

impl Sgemm {
    pub(crate) fn new() -> Self {
        let n = SGEMM_N;
        Sgemm {
            a: random_matrix(n, 1),
            b: random_matrix(n, 2),
            c: Array2::zeros((n, n)),
        }
    }
    pub(crate) fn flops() -> f64 {
        2.0 * (SGEMM_N * SGEMM_N * SGEMM_N) as f64
    }
    pub(crate) fn run(&mut self) {
        let (a, b) = (self.a.view(), self.b.view());
        matmul_into(self.c.view_mut(), a, b, 0.0, Par::Auto);
    }
}

/// The median GFLOP/s of `runs` 1024^3 sgemms on the current pool: the machine's peak as
/// `focusflow bench model` reports a step's fraction of it.
pub(crate) fn sgemm_gflops(runs: usize) -> f64 {
    let mut sgemm = Sgemm::new();
    sgemm.run();
    let times = (0..runs.max(1))
        .map(|_| once(&mut || sgemm.run()))
        .collect();
    Sgemm::flops() / stats(times).0 / 1e9
}
