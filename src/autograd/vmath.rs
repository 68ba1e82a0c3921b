//! `exp`, `tanh`, `sigmoid` and GELU over f32 slices, written so that the compiler vectorizes
//! them.
//!
//! libm's scalar `tanhf` and `expf` took about 5% of a RAFT forward (the GRU's gates). Here
//! all three are built on one `exp` made of `+`, `*`, `/`, selects and integer shifts
//! only, with no branch and no call. The loops over slices then vectorize: 4 lanes with the
//! baseline SSE2, 8 with AVX2, chosen at run time.
//!
//! - `exp(y)`: `y = n ln2 + r` with `|r| <= ln2 / 2` (Cody-Waite: `ln2` split into a short
//!   high part, so `n * LN2_HI` is exact, and a low part), then
//!   `exp(y) = 2^n exp(r)` with `exp(r)` by its Taylor series to `r^7` (truncation below
//!   `6e-9`), and `2^n` built in the exponent bits, as two factors so that results down in
//!   the subnormals come out right.
//! - `tanh(x) = -m / (2 + m)` with `m = expm1(-2|x|)`, and the sign of `x`. `expm1` is its
//!   Taylor series to `y^10` for `|y| < ln2` (no cancellation near 0), and `exp(y) - 1`
//!   beyond (there `exp(y) <= 1/2`, so the subtraction loses nothing).
//! - `sigmoid(x) = 1 / (1 + e)` for `x >= 0` and `e / (1 + e)` for `x < 0`, with
//!   `e = exp(-|x|)`, so `e` never overflows.
//!
//! - `erf(x)`, for exact GELU: for `|x| < 1` its Taylor series to `x^21` (truncation below
//!   `2e-9` relative), beyond `1 - exp(-x^2) h(|x|)` with `h(a) = exp(a^2) erfc(a)` (smooth,
//!   0.43 down to 0.14 on `[1, 4]`) by a degree-11 polynomial in `a - 2.5`, fitted to
//!   `h` at Chebyshev nodes on `[1, 4]` (relative error `4e-8`; `erfc` is at most 0.16
//!   there, so this adds under `7e-9` to `erf`). `erf(4)` is 1 in f32, so `|x|` is clamped
//!   to 4. GELU and its derivative are then `x (1 + erf(x / sqrt 2)) / 2` and that
//!   `+ x exp(-x^2 / 2) / sqrt(2 pi)`, PyTorch's formulas; libm's scalar `erff` and `expf`
//!   were 5.6% of a FlowFormer training step.
//!
//! Error against f64, over every 97th f32 bit pattern in `[-88, 88]` (`exp`), `[-30, 30]`
//! (`tanh`), `[-120, 120]` (`sigmoid`) and `[-6, 6]` (`erf`): 1.2, 2.6, 2.7 and 2.6 ulp at
//! most (the tests assert 2, 3, 3 and 3). f64 tensors keep the exact std and libm functions
//! (the gradient checks run in f64).

/// `1.5 * 2^23`: adding it rounds an f32 of magnitude below `2^22` to an integer, which
/// then sits in the low mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;
const LOG2_E: f32 = std::f32::consts::LOG2_E;
/// `ln 2 = LN2_HI + LN2_LO`; `LN2_HI` has 9 significant bits, so `n * LN2_HI` is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `c[0] + v (c[1] + v (c[2] + ...))`, innermost first (Horner's scheme); with a constant
/// `c` the loop unrolls. (Written out as nested brackets, these polynomials took rustfmt over
/// 30 s.)
#[inline(always)]
fn horner<const N: usize>(v: f32, c: &[f32; N]) -> f32 {
    let (last, rest) = c.split_last().expect("a polynomial has a coefficient");
    rest.iter().rev().fold(*last, |acc, &ci| ci + v * acc)
}

/// `exp(r) = sum r^k / k!` for `k = 0..=7`.
const EXP_TAYLOR: [f32; 8] = [
    1.0,
    1.0,
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
];

/// `expm1(y) / y = sum y^k / (k + 1)!` for `k = 0..=9`.
const EXPM1_OVER_Y: [f32; 10] = [
    1.0,
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
];

