//! The lowest Overall EPE RAFT-small can reach on the synthetic chairs, whatever it learns:
//! RAFT-small predicts flow on the 1/8 grid and upsamples it with `upflow8` (bilinear,
//! `align_corners = True`, times 8), so motion boundaries inside a cell are always blurred.
//! For each pair this finds the 1/8 flow whose upsampling is closest to the true flow (least
//! squares, per channel; the upsampling is separable, `U f = R_y f R_xᵀ`) and scores it.
//!
//! `cargo run --release --example upsampling_floor -- HEIGHT WIDTH PAIRS SEED` (defaults 192
//! 256 800 2023, the demo's data) prints, over the validation pairs of `focusflow synth chairs
//! --pairs PAIRS --seed SEED --val-fraction 0.05` (the demo's and the study's split), the mean
//! zero-flow EPE (the Overall EPE of predicting 0), the floor and their ratio.

use focusflow::data::synthetic::{split_flags, synth_pair, SynthConfig};
use ndarray::{Array2, Axis};

/// The `n_out x n_in` matrix of 1-D linear interpolation with `align_corners = True`.
fn interpolation(n_out: usize, n_in: usize) -> Array2<f64> {
    let mut r = Array2::zeros((n_out, n_in));
    for i in 0..n_out {
        let s = i as f64 * (n_in - 1) as f64 / (n_out - 1).max(1) as f64;
        let i0 = (s.floor() as usize).min(n_in - 1);
        let t = s - i0 as f64;
        r[[i, i0]] += 1.0 - t;
        r[[i, (i0 + 1).min(n_in - 1)]] += t;
    }
    r
}

/// The least-squares left inverse `(RᵀR)⁻¹ Rᵀ` of a full-column-rank `r`, by Gauss-Jordan
/// elimination (`RᵀR` is symmetric positive definite, so no pivoting is needed).
fn left_inverse(r: &Array2<f64>) -> Array2<f64> {
    let n = r.ncols();
    let mut a = r.t().dot(r);
    let mut b = r.t().to_owned();
    for c in 0..n {
        let p = a[[c, c]];
        a.row_mut(c).mapv_inplace(|v| v / p);
        b.row_mut(c).mapv_inplace(|v| v / p);
        for row in (0..n).filter(|&row| row != c) {
            let f = a[[row, c]];
            let (ac, bc) = (a.row(c).to_owned(), b.row(c).to_owned());
            a.row_mut(row).scaled_add(-f, &ac);
            b.row_mut(row).scaled_add(-f, &bc);
        }
    }
    b
}

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|s| {
            s.parse()
                .expect("arguments: HEIGHT WIDTH PAIRS SEED (integers)")
        })
        .collect();
    let arg = |i: usize, default: u64| args.get(i).copied().unwrap_or(default);
    let (h, w) = (arg(0, 192) as usize, arg(1, 256) as usize);
    let (pairs, seed) = (arg(2, 800) as usize, arg(3, 2023));
    assert!(
        h % 8 == 0 && w % 8 == 0 && h >= 16 && w >= 16,
        "sizes: multiples of 8, >= 16"
    );
    let split = split_flags(&SynthConfig {
        pairs,
        height: h,
        width: w,
        seed,
        val_fraction: 0.05,
    });
    let val: Vec<usize> = (0..pairs).filter(|&i| split[i] == 2).collect();
    let (ry, rx) = (interpolation(h, h / 8), interpolation(w, w / 8));
    let (ly, lx) = (left_inverse(&ry), left_inverse(&rx));
    let (mut zero, mut floor) = (0.0, 0.0);
    for &index in &val {
        let (_, _, flow) = synth_pair(h, w, seed, index);
        let truth: Vec<Array2<f64>> = (0..2)
            .map(|c| flow.index_axis(Axis(2), c).mapv(f64::from))
            .collect();
        let best: Vec<Array2<f64>> = truth
            .iter()
            .map(|g| ry.dot(&ly.dot(g).dot(&lx.t())).dot(&rx.t()))
            .collect();
        let n = (h * w) as f64;
        let norm = |u: f64, v: f64| (u * u + v * v).sqrt();
        zero += ndarray::Zip::from(&truth[0])
            .and(&truth[1])
            .fold(0.0, |s, &u, &v| s + norm(u, v))
            / n;
        floor += ndarray::Zip::from(&truth[0])
            .and(&truth[1])
            .and(&best[0])
            .and(&best[1])
            .fold(0.0, |s, &u, &v, &bu, &bv| s + norm(u - bu, v - bv))
            / n;
    }
    let n = val.len() as f64;
    let (zero, floor) = (zero / n, floor / n);
    println!(
        "{h}x{w}, the {} validation pairs of {pairs} of seed {seed}: zero-flow EPE {zero:.3}, \
         floor {floor:.3} ({:.3} x zero flow)",
        val.len(),
        floor / zero
    );
}
