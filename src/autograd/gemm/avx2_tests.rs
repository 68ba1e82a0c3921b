//! The AVX2 kernel against a plain f64 product, on every layout and edge it handles.

use super::*;

/// A deterministic pseudo-random matrix in [-1, 1) stored with strides `(rs, cs)` in a buffer
/// of `len` elements (strides may leave gaps).
fn matrix(rows: usize, cols: usize, rs: usize, cs: usize, seed: u64) -> Vec<f32> {
    let len = (rows - 1) * rs + (cols - 1) * cs + 1;
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Strides of a `rows x cols` matrix: column-major, row-major or with gaps both ways.
fn strides(layout: usize, rows: usize, cols: usize) -> (usize, usize) {
    match layout {
        0 => (1, rows),
        1 => (cols, 1),
        _ => (2, 2 * rows + 3),
    }
}

/// One product (`B` packed by [`pack_rhs`]) checked element by element against f64, with a
/// tolerance scaled by `sum |a| |b|` (f32 rounding of a k-term dot product).
fn check(m: usize, n: usize, k: usize, layouts: [usize; 3], accumulate: bool, parallel: bool) {
    let (ars, acs) = strides(layouts[0], m, k);
    let (brs, bcs) = strides(layouts[1], k, n);
    let (crs, ccs) = strides(layouts[2], m, n);
    let a = matrix(m, k, ars, acs, 1);
    let b = matrix(k, n, brs, bcs, 2);
    let mut c = matrix(m, n, crs, ccs, 3);
    let c0 = c.clone();
    let lhs = Strided {
        ptr: a.as_ptr(),
        rs: ars as isize,
        cs: acs as isize,
    };
    let rhs = Strided {
        ptr: b.as_ptr(),
        rs: brs as isize,
        cs: bcs as isize,
    };
    let (rs, cs) = (crs as isize, ccs as isize);
    // SAFETY: the buffers hold every strided element; checked AVX2 + FMA by the caller.
    unsafe {
        let packed = pack_rhs(k, n, rhs);
        gemm_packed(
            m,
            n,
            k,
            c.as_mut_ptr(),
            rs,
            cs,
            accumulate,
            lhs,
            &packed,
            parallel,
        )
    };
    for i in 0..m {
        for j in 0..n {
            let (mut want, mut scale) = (0f64, 1f64);
            for p in 0..k {
                let x = a[i * ars + p * acs] as f64 * b[p * brs + j * bcs] as f64;
                want += x;
                scale += x.abs();
            }
            if accumulate {
                want += c0[i * crs + j * ccs] as f64;
            }
            let got = c[i * crs + j * ccs] as f64;
            assert!(
                (got - want).abs() <= 1e-6 * scale,
                "{m}x{n}x{k} {layouts:?} acc {accumulate} par {parallel}: C[{i},{j}] {got} vs {want}"
            );
        }
    }
}

fn cpu_has_it() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

#[test]
fn matches_f64_product_on_every_layout_and_edge() {
    if !cpu_has_it() {
        eprintln!("skipped: this CPU has no AVX2/FMA, the kernel is never used on it");
        return;
    }
    // Sizes around the micro-tile (16 x 6), the row block (96) and the depth slice (384).
    let shapes = [
        (1, 1, 1),
        (16, 6, 7),
        (17, 7, 3),
        (15, 5, 385),
        (97, 13, 40),
        (200, 50, 800),
    ];
    for (m, n, k) in shapes {
        for la in 0..3 {
            for lb in 0..3 {
                for lc in 0..3 {
                    check(m, n, k, [la, lb, lc], lc == 1, false);
                }
            }
        }
        check(m, n, k, [0, 0, 0], false, false);
    }
}

#[test]
fn parallel_bands_match() {
    if !cpu_has_it() {
        eprintln!("skipped: this CPU has no AVX2/FMA, the kernel is never used on it");
        return;
    }
    for (m, n, k) in [(1000, 20, 70), (20, 300, 70), (1000, 300, 9)] {
        for acc in [false, true] {
            check(m, n, k, [0, 0, 0], acc, true);
            check(m, n, k, [1, 1, 2], acc, true);
        }
    }
}
