//! The lowest EPE a RAFT can reach on the synthetic chairs whatever it learns, set by how it
//! upsamples its 1/8-resolution flow, over the whole frame and at ORB key points:
//!
//! - RAFT-small upsamples with `upflow8` (bilinear, `align_corners = True`, times 8), so motion
//!   boundaries inside a cell are always blurred. For each pair this finds the 1/8 flow whose
//!   upsampling is closest to the true flow (least squares, per channel; the upsampling is
//!   separable, `U f = R_y f R_xᵀ`) and scores it: the exact floor of that least-squares fit.
//! - Full RAFT upsamples convexly (`upsample_flow`: each pixel a learned convex combination of
//!   its coarse cell's 3x3 neighbourhood, zero-padded at the frame's edge). Its floor is at most
//!   the error of this choice: coarse flow = each 8x8 block's per-channel median, each pixel's
//!   flow = the point of its 9 neighbours' convex hull nearest its true flow (an upper bound:
//!   a network may find better coarse values).
//!
//! Key points are the ORB key points of frame 1 as `focusflow synth` writes their masks; the
//! key-point EPE is the mean of per-image means over images with a key point (the official
//! `mepe_list`), Overall EPE the mean over pixels.
//!
//! `cargo run --release --example upsampling_floor -- HEIGHT WIDTH PAIRS SEED` (defaults 192
//! 256 800 2023, the demo's data; `96 128 800 2023` is the study's) prints, over the
//! validation pairs of `focusflow synth chairs --pairs PAIRS --seed SEED --val-fraction 0.05`
//! (the demo's and the study's split), the zero-flow EPE (predicting 0) and both floors, with
//! their ratio to zero flow.

use focusflow::data::keypoints::detect::{detect_mask, Detector};
use focusflow::data::keypoints::gray::{GrayFormula, GrayMode};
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

/// The distance from `q` to the segment `a`-`b`.
fn segment_distance(q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((q[0] - a[0] - t * d[0]).powi(2) + (q[1] - a[1] - t * d[1]).powi(2)).sqrt()
}

/// Whether `q` lies in the triangle `a b c` (either orientation, edges included).
fn in_triangle(q: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> bool {
    let cross =
        |p: [f64; 2], r: [f64; 2]| (r[0] - p[0]) * (q[1] - p[1]) - (r[1] - p[1]) * (q[0] - p[0]);
    let (x, y, z) = (cross(a, b), cross(b, c), cross(c, a));
    (x >= 0.0 && y >= 0.0 && z >= 0.0) || (x <= 0.0 && y <= 0.0 && z <= 0.0)
}

/// The distance from `q` to the convex hull of `points`: 0 inside (a point of a planar hull
/// lies in a triangle of its points, Carathéodory), else the distance to the nearest segment
/// between two points (the hull's edges are among them, and every segment lies in the hull).
fn hull_distance(q: [f64; 2], points: &[[f64; 2]]) -> f64 {
    let n = points.len();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                if in_triangle(q, points[i], points[j], points[k]) {
                    return 0.0;
                }
            }
        }
    }
    let mut best = f64::INFINITY;
    for i in 0..n {
        for j in i..n {
            best = best.min(segment_distance(q, points[i], points[j]));
        }
    }
    best
}

/// The per-channel median of each 8x8 block of `truth` (`[u, v]`, each `h x w`).
fn block_medians(truth: &[Array2<f64>]) -> Vec<Array2<f64>> {
    let (h, w) = truth[0].dim();
    truth
        .iter()
        .map(|t| {
            Array2::from_shape_fn((h / 8, w / 8), |(i, j)| {
                let mut v: Vec<f64> = t
                    .slice(ndarray::s![8 * i..8 * i + 8, 8 * j..8 * j + 8])
                    .iter()
                    .copied()
                    .collect();
                v.sort_by(f64::total_cmp);
                (v[31] + v[32]) / 2.0
            })
        })
        .collect()
}

