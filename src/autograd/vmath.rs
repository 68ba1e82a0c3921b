//! `exp`, `tanh` and `sigmoid` over f32 slices, written so that the compiler vectorizes them.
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
//! Error against f64, over every 97th f32 bit pattern in `[-88, 88]` (`exp`), `[-30, 30]`
//! (`tanh`) and `[-120, 120]` (`sigmoid`): 1.2, 2.6 and 2.7 ulp at most (the tests assert
//! 2, 3 and 3). f64 tensors keep the exact std functions (the gradient checks run in f64).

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

/// `out[i] = f(x[i])`, compiled for AVX2 when the CPU has it.
fn map_into(x: &[f32], out: &mut [f32], f: impl Fn(f32) -> f32 + Copy) {
    assert_eq!(x.len(), out.len(), "vmath: input and output lengths differ");
    #[inline(always)]
    fn body(x: &[f32], out: &mut [f32], f: impl Fn(f32) -> f32) {
        for (o, &v) in out.iter_mut().zip(x) {
            *o = f(v);
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn body_avx2(x: &[f32], out: &mut [f32], f: impl Fn(f32) -> f32) {
        body(x, out, f)
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { body_avx2(x, out, f) };
    }
    body(x, out, f)
}

/// `out[i] = exp(x[i])`.
pub fn exp_into(x: &[f32], out: &mut [f32]) {
    map_into(x, out, exp)
}

/// `out[i] = tanh(x[i])`.
pub fn tanh_into(x: &[f32], out: &mut [f32]) {
    map_into(x, out, tanh)
}

/// `out[i] = sigmoid(x[i])`.
pub fn sigmoid_into(x: &[f32], out: &mut [f32]) {
    map_into(x, out, sigmoid)
}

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
