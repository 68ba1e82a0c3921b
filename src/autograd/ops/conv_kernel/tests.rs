use super::*;
use crate::autograd::gradcheck::random_input;

fn rand(len: usize, seed: u64) -> Vec<f32> {
    let v = random_input(&[len], seed).into_raw_vec_and_offset().0;
    v.into_iter().map(|x: f64| x as f32).collect()
}

/// The kernels this CPU runs, the default one first.
fn paths() -> Vec<Path> {
    let all = [Path::Avx512, Path::Avx2];
    all.into_iter().filter(|p| p.supported()).collect()
}

/// A product of three taps with padded strides, and a destination's starting values.
struct Case {
    m: usize,
    n: usize,
    k: usize,
    a_ks: usize,
    b_ns: usize,
    taps: [(usize, usize); 3],
    a: Vec<f32>,
    b: Vec<f32>,
    start: Vec<f32>,
}

/// `m x n x k` on every tile shape of both kernels. Last row tiles of 1-4 AVX-512 registers,
/// full (16, 208; 32; 48; 64) and masked (1, 8, 9, 130; 23, 24, 29; 37, 40, 100; 50); of one
/// and two AVX2 registers, full (8, 24, 40; 16, 32, 64) and masked (1, 23, 37, 50; 9, 29);
/// last column tiles of 1-6 columns. `A`'s values are scaled by `2^-20..2^20` if `wide` (large
/// cancellations, so that any other summation order would show in the bits).
fn cases(wide: bool) -> Vec<Case> {
    let shapes = [
        (64, 6, 9),
        (208, 96, 17),
        (50, 11, 3),
        (1, 1, 1),
        (130, 13, 40),
        (8, 5, 4),
        (9, 1, 3),
        (16, 7, 2),
        (23, 6, 6),
        (24, 12, 5),
        (32, 4, 3),
        (48, 3, 2),
        (40, 8, 3),
        (100, 9, 5),
        (37, 10, 2),
        (29, 2, 4),
    ];
    let case = |(s, (m, n, k)): (usize, (usize, usize, usize))| {
        let (a_ks, b_ns) = (m + 3, k + 2);
        let taps = [(0, 0), (5, 7 * b_ns), (a_ks + 1, 1)];
        let mut a = rand(taps[2].0 + k * a_ks + m, 3 * s as u64);
        if wide {
            let scale = |i: usize| 2f32.powi((i % 41) as i32 - 20);
            a.iter_mut().enumerate().for_each(|(i, x)| *x *= scale(i));
        }
        let b = rand(taps[1].1 + n * b_ns + k, 3 * s as u64 + 1);
        let start = rand(m * n * 3, 3 * s as u64 + 2);
        #[rustfmt::skip]
        let c = Case { m, n, k, a_ks, b_ns, taps, a, b, start };
        c
    };
    shapes.into_iter().enumerate().map(case).collect()
}

/// The destination layouts: contiguous rows (`rs` 1, the forward) and strided ones (the
/// weight gradient into PyTorch's layout), each overwritten and accumulated.
fn layouts(c: &Case) -> Vec<(usize, usize, bool)> {
    let strides = [(1, c.m + 1), (c.n * 3, 2)];
    let both = |(rs, cs)| [false, true].map(|accumulate| (rs, cs, accumulate));
    strides.into_iter().flat_map(both).collect()
}

impl Case {
    /// The product on `path` into a copy of `start` with element `(i, j)` at `i rs + j cs`.
    fn run(&self, path: Path, (rs, cs, accumulate): (usize, usize, bool)) -> Vec<f32> {
        let p = Product {
            m: self.m,
            n: self.n,
            k: self.k,
            a: self.a.as_ptr(),
            a_ks: self.a_ks,
            b: self.b.as_ptr(),
            b_ns: self.b_ns,
            taps: &self.taps,
        };
        let mut c = self.start.clone();
        let dst = Dst {
            ptr: c.as_mut_ptr(),
            rs,
            cs,
            accumulate,
        };
        // SAFETY: the operands hold every tap's elements (sized in `cases`), `c` holds
        // (m - 1) rs + (n - 1) cs + 1 <= 3 m n elements and nothing else uses it; `path` is
        // one of `paths()`, and `run_on` asserts that.
        unsafe { run_on(path, &p, dst) };
        c
    }
}