/// `erf(x) / x = 2 / sqrt(pi) sum (-1)^k x^(2k) / (k! (2k + 1))` for `k = 0..=10`, in `x^2`.
const ERF_TAYLOR: [f32; 11] = [
    std::f32::consts::FRAC_2_SQRT_PI,
    -0.376_126_38,
    0.112_837_92,
    -0.026_866_172,
    0.005_223_978,
    -8.548_327e-4,
    1.205_533_26e-4,
    -1.492_565e-5,
    1.646_211_4e-6,
    -1.636_584_4e-7,
    1.480_719_3e-8,
];

/// `exp(a^2) erfc(a)` on `[1, 4]` as a polynomial in `a - 2.5` (least squares at 20000
/// Chebyshev nodes, degree 11; `scripts/fit_erfc.py` made it).
const ERFC_SCALED: [f32; 12] = [
    0.210_806_35,
    -0.074_347_34,
    0.024_938_203,
    -0.008_001_696,
    0.002_465_982_5,
    -7.331_467_4e-4,
    2.129_720_8e-4,
    -5.952_952_8e-5,
    1.435_366_3e-5,
    -3.744_433_3e-6,
    1.671_801_8e-6,
    -4.269_337e-7,
];

/// `(exp(r), n)` with `exp(y) = exp(r) * 2^n`, for `|y * log2(e)| <= 150`.
#[inline(always)]
fn exp_parts(y: f32) -> (f32, i32) {
    let t = y * LOG2_E + ROUND_MAGIC;
    let n_f = t - ROUND_MAGIC;
    let n = t.to_bits() as i32 - ROUND_MAGIC.to_bits() as i32;
    let r = (y - n_f * LN2_HI) - n_f * LN2_LO;
    let p = horner(r, &EXP_TAYLOR);
    (p, n)
}

/// `2^k` for `-126 <= k <= 127`.
#[inline(always)]
fn pow2(k: i32) -> f32 {
    f32::from_bits(((k + 127) as u32) << 23)
}

/// `exp(x)` (see the module doc for the method and its error).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // Below -104 the result is under the smallest subnormal, above 89 it overflows (so the
    // clamp changes nothing); NaN is handled at the end.
    let (p, n) = exp_parts(x.clamp(-104.0, 89.0));
    let half = n >> 1;
    let e = p * pow2(half) * pow2(n - half);
    if x.is_nan() {
        x
    } else {
        e
    }
}

/// `tanh(x)` (see the module doc for the method and its error).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    // tanh(20) is 1 in f32; the clamp keeps 2^n normal. NaN is handled at the end.
    let a = x.abs().min(20.0);
    let y = -2.0 * a;
    let series = y * horner(y, &EXPM1_OVER_Y);
    let (p, n) = exp_parts(y);
    let m = if a < 0.5 * std::f32::consts::LN_2 {
        series
    } else {
        p * pow2(n) - 1.0
    };
    let t = (-m / (2.0 + m)).copysign(x);
    if x.is_nan() {
        x
    } else {
        t
    }
}

/// `1 / (1 + exp(-x))` (see the module doc for the method and its error).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    let e = exp(-x.abs());
    let s = 1.0 / (1.0 + e);
    let out = if x >= 0.0 { s } else { e * s };
    if x.is_nan() {
        x
    } else {
        out
    }
}

/// `erf(x)` (see the module doc for the method and its error).
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let a = x.abs().min(4.0);
    let s = a * a;
    let series = a * horner(s, &ERF_TAYLOR);
    let tail = 1.0 - exp(-s) * horner(a - 2.5, &ERFC_SCALED);
    let r = if a < 1.0 { series } else { tail }.copysign(x);
    if x.is_nan() {
        x
    } else {
        r
    }
}

/// `1 / sqrt(2 pi)`.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// Exact GELU, `x (1 + erf(x / sqrt 2)) / 2`.
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    x * 0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// `g` times GELU's derivative at `x`, `(1 + erf(x / sqrt 2)) / 2 + x exp(-x^2 / 2) / sqrt(2 pi)`.
#[inline(always)]
pub fn gelu_grad(x: f32, g: f32) -> f32 {
    let cdf = 0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2));
    g * (cdf + x * INV_SQRT_2PI * exp(-0.5 * x * x))
}

