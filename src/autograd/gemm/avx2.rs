//! An f32 GEMM with a packed right operand, for x86-64 CPUs with AVX2 and FMA but no
//! AVX-512, in the BLIS layout. Its one user is the implicit conv (`conv_implicit`), whose tap
//! weights are the right operand of every block's GEMM: packed once per call ([`pack_rhs`]).
//!
//! `C += A B` is cut into `KC`-deep slices of the inner dimension. `B`'s slices are packed into
//! `NR`-column panels (`[p][NR]`, zero-padded) and, per slice and `MC` rows of `A`, those rows
//! into `MR`-row panels (`[p][MR]`). The micro-kernel then multiplies one `MR x kc` panel of
//! `A` (kept in L1 while it runs over every panel of `B`) by one `kc x NR` panel of `B`
//! (streamed from L2) into an `MR x NR` block of `C` held in 12 registers: per step of `p`,
//! two 8-wide loads of `A`, six broadcasts of `B`, twelve FMAs.
//!
//! Measured (`focusflow bench ops`, this kernel and `FOCUSFLOW_GEMM=gemm-crate` in turns, on an
//! AVX2 EPYC): RAFT's 46x62 and 184x248 convs 1.19-1.21x faster than with the `gemm` crate,
//! the 12x16 ones level (0.95-1.10). Other products stay with the crate: with `B` packed per
//! product this kernel was no faster there. On AVX-512 CPUs the crate's 512-bit kernels are
//! faster and stay in use.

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

/// Floats after `B`'s packed panels that [`pack_b`]'s 8-wide row stores may overrun.
const B_SLACK: usize = 8 - NR;

/// Whether products of `m` rows and `n` columns are worth packing `B` for: a `B` of a few
/// columns fills few of a panel's `NR`, and packing costs `k n` however few rows use it.
/// Smaller ones ran faster in the `gemm` crate (measured on PWC-Net's convs: its 2-channel
/// flow heads and its 2x2..8x8 maps).
pub fn fits(m: usize, n: usize) -> bool {
    m >= 64 && n >= 2 * NR
}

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
    /// Each thread's buffer of packed `A` panels, kept between calls: a conv makes one GEMM
    /// per kernel tap and block.
    static A_PACK: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `B` (`k x n`) packed whole: its `KC`-deep slices one after another, each as [`pack_b`]
/// lays it out (`n` rounded up to `NR` columns), then the slack of its row stores.
///
/// # Safety
/// `b` must address `k x n` valid elements, and the CPU must have AVX2 and FMA.
pub unsafe fn pack_rhs(k: usize, n: usize, b: Strided<f32>) -> Vec<f32> {
    let n_pad = n.next_multiple_of(NR);
    let mut out = vec![0.0; k * n_pad + B_SLACK];
    for p0 in (0..k).step_by(KC) {
        let kc = KC.min(k - p0);
        // SAFETY: `b` addresses `k x n` valid elements and the CPU has AVX2 and FMA (this
        // function's contract); `out[p0 n_pad..]` holds this slice's `kc x n_pad` panels and
        // the slack after them (`pack_b` asserts it).
        unsafe { pack_b(b, p0, kc, n, &mut out[p0 * n_pad..]) };
    }
    out
}

/// A writable `C`: element `(i, j)` at `ptr + i * rs + j * cs`.
#[derive(Clone, Copy)]
struct Dst {
    ptr: *mut f32,
    rs: isize,
    cs: isize,
}