/// Per pixel, the distance from the true flow to the convex hull of its coarse cell's 3x3
/// neighbours' flows (zero outside the coarse grid, as `F.unfold(..., padding=1)` gives).
fn convex_errors(truth: &[Array2<f64>]) -> Array2<f64> {
    let (h, w) = truth[0].dim();
    let coarse = block_medians(truth);
    let (ch, cw) = (h / 8, w / 8);
    Array2::from_shape_fn((h, w), |(y, x)| {
        let (i, j) = (y / 8, x / 8);
        let mut points = Vec::with_capacity(9);
        for di in -1i64..=1 {
            for dj in -1i64..=1 {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                let inside = a >= 0 && b >= 0 && (a as usize) < ch && (b as usize) < cw;
                points.push(if inside {
                    let (a, b) = (a as usize, b as usize);
                    [coarse[0][[a, b]], coarse[1][[a, b]]]
                } else {
                    [0.0, 0.0]
                });
            }
        }
        hull_distance([truth[0][[y, x]], truth[1][[y, x]]], &points)
    })
}

/// Running means of one predictor: over pixels (Overall) and of per-image means at key points.
#[derive(Default)]
struct Score {
    overall: f64,
    keypoint: f64,
    images_with_points: usize,
}

impl Score {
    fn add(&mut self, errors: &Array2<f64>, mask: &Array2<u8>) {
        self.overall += errors.mean().unwrap_or(0.0);
        let at: Vec<f64> = errors
            .iter()
            .zip(mask.iter())
            .filter(|(_, &m)| m == 255)
            .map(|(&e, _)| e)
            .collect();
        if !at.is_empty() {
            self.keypoint += at.iter().sum::<f64>() / at.len() as f64;
            self.images_with_points += 1;
        }
    }

    fn means(&self, images: usize) -> (f64, f64) {
        (
            self.overall / images as f64,
            self.keypoint / self.images_with_points.max(1) as f64,
        )
    }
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
    let formula = GrayFormula::for_path(GrayMode::Imread, std::path::Path::new("frame.ppm"));
    let (mut zero, mut bilinear, mut convex) =
        (Score::default(), Score::default(), Score::default());
    for &index in &val {
        let (img1, _, flow) = synth_pair(h, w, seed, index);
        let mask = detect_mask(&img1, Detector::Orb, formula).expect("ORB on a synthetic frame");
        let truth: Vec<Array2<f64>> = (0..2)
            .map(|c| flow.index_axis(Axis(2), c).mapv(f64::from))
            .collect();
        let best: Vec<Array2<f64>> = truth
            .iter()
            .map(|g| ry.dot(&ly.dot(g).dot(&lx.t())).dot(&rx.t()))
            .collect();
        let norm = |u: f64, v: f64| (u * u + v * v).sqrt();
        let zero_errors = Array2::from_shape_fn((h, w), |p| norm(truth[0][p], truth[1][p]));
        let bilinear_errors = Array2::from_shape_fn((h, w), |p| {
            norm(truth[0][p] - best[0][p], truth[1][p] - best[1][p])
        });
        zero.add(&zero_errors, &mask);
        bilinear.add(&bilinear_errors, &mask);
        convex.add(&convex_errors(&truth), &mask);
    }
    let n = val.len();
    let (z, b, c) = (zero.means(n), bilinear.means(n), convex.means(n));
    println!(
        "{h}x{w}, the {n} validation pairs of {pairs} of seed {seed} ({} with ORB key points)",
        zero.images_with_points
    );
    println!("| predictor | Overall EPE | x zero flow | ORB EPE | x zero flow |");
    println!("|---|---|---|---|---|");
    println!("| zero flow | {:.3} | 1 | {:.3} | 1 |", z.0, z.1);
    for (name, s) in [
        ("best bilinear upsampling (RAFT-small's floor)", b),
        ("convex upsampling, upper bound of RAFT's floor", c),
    ] {
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} |",
            s.0,
            s.0 / z.0,
            s.1,
            s.1 / z.1
        );
    }
}