/// Each kernel the CPU has against plain loops in f64, on every case and layout; nothing
/// outside the `m x n` elements is written.
#[test]
fn matches_plain_loops() {
    assert!(!available::<f64>());
    if paths().is_empty() {
        eprintln!("conv kernel: neither AVX-512F nor AVX2 + FMA here, nothing to compare");
    }
    for path in paths() {
        for (s, c) in cases(false).iter().enumerate() {
            let (m, n, k) = (c.m, c.n, c.k);
            for layout in layouts(c) {
                let (rs, cs, accumulate) = layout;
                let got = c.run(path, layout);
                for i in 0..m {
                    for j in 0..n {
                        let mut want = match accumulate {
                            true => c.start[i * rs + j * cs] as f64,
                            false => 0.0,
                        };
                        let mut mag = want.abs();
                        for &(ao, bo) in &c.taps {
                            for l in 0..k {
                                let a = c.a[ao + l * c.a_ks + i] as f64;
                                let t = a * c.b[bo + j * c.b_ns + l] as f64;
                                want += t;
                                mag += t.abs();
                            }
                        }
                        let g = got[i * rs + j * cs] as f64;
                        assert!(
                            (g - want).abs() <= 1e-6 * mag.max(1e-30),
                            "{path:?} case {s} {layout:?} ({i}, {j}): {g} vs {want}"
                        );
                    }
                }
                let mut inside = vec![false; got.len()];
                (0..m).for_each(|i| (0..n).for_each(|j| inside[i * rs + j * cs] = true));
                for (e, (&g, &was)) in got.iter().zip(&c.start).enumerate() {
                    let ok = inside[e] || g.to_bits() == was.to_bits();
                    assert!(ok, "{path:?} case {s} {layout:?}: element {e} written");
                }
            }
        }
    }
}

/// The AVX2 kernel gives the AVX-512 kernel's results bit for bit (the module doc's promise),
/// on every case and layout, with `A` of ordinary and of widely spread magnitudes.
#[test]
fn avx2_equals_avx512_bit_for_bit() {
    if !(Path::Avx512.supported() && Path::Avx2.supported()) {
        eprintln!("conv kernel: this CPU lacks AVX-512F or AVX2 + FMA, nothing to compare");
        return;
    }
    for wide in [false, true] {
        for (s, c) in cases(wide).iter().enumerate() {
            for layout in layouts(c) {
                let (x, y) = (c.run(Path::Avx512, layout), c.run(Path::Avx2, layout));
                for (e, (x, y)) in x.iter().zip(&y).enumerate() {
                    assert!(
                        x.to_bits() == y.to_bits(),
                        "case {s} (wide {wide}) {layout:?}: element {e}: {x:e} vs {y:e}"
                    );
                }
            }
        }
    }
}

/// `FOCUSFLOW_CONV_KERNEL`'s values (passed in, not set: the variable is process-wide),
/// against the CPU's features read here.
#[test]
fn choice_follows_cpu_and_setting() {
    #[cfg(target_arch = "x86_64")]
    let (avx512, avx2) = (
        std::arch::is_x86_feature_detected!("avx512f"),
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
    );
    #[cfg(not(target_arch = "x86_64"))]
    let (avx512, avx2) = (false, false);
    let best = match (avx512, avx2) {
        (true, _) => Some(Path::Avx512),
        (false, true) => Some(Path::Avx2),
        (false, false) => None,
    };
    assert_eq!(choose(None), best);
    assert_eq!(choose(Some("gemm-crate")), None);
    assert_eq!(
        choose(Some("avx-2")),
        best,
        "unknown values keep the default"
    );
    let want_avx2 = if avx2 { Some(Path::Avx2) } else { best };
    assert_eq!(choose(Some("avx2")), want_avx2);
}