/// `dst = [dst +] lhs B` (`accumulate` or overwrite) for an `m x k` `lhs` and the `k x n`
/// `B` that [`pack_rhs`] packed into `rhs`; split over the rayon pool in bands of rows (a few
/// per thread) when `parallel`.
///
/// # Safety
/// As `gemm_strided`: every addressed element valid, `dst` writable, unaliased and untouched
/// by other threads; `rhs` from `pack_rhs(k, n, ..)`; and [`preferred`] must be true.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_packed(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: isize,
    dst_cs: isize,
    accumulate: bool,
    lhs: Strided<f32>,
    rhs: &[f32],
    parallel: bool,
) {
    assert!(
        rhs.len() >= k * n.next_multiple_of(NR),
        "gemm: B packed for another shape"
    );
    let dst = Dst {
        ptr: dst,
        rs: dst_rs,
        cs: dst_cs,
    };
    let threads = rayon::current_num_threads();
    if !parallel || threads < 2 {
        // SAFETY: this function's contract is `sequential`'s, for the whole product.
        return unsafe { sequential(m, n, k, dst, accumulate, lhs, rhs) };
    }
    let band = m.div_ceil(4 * threads).next_multiple_of(MR);
    let job = Shared((dst, lhs));
    (0..m.div_ceil(band)).into_par_iter().for_each(|b| {
        let (start, size) = (b * band, band.min(m - b * band));
        let (dst, lhs) = job.get();
        // SAFETY: bands write disjoint rows of dst; the caller's guarantees hold for each.
        unsafe {
            let dst = Dst {
                ptr: dst.ptr.offset(start as isize * dst.rs),
                ..dst
            };
            let lhs = Strided {
                ptr: lhs.ptr.offset(start as isize * lhs.rs),
                ..lhs
            };
            sequential(size, n, k, dst, accumulate, lhs, rhs);
        }
    });
}

/// Operands shared by the bands of [`gemm_packed`], which write disjoint parts of `C`.
struct Shared<T>(T);
// SAFETY: only for `gemm_packed`'s raw operands: the bands copy them out (`get`), read `A`
// and write disjoint row bands of `C`, and `gemm_packed` returns only after every band has.
unsafe impl Sync for Shared<(Dst, Strided<f32>)> {}

impl<T: Copy> Shared<T> {
    /// The operands (a method, so closures capture the whole `Sync` wrapper).
    fn get(&self) -> T {
        self.0
    }
}

/// The blocked product on the calling thread (see the module doc for the loop nest).
///
/// # Safety
/// As [`gemm_packed`] (`lhs` `m x k` and `dst` `m x n` valid, `dst` exclusive, `rhs` from
/// `pack_rhs(k, n, ..)`, AVX2 and FMA present).
unsafe fn sequential(
    m: usize,
    n: usize,
    k: usize,
    dst: Dst,
    accumulate: bool,
    lhs: Strided<f32>,
    rhs: &[f32],
) {
    // SAFETY: the contract above. `pack_a` reads rows i0..i0 + mc < m and columns
    // p0..p0 + kc <= k of `A` into `a_pack` (`MC KC` floats: `mc` rounded up to whole `MR`-row
    // panels still fits, `MC` being a multiple of `MR`); `macro_block` gets slice p0's panels of
    // `B` (`rhs[p0 n_pad..]`, `kc x n_pad`) and rows i0..i0 + mc of `dst`.
    unsafe {
        let n_pad = n.next_multiple_of(NR);
        A_PACK.with(|a_pack| {
            let a_pack = &mut *a_pack.borrow_mut();
            a_pack.resize(MC * KC, 0.0);
            for p0 in (0..k).step_by(KC) {
                let kc = KC.min(k - p0);
                for i0 in (0..m).step_by(MC) {
                    let mc = MC.min(m - i0);
                    pack_a(lhs, i0, mc, p0, kc, a_pack);
                    let add = accumulate || p0 > 0;
                    macro_block(mc, n, kc, a_pack, &rhs[p0 * n_pad..], dst, i0, add);
                }
            }
        });
    }
}

/// Every micro-tile of the `mc x n` block of `C` at row `i0`, from packed panels.
///
/// # Safety
/// `a_pack` holds `mc` rows of `A` as `MR x kc` panels (`pack_a`), `b_pack` `n` columns of `B`
/// as `kc x NR` panels (`pack_b`), rows `i0..i0 + mc` and columns `0..n` of `dst` are valid and
/// exclusive, and the CPU has AVX2 and FMA.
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
    // SAFETY: the contract above. `a` and `b` are the starts of whole panels, which
    // `micro_kernel` reads `kc` steps of; `c` is element (i0 + ir, jr) of `dst`. The direct call
    // writes the `MR x NR` tile at row stride 1 (both checked full), the edge branch only the
    // tile's `rows x cols` valid elements; `scratch` is `MR x NR` at column stride `MR`.
    unsafe {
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
}

