//! Smoothing for noisy training curves: a centred moving mean.
//!
//! Point `i` becomes the mean of the finite values among points `i - h ..= i + h`, `h = window / 2`
//! (an even window is widened by one to stay centred); near the ends the window is cut to the
//! points that exist, so the curve keeps its length and does not lag the raw one the way an
//! exponential moving average does. Non-finite values are left out of every mean; a point whose
//! whole window is non-finite stays NaN.

/// The centred moving mean of `ys` over `window` points (see the module doc). `window <= 1`
/// returns the values unchanged.
pub fn moving_mean(ys: &[f64], window: usize) -> Vec<f64> {
    let h = window / 2;
    if h == 0 {
        return ys.to_vec();
    }
    // prefix sums of the finite values and of their count
    let mut sum = vec![0.0; ys.len() + 1];
    let mut cnt = vec![0usize; ys.len() + 1];
    for (i, &y) in ys.iter().enumerate() {
        let ok = y.is_finite();
        sum[i + 1] = sum[i] + if ok { y } else { 0.0 };
        cnt[i + 1] = cnt[i] + ok as usize;
    }
    (0..ys.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(ys.len()));
            match cnt[b] - cnt[a] {
                0 => f64::NAN,
                n => (sum[b] - sum[a]) / n as f64,
            }
        })
        .collect()
}

/// A window for a curve of `n` points: about a twentieth of it, odd, between 1 and 101.
pub fn default_window(n: usize) -> usize {
    ((n / 20) | 1).min(101)
}

/// The points with their `y` replaced by [`moving_mean`] over `window`.
pub fn smooth_points(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let ys: Vec<f64> = points.iter().map(|p| p.1).collect();
    points
        .iter()
        .zip(moving_mean(&ys, window))
        .map(|(p, y)| (p.0, y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_mean_by_hand() {
        // window 3: [ (1+2)/2, (1+2+6)/3, (2+6+3)/3, (6+3)/2 ]
        let m = moving_mean(&[1.0, 2.0, 6.0, 3.0], 3);
        assert_eq!(m, vec![1.5, 3.0, 11.0 / 3.0, 4.5]);
        // an even window is widened to the next odd one
        assert_eq!(moving_mean(&[1.0, 2.0, 6.0, 3.0], 2), m);
        // window 5 on 4 points: the ends see 3 and 4 points
        let m5 = moving_mean(&[1.0, 2.0, 6.0, 3.0], 5);
        assert_eq!(m5, vec![3.0, 3.0, 3.0, 11.0 / 3.0]);
        assert_eq!(moving_mean(&[1.0, 2.0], 1), vec![1.0, 2.0]);
    }

    #[test]
    fn non_finite_values_are_left_out() {
        let m = moving_mean(&[1.0, f64::NAN, 3.0, f64::NAN, f64::NAN, f64::NAN], 3);
        assert_eq!(&m[..4], &[1.0, 2.0, 3.0, 3.0]);
        assert!(m[4].is_nan() && m[5].is_nan());
    }

    #[test]
    fn default_window_is_odd_and_bounded() {
        assert_eq!(default_window(0), 1);
        assert_eq!(default_window(200), 11);
        assert_eq!(default_window(100_000), 101);
        assert!((0..5000).all(|n| default_window(n) % 2 == 1));
    }
}
