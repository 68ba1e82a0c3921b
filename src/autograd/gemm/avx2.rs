//! An f32 GEMM for x86-64 CPUs with AVX2 and FMA but no AVX-512, in the BLIS layout.
//!
//! `C += A B` is cut into `KC`-deep slices of the inner dimension. Per slice, `B`'s rows are
//! packed into `NR`-column panels (`[p][NR]`, zero-padded) and, per `MC` rows of `A`, those
//! rows are packed into `MR`-row panels (`[p][MR]`). The micro-kernel then multiplies one
//! `MR x kc` panel of `A` (kept in L1 while it runs over every panel of `B`) by one `kc x NR`
//! panel of `B` (streamed from L2) into an `MR x NR` block of `C` held in 12 registers:
//! per step of `p`, two 8-wide loads of `A`, six broadcasts of `B`, twelve FMAs.
//!
//! `C`'s columns must be contiguous (`MR` rows are two vector stores); a row-major `C` is
//! handled as the transposed product `C^T = B^T A^T`, anything else through a scratch block.
//! Measured against the `gemm` crate on this project's conv GEMMs (one core, AVX2 EPYC,
//! interleaved runs): 79-83 against 65-74 GFLOP/s, the `KC`/`MC` below the best of a sweep.
//! On AVX-512 CPUs the `gemm` crate's 512-bit kernels are faster and stay in use.

use std::arch::x86_64::*;
use std::cell::RefCell;
use std::sync::OnceLock;

use rayon::prelude::*;

use super::Strided;

/// Rows of `C` per micro-kernel call: two AVX registers of f32.
const MR: usize = 16;
/// Columns of `C` per micro-kernel call (12 accumulators + 2 of `A` + 1 broadcast = 15 of the
/// 16 AVX registers).
const NR: usize = 6;
/// Depth of one packed slice: an `A` panel is `MR * KC * 4` = 24 KiB, inside L1 (32 KiB).
const KC: usize = 384;
/// Rows of `A` packed at a time (`MC * KC * 4` = 144 KiB, inside L2 with `B`'s slice).
const MC: usize = 96;

/// Whether this kernel is the f32 GEMM here: AVX2 and FMA present, AVX-512 absent.
pub fn preferred() -> bool {
    static PREFERRED: OnceLock<bool> = OnceLock::new();
    *PREFERRED.get_or_init(|| {
        is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("fma")
            && !is_x86_feature_detected!("avx512f")
    })
}

thread_local! {
    /// Each thread's packing buffers (`A` panels, `B` panels), kept between calls: a conv
    /// makes one GEMM per kernel tap and block.
    static PACKS: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// A writable `C`: element `(i, j)` at `ptr + i * rs + j * cs`.
#[derive(Clone, Copy)]
struct Dst {
    ptr: *mut f32,
    rs: isize,
    cs: isize,
}

/// `dst = [dst +] lhs rhs` (`accumulate` or overwrite) for `m x k` `lhs` and `k x n` `rhs`,
/// split over the rayon pool when `parallel`.
///
/// # Safety
/// As `gemm_strided`: every addressed element valid, `dst` writable, unaliased and untouched
/// by other threads; and [`preferred`] must be true (the CPU has AVX2 and FMA).
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: isize,
    dst_cs: isize,
    accumulate: bool,
    lhs: Strided<f32>,
    rhs: Strided<f32>,
    parallel: bool,
) {
    let dst = Dst {
        ptr: dst,
        rs: dst_rs,
        cs: dst_cs,
    };
    if dst_rs != 1 && dst_cs == 1 {
        // Row-major C: C^T = B^T A^T has contiguous columns.
        let t = |s: Strided<f32>| Strided {
            ptr: s.ptr,
            rs: s.cs,
            cs: s.rs,
        };
        let dst_t = Dst {
            rs: dst.cs,
            cs: dst.rs,
            ..dst
        };
        return split(n, m, k, dst_t, accumulate, t(rhs), t(lhs), parallel);
    }
    split(m, n, k, dst, accumulate, lhs, rhs, parallel)
}