/// `pub fn $name(x, out)`: `out[i] = $f(x[i])`, the loop compiled for AVX2 when the CPU has
/// it. A macro, not a function generic over `impl Fn`: passed as a value, `gelu_grad` was
/// called through the `Fn` shim, which LLVM did not inline, so its loop stayed scalar (11% of
/// a FlowFormer training step's samples, GELU's backward 9x its forward).
macro_rules! slice_map {
    ($(#[$doc:meta])* $vis:vis fn $name:ident = $f:ident) => {
        $(#[$doc])*
        $vis fn $name(x: &[f32], out: &mut [f32]) {
            assert_eq!(x.len(), out.len(), "vmath: input and output lengths differ");
            #[inline(always)]
            fn body(x: &[f32], out: &mut [f32]) {
                for (o, &v) in out.iter_mut().zip(x) {
                    *o = $f(v);
                }
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn body_avx2(x: &[f32], out: &mut [f32]) {
                body(x, out)
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { body_avx2(x, out) };
            }
            body(x, out)
        }
    };
}

/// As [`slice_map`], for `out[i] = $f(a[i], b[i])`.
macro_rules! slice_map2 {
    ($(#[$doc:meta])* $vis:vis fn $name:ident = $f:ident) => {
        $(#[$doc])*
        $vis fn $name(a: &[f32], b: &[f32], out: &mut [f32]) {
            assert!(
                a.len() == out.len() && b.len() == out.len(),
                "vmath: input and output lengths differ"
            );
            #[inline(always)]
            fn body(a: &[f32], b: &[f32], out: &mut [f32]) {
                for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                    *o = $f(x, y);
                }
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn body_avx2(a: &[f32], b: &[f32], out: &mut [f32]) {
                body(a, b, out)
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { body_avx2(a, b, out) };
            }
            body(a, b, out)
        }
    };
}

slice_map!(
    /// `out[i] = gelu(x[i])`.
    pub fn gelu_into = gelu
);
slice_map2!(
    /// `out[i] = g[i] gelu'(x[i])`.
    pub fn gelu_grad_into = gelu_grad
);
slice_map!(
    /// `out[i] = exp(x[i])`.
    pub fn exp_into = exp
);
slice_map!(
    /// `out[i] = tanh(x[i])`.
    pub fn tanh_into = tanh
);
slice_map!(
    /// `out[i] = sigmoid(x[i])`.
    pub fn sigmoid_into = sigmoid
);
#[cfg(test)]
slice_map!(
    /// `out[i] = erf(x[i])`, for the tests.
    fn erf_into = erf
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between an f32 and the exact (f64) value.
    fn ulps(got: f32, exact: f64) -> f64 {
        let e = exact as f32;
        let ulp = (f32::from_bits(e.abs().to_bits() + 1) - e.abs()) as f64;
        (got as f64 - exact).abs() / ulp.max(f64::from(f32::from_bits(1)))
    }

    /// Every 97th f32 bit pattern in `[-hi, hi]`, plus values around 0 and the series'
    /// switch points.
    fn grid(hi: f32) -> Vec<f32> {
        let mut xs: Vec<f32> = (0..hi.to_bits())
            .step_by(97)
            .map(f32::from_bits)
            .flat_map(|v| [v, -v])
            .collect();
        xs.extend([
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            1e-30,
            -1e-7,
            0.3465,
            0.3466,
            0.3467,
        ]);
        xs
    }

    /// The largest error of `f` (a slice function) over `xs`, in ulp of the exact value.
    fn max_ulps(f: fn(&[f32], &mut [f32]), exact: fn(f64) -> f64, xs: &[f32]) -> f64 {
        let mut out = vec![0.0; xs.len()];
        f(xs, &mut out);
        xs.iter()
            .zip(&out)
            .map(|(&x, &y)| ulps(y, exact(x as f64)))
            .fold(0.0, f64::max)
    }

    #[test]
    fn exp_is_within_2_ulp() {
        let worst = max_ulps(exp_into, f64::exp, &grid(88.0));
        assert!(worst <= 2.0, "exp: {worst} ulp");
        // Results in the subnormals: rounded once, to their coarser grid.
        let tiny: Vec<f32> = (0..2000).map(|i| -87.5 - i as f32 * 0.0081).collect();
        let worst = max_ulps(exp_into, f64::exp, &tiny);
        assert!(worst <= 1.0, "exp into the subnormals: {worst} ulp");
    }

    #[test]
    fn tanh_is_within_3_ulp() {
        let worst = max_ulps(tanh_into, f64::tanh, &grid(30.0));
        assert!(worst <= 3.0, "tanh: {worst} ulp");
    }

    #[test]
    fn sigmoid_is_within_3_ulp() {
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let worst = max_ulps(sigmoid_into, sig, &grid(120.0));
        assert!(worst <= 3.0, "sigmoid: {worst} ulp");
    }

    #[test]
    fn erf_is_within_3_ulp() {
        let mut xs = grid(6.0);
        xs.extend((0..2001).map(|i| 0.99 + i as f32 * 1e-5));
        let worst = max_ulps(erf_into, libm::erf, &xs);
        assert!(worst <= 3.0, "erf: {worst} ulp");
        let mut out = [0.0; 3];
        erf_into(&[f32::INFINITY, f32::NEG_INFINITY, f32::NAN], &mut out);
        assert!(
            out[0] == 1.0 && out[1] == -1.0 && out[2].is_nan(),
            "{out:?}"
        );
    }

    /// GELU and its gradient against the f64 formulas: within 2 ulp of 1 times `max(1, |x|)`
    /// (the `1 + erf` cancels for negative `x`, in PyTorch's formula as here).
    #[test]
    fn gelu_and_its_gradient_follow_f64() {
        let xs: Vec<f32> = (-12_000..=12_000).map(|i| i as f32 * 1e-3).collect();
        let g: Vec<f32> = xs.iter().map(|x| 1.0 + 0.1 * x).collect();
        let (mut y, mut dy) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        gelu_into(&xs, &mut y);
        gelu_grad_into(&xs, &g, &mut dy);
        for ((&x, &g), (&y, &dy)) in xs.iter().zip(&g).zip(y.iter().zip(&dy)) {
            let x64 = f64::from(x);
            let cdf = 0.5 * (1.0 + libm::erf(x64 * std::f64::consts::FRAC_1_SQRT_2));
            let pdf = (-0.5 * x64 * x64).exp() / (2.0 * std::f64::consts::PI).sqrt();
            let bound = 2.0 * f64::from(f32::EPSILON) * x64.abs().max(1.0);
            assert!((f64::from(y) - x64 * cdf).abs() <= bound, "gelu({x}) = {y}");
            let want = f64::from(g) * (cdf + x64 * pdf);
            assert!((f64::from(dy) - want).abs() <= bound, "gelu'({x}) = {dy}");
        }
    }

    #[test]
    fn limits_and_nan() {
        let xs = [f32::INFINITY, f32::NEG_INFINITY, 1e30, -1e30, f32::NAN];
        let (mut e, mut t, mut s) = ([0.0; 5], [0.0; 5], [0.0; 5]);
        exp_into(&xs, &mut e);
        tanh_into(&xs, &mut t);
        sigmoid_into(&xs, &mut s);
        let inf = f32::INFINITY;
        assert_eq!(&e[..4], &[inf, 0.0, inf, 0.0]);
        assert_eq!(&t[..4], &[1.0, -1.0, 1.0, -1.0]);
        assert_eq!(&s[..4], &[1.0, 0.0, 1.0, 0.0]);
        assert!(e[4].is_nan() && t[4].is_nan() && s[4].is_nan());
        let mut near = [0.0; 3];
        exp_into(&[88.72, 88.73, -103.98], &mut near);
        assert!(
            near[0].is_finite() && near[1] == inf && near[2] == 0.0,
            "{near:?}"
        );
    }
}
