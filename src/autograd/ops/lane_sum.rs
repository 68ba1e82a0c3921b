//! Sums of long slices with several independent partial sums, shared by the norms'
//! statistics, the affine ops' parameter gradients and the conv bias gradient.

/// Partial sums a lane sum keeps.
const LANES: usize = 8;

/// `sum f(a[i], b[i])` with [`LANES`] partial sums: a single f64 sum is one chain of dependent
/// adds, one element per add latency (the norms' statistics were 4.7% of RAFT's inference).
pub(super) fn lane_sum<F: Copy>(a: &[F], b: &[F], f: impl Fn(&F, &F) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(p, q)| f(p, q))
        .sum();
    for (xa, xb) in ca.zip(cb) {
        for ((s, p), q) in acc.iter_mut().zip(xa).zip(xb) {
            *s += f(p, q);
        }
    }
    acc.iter().sum::<f64>() + tail
}