/// Runs the product on one thread, or on the pool in bands of rows (or of columns when there
/// are too few rows), each band a sequential product of its own.
#[allow(clippy::too_many_arguments)]
unsafe fn split(
    m: usize,
    n: usize,
    k: usize,
    dst: Dst,
    accumulate: bool,
    lhs: Strided<f32>,
    rhs: Strided<f32>,
    parallel: bool,
) {
    let threads = rayon::current_num_threads();
    if !parallel || threads < 2 {
        return sequential(m, n, k, dst, accumulate, lhs, rhs);
    }
    // Bands a few per thread (for balance), whole micro-tiles wide.
    let (len, unit) = if m >= 4 * threads * MR {
        (m, MR)
    } else {
        (n, NR)
    };
    let band = len.div_ceil(4 * threads).next_multiple_of(unit);
    let dst_addr = dst.ptr as usize;
    let (lhs_addr, rhs_addr) = (lhs.ptr as usize, rhs.ptr as usize);
    (0..len.div_ceil(band)).into_par_iter().for_each(|b| {
        let (start, size) = (b * band, band.min(len - b * band));
        let (d, l, r) = (
            dst_addr as *mut f32,
            lhs_addr as *const f32,
            rhs_addr as *const f32,
        );
        // SAFETY: bands cover disjoint rows (or columns) of dst; the caller's guarantees hold
        // for every sub-block.
        unsafe {
            if len == m {
                let dst = Dst {
                    ptr: d.offset(start as isize * dst.rs),
                    ..dst
                };
                let lhs = Strided {
                    ptr: l.offset(start as isize * lhs.rs),
                    ..lhs
                };
                sequential(size, n, k, dst, accumulate, lhs, Strided { ptr: r, ..rhs });
            } else {
                let dst = Dst {
                    ptr: d.offset(start as isize * dst.cs),
                    ..dst
                };
                let rhs = Strided {
                    ptr: r.offset(start as isize * rhs.cs),
                    ..rhs
                };
                sequential(m, size, k, dst, accumulate, Strided { ptr: l, ..lhs }, rhs);
            }
        }
    });
}

/// The blocked product on the calling thread (see the module doc for the loop nest).
unsafe fn sequential(
    m: usize,
    n: usize,
    k: usize,
    dst: Dst,
    accumulate: bool,
    lhs: Strided<f32>,
    rhs: Strided<f32>,
) {
    PACKS.with(|packs| {
        let (a_pack, b_pack) = &mut *packs.borrow_mut();
        a_pack.resize(MC * KC, 0.0);
        b_pack.resize(n.next_multiple_of(NR) * KC, 0.0);
        for p0 in (0..k).step_by(KC) {
            let kc = KC.min(k - p0);
            pack_b(rhs, p0, kc, n, b_pack);
            for i0 in (0..m).step_by(MC) {
                let mc = MC.min(m - i0);
                pack_a(lhs, i0, mc, p0, kc, a_pack);
                let add = accumulate || p0 > 0;
                macro_block(mc, n, kc, a_pack, b_pack, dst, i0, add);
            }
        }
    });
}

/// Every micro-tile of the `mc x n` block of `C` at row `i0`, from packed panels.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
unsafe fn macro_block(
    mc: usize,
    n: usize,
    kc: usize,
    a_pack: &[f32],
    b_pack: &[f32],
    dst: Dst,
    i0: usize,
    add: bool,
) {
    let mut scratch = [0f32; MR * NR];
    for ir in (0..mc).step_by(MR) {
        let a = a_pack.as_ptr().add(ir * kc);
        let rows = MR.min(mc - ir);
        for jr in (0..n).step_by(NR) {
            let b = b_pack.as_ptr().add(jr * kc);
            let cols = NR.min(n - jr);
            let c = dst
                .ptr
                .offset((i0 + ir) as isize * dst.rs + jr as isize * dst.cs);
            if rows == MR && cols == NR && dst.rs == 1 {
                micro_kernel(kc, a, b, c, dst.cs, add);
            } else {
                // Edge tiles and strided C: compute into scratch, then add or copy the
                // valid part.
                micro_kernel(kc, a, b, scratch.as_mut_ptr(), MR as isize, false);
                for j in 0..cols {
                    for i in 0..rows {
                        let d = c.offset(i as isize * dst.rs + j as isize * dst.cs);
                        let v = scratch[j * MR + i];
                        *d = if add { *d + v } else { v };
                    }
                }
            }
        }
    }
}

