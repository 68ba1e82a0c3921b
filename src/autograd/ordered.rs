//! Reductions whose result does not depend on how rayon schedules the work.
//!
//! Floating-point addition is not associative, so a parallel sum is reproducible only if the
//! partial sums and the order they are added in are fixed. rayon's `fold`, `reduce` and `sum`
//! fix neither: `fold` makes one accumulator per split and the splits adapt to work stealing,
//! and `reduce` combines in a tree whose shape does too. Every parallel reduction of the crate
//! therefore splits its input into parts chosen from the sizes (and at most the pool's thread
//! count, never its timing), computes the parts in parallel, collects them in index order
//! (`collect` into a `Vec` keeps the order whatever ran where) and adds them with
//! [`sum_parts`], which adds every element's parts in index order. See `docs/determinism.md`.

use std::ops::AddAssign;

use rayon::prelude::*;

/// Elements per parallel task of [`sum_parts`].
const CHUNK: usize = 1 << 14;

/// The element-wise sum of equally long `parts`, each element as
/// `((parts[0] + parts[1]) + parts[2]) + ...`, whatever the thread pool does; `None` for no
/// parts. The elements are split in fixed chunks of [`CHUNK`] summed in parallel.
pub(crate) fn sum_parts<T>(mut parts: Vec<Vec<T>>) -> Option<Vec<T>>
where
    T: Copy + AddAssign + Send + Sync,
{
    if parts.is_empty() {
        return None;
    }
    let mut acc = parts.remove(0);
    assert!(
        parts.iter().all(|p| p.len() == acc.len()),
        "sum_parts: parts of different lengths"
    );
    if !parts.is_empty() {
        acc.par_chunks_mut(CHUNK).enumerate().for_each(|(i, a)| {
            for p in &parts {
                let p = &p[i * CHUNK..][..a.len()];
                a.iter_mut().zip(p).for_each(|(x, &y)| *x += y);
            }
        });
    }
    Some(acc)
}

/// Splits `0..len` into `2 * threads` runs (at least one item each) for a per-run partial
/// result: the same ranges for the same length and thread count.
pub(crate) fn runs_per_part(len: usize) -> usize {
    len.div_ceil(2 * rayon::current_num_threads()).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_add_in_index_order() {
        // In f32, (1e8 - 1e8) + 1 = 1 but 1e8 + (-1e8 + 1) = 0: only the left-to-right order
        // keeps the 1, in every chunk.
        let n = 3 * CHUNK + 5;
        let parts = vec![vec![1e8f32; n], vec![-1e8; n], vec![1.0; n]];
        let sum = sum_parts(parts).expect("three parts");
        assert!(sum.iter().all(|&v| v == 1.0));
        assert_eq!(sum.len(), n);
    }

    #[test]
    fn same_bits_on_every_pool() {
        let n = 5 * CHUNK + 17;
        let parts: Vec<Vec<f32>> = (0..7)
            .map(|p| {
                (0..n)
                    .map(|i| ((i * 31 + p * 17) % 97) as f32 * 0.37 - 11.0)
                    .collect()
            })
            .collect();
        let serial: Vec<f32> = (0..n)
            .map(|i| parts.iter().skip(1).fold(parts[0][i], |s, p| s + p[i]))
            .collect();
        for threads in [1, 2, 3, 8] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let sum = pool.install(|| sum_parts(parts.clone())).expect("parts");
            let same = sum
                .iter()
                .zip(&serial)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{threads} threads");
        }
        assert!(sum_parts::<f32>(Vec::new()).is_none());
    }
}