/// `C[0..MR, 0..NR] (+)= A_panel B_panel` with `C`'s columns `ldc` apart.
///
/// # Safety
/// `a` addresses `kc MR` floats, `b` `kc NR`, `c` `NR` columns of `MR` contiguous floats
/// (`ldc` apart, exclusive); the CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn micro_kernel(
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    ldc: isize,
    add: bool,
) {
    // SAFETY: the contract above: step `p` loads floats `p MR .. p MR + 16` of `a`
    // and `p NR + j`, `j < NR`, of `b`; column `j` loads and stores floats `j ldc .. j ldc + 16` of
    // `c`; AVX2 and FMA are enabled on this function.
    unsafe {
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
}

/// Packs rows `i0..i0 + mc`, columns `p0..p0 + kc` of `A` into `MR`-row panels
/// `out[panel][p][r]`, the last panel's missing rows zero.
///
/// # Safety
/// `a` addresses those rows and columns; the CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_a(a: Strided<f32>, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]) {
    assert!(
        out.len() >= mc.div_ceil(MR) * MR * kc,
        "pack_a: buffer too small"
    );
    // SAFETY: `a` addresses rows i0..i0 + mc and columns p0..p0 + kc (the contract); with
    // `rs == 1` column p's rows are `mc` contiguous floats. Each 16-wide store goes to panel q,
    // row p of `out`, inside it by the assert above.
    unsafe {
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
}

/// Packs rows `p0..p0 + kc` of `B` (all `n` columns) into `NR`-column panels
/// `out[panel][p][c]`, the last panel's missing columns zero.
///
/// # Safety
/// `b` addresses those rows and columns; the CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_b(b: Strided<f32>, p0: usize, kc: usize, n: usize, out: &mut [f32]) {
    assert!(out.len() >= n.next_multiple_of(NR) * kc + B_SLACK);
    // Panel q's writes are rows `p < kc` of `NR` floats, or 8 for the transposed stores, whose
    // 2 extra land on a later row (written after) or on the `B_SLACK` after the last panel.
    // SAFETY: `b` addresses rows p0..p0 + kc of its `n` columns (the contract; with `rs == 1`
    // a column's rows are contiguous, so the 8-wide loads at `p + 8 <= kc` stay in it), and the
    // writes above stay inside `out` by the assert.
    unsafe {
        for q in 0..n.div_ceil(NR) {
            let cols = NR.min(n - q * NR);
            let panel = out.as_mut_ptr().add(q * kc * NR);
            // The panel's columns, each read along p: NR sequential streams for a column-major
            // B (a conv's tap weights), one contiguous row of NR for a row-major one.
            let col = |c: usize| {
                b.ptr
                    .offset(p0 as isize * b.rs + (q * NR + c) as isize * b.cs)
            };
            if cols == NR && b.rs == 1 {
                // Contiguous columns: 8 rows at a time as an 8x8 transpose (columns 6 and 7
                // zero), each row stored 8 wide at its place; the 2 extra floats land on the
                // next row's start (rewritten next) or on the slack after the last panel.
                let src: [*const f32; NR] = std::array::from_fn(col);
                let mut p = 0;
                while p + 8 <= kc {
                    let rows =
                        transpose_6x8(std::array::from_fn(|c| _mm256_loadu_ps(src[c].add(p))));
                    for (i, row) in rows.into_iter().enumerate() {
                        _mm256_storeu_ps(panel.add((p + i) * NR), row);
                    }
                    p += 8;
                }
                for p in p..kc {
                    for (c, s) in src.iter().enumerate() {
                        *panel.add(p * NR + c) = *s.add(p);
                    }
                }
            } else if cols == NR {
                let src: [*const f32; NR] = std::array::from_fn(col);
                for p in 0..kc {
                    let row = panel.add(p * NR);
                    for (c, s) in src.iter().enumerate() {
                        *row.add(c) = *s.offset(p as isize * b.rs);
                    }
                }
            } else {
                for p in 0..kc {
                    let row = panel.add(p * NR);
                    for c in 0..NR {
                        *row.add(c) = if c < cols {
                            *col(c).offset(p as isize * b.rs)
                        } else {
                            0.0
                        };
                    }
                }
            }
        }
    }
}

/// Rows `0..8` of the 8 x 6 matrix whose columns are `cols`, each as 8 lanes (the last two 0).
#[target_feature(enable = "avx2,fma")]
unsafe fn transpose_6x8(cols: [__m256; NR]) -> [__m256; 8] {
    let [r0, r1, r2, r3, r4, r5] = cols;
    let (r6, r7) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpackhi_ps(r0, r1));
    let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
    let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
    let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

#[cfg(test)]
#[path = "avx2_tests.rs"]
mod tests;