/// `C[0..MR, 0..NR] (+)= A_panel B_panel` with `C`'s columns `ldc` apart.
#[target_feature(enable = "avx2,fma")]
unsafe fn micro_kernel(
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    ldc: isize,
    add: bool,
) {
    let mut acc = [[_mm256_setzero_ps(); 2]; NR];
    for p in 0..kc {
        let a0 = _mm256_loadu_ps(a.add(p * MR));
        let a1 = _mm256_loadu_ps(a.add(p * MR + 8));
        let bp = b.add(p * NR);
        for (j, acc) in acc.iter_mut().enumerate() {
            let bj = _mm256_broadcast_ss(&*bp.add(j));
            acc[0] = _mm256_fmadd_ps(a0, bj, acc[0]);
            acc[1] = _mm256_fmadd_ps(a1, bj, acc[1]);
        }
    }
    for (j, [lo, hi]) in acc.into_iter().enumerate() {
        let cj = c.offset(j as isize * ldc);
        let (lo, hi) = if add {
            (
                _mm256_add_ps(lo, _mm256_loadu_ps(cj)),
                _mm256_add_ps(hi, _mm256_loadu_ps(cj.add(8))),
            )
        } else {
            (lo, hi)
        };
        _mm256_storeu_ps(cj, lo);
        _mm256_storeu_ps(cj.add(8), hi);
    }
}

/// Packs rows `i0..i0 + mc`, columns `p0..p0 + kc` of `A` into `MR`-row panels
/// `out[panel][p][r]`, the last panel's missing rows zero.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_a(a: Strided<f32>, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]) {
    let at = |i: usize, p: usize| *a.ptr.offset(i as isize * a.rs + p as isize * a.cs);
    if a.rs == 1 {
        // Columns contiguous (im2col, implicit conv): MR-long runs copied as they are.
        for p in 0..kc {
            let col =
                std::slice::from_raw_parts(a.ptr.offset((p0 + p) as isize * a.cs).add(i0), mc);
            for (q, run) in col.chunks(MR).enumerate() {
                let o = out.as_mut_ptr().add((q * kc + p) * MR);
                if run.len() == MR {
                    _mm256_storeu_ps(o, _mm256_loadu_ps(run.as_ptr()));
                    _mm256_storeu_ps(o.add(8), _mm256_loadu_ps(run.as_ptr().add(8)));
                } else {
                    let o = std::slice::from_raw_parts_mut(o, MR);
                    o[..run.len()].copy_from_slice(run);
                    o[run.len()..].fill(0.0);
                }
            }
        }
        return;
    }
    for q in 0..mc.div_ceil(MR) {
        let rows = MR.min(mc - q * MR);
        let panel = &mut out[q * kc * MR..][..kc * MR];
        if rows < MR {
            panel.fill(0.0);
        }
        // Row by row, so that a row-major A is read along its rows.
        for r in 0..rows {
            for p in 0..kc {
                panel[p * MR + r] = at(i0 + q * MR + r, p0 + p);
            }
        }
    }
}

/// Packs rows `p0..p0 + kc` of `B` (all `n` columns) into `NR`-column panels
/// `out[panel][p][c]`, the last panel's missing columns zero.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_b(b: Strided<f32>, p0: usize, kc: usize, n: usize, out: &mut [f32]) {
    let at = |p: usize, j: usize| *b.ptr.offset(p as isize * b.rs + j as isize * b.cs);
    for q in 0..n.div_ceil(NR) {
        let cols = NR.min(n - q * NR);
        let panel = &mut out[q * kc * NR..][..kc * NR];
        if cols < NR {
            panel.fill(0.0);
        }
        if b.cs == 1 {
            // Row-major B: each row's NR columns are contiguous.
            for p in 0..kc {
                for c in 0..cols {
                    panel[p * NR + c] = at(p0 + p, q * NR + c);
                }
            }
        } else {
            // Column by column, so that a column-major B is read along its columns.
            for c in 0..cols {
                for p in 0..kc {
                    panel[p * NR + c] = at(p0 + p, q * NR + c);
                }
            }
        }
    }
}

#[cfg(test)]
#[path = "avx2_tests.rs"]
mod tests;
