//! An op-level profiler: with `FOCUSFLOW_PROFILE=1` in the environment, every op's forward
//! and backward time is summed by op name, and [`report`] prints the table (used by
//! `focusflow bench model`).
//!
//! Ops compute their value eagerly and then call `Var::from_op`, so the forward time charged
//! to an op is the time since the previous op was recorded on this thread: the op's own
//! work plus any network glue between the two (cheap in the nets here). Backward times are
//! exact: each backward closure is timed as it runs. Off by default; when off it costs one
//! relaxed atomic load per op.

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::{Duration, Instant};

thread_local! {
    /// FLOPs (two per multiply-add) of the convolutions and matrix products this thread has
    /// run since the last [`take_flops`], forward and backward (the ops and their backward
    /// closures run on the thread that drives the tape). Always counted, one add per op.
    static FLOPS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Counts the FLOPs of `products` products of `m x k` by `k x n` matrices (2 m k n each).
pub(crate) fn count_gemm_flops(products: usize, m: usize, k: usize, n: usize) {
    let flops = 2 * (products as u64) * (m as u64) * (k as u64) * (n as u64);
    FLOPS.with(|f| f.set(f.get() + flops));
}

/// The FLOPs this thread counted since the last call (see `count_gemm_flops`); starts a
/// new count.
pub fn take_flops() -> u64 {
    FLOPS.with(|f| f.replace(0))
}

/// 0: not yet read from the environment, 1: off, 2: on.
static STATE: AtomicU8 = AtomicU8::new(0);

#[derive(Default)]
struct Profile {
    last_mark: Option<Instant>,
    /// `name -> (forward time, forward calls, backward time)`.
    by_op: HashMap<&'static str, (Duration, u64, Duration)>,
    /// `conv shape -> (calls, [forward, input gradient, weight gradient] times)`.
    by_conv: HashMap<String, (u64, [Duration; 3])>,
}

/// The three parts of a conv's time in [`conv_part`].
#[derive(Clone, Copy, Debug)]
pub(crate) enum ConvPart {
    Forward = 0,
    InputGrad = 1,
    WeightGrad = 2,
}

thread_local! {
    static PROFILE: RefCell<Profile> = RefCell::default();
}

/// Whether `FOCUSFLOW_PROFILE` is set to something other than `0`.
pub fn enabled() -> bool {
    match STATE.load(Ordering::Relaxed) {
        0 => {
            let on = std::env::var("FOCUSFLOW_PROFILE").is_ok_and(|v| v != "0" && !v.is_empty());
            STATE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
            on
        }
        s => s == 2,
    }
}

/// Starts (or restarts) the forward clock, e.g. before a timed pass.
pub fn mark() {
    if enabled() {
        PROFILE.with(|p| p.borrow_mut().last_mark = Some(Instant::now()));
    }
}

/// Charges the time since the previous mark to op `name`'s forward.
pub(crate) fn forward_done(name: &'static str) {
    if !enabled() {
        return;
    }
    let now = Instant::now();
    PROFILE.with(|p| {
        let mut p = p.borrow_mut();
        let since = p.last_mark.map_or(Duration::ZERO, |t| now - t);
        let entry = p.by_op.entry(name).or_default();
        entry.0 += since;
        entry.1 += 1;
        p.last_mark = Some(now);
    });
}

/// Runs one op's backward closure, charging its time to `name`.
pub(crate) fn backward<R>(name: &'static str, f: impl FnOnce() -> R) -> R {
    if !enabled() {
        return f();
    }
    let start = Instant::now();
    let r = f();
    let took = start.elapsed();
    PROFILE.with(|p| p.borrow_mut().by_op.entry(name).or_default().2 += took);
    r
}

/// Runs one part of a conv (`key` names its shape and path), charging its time to that shape.
/// The conv's backward runs its two gradients one after the other while profiling, so that
/// each one's time is its own.
pub(crate) fn conv_part<R>(
    key: impl FnOnce() -> String,
    part: ConvPart,
    f: impl FnOnce() -> R,
) -> R {
    if !enabled() {
        return f();
    }
    let start = Instant::now();
    let r = f();
    let took = start.elapsed();
    PROFILE.with(|p| {
        let mut p = p.borrow_mut();
        let entry = p.by_conv.entry(key()).or_default();
        entry.0 += matches!(part, ConvPart::Forward) as u64;
        entry.1[part as usize] += took;
    });
    r
}

/// A conv's input and weight gradients (`dx`, `dw`): side by side on the pool, or one after the
/// other while profiling, so that each one's time is its own.
pub(crate) fn conv_grads<A: Send, B: Send>(
    key: impl Fn() -> String + Sync,
    dx: impl FnOnce() -> A + Send,
    dw: impl FnOnce() -> B + Send,
) -> (A, B) {
    let dx = || conv_part(&key, ConvPart::InputGrad, dx);
    let dw = || conv_part(&key, ConvPart::WeightGrad, dw);
    match enabled() {
        true => (dx(), dw()),
        false => rayon::join(dx, dw),
    }
}

/// The convs' time by shape (forward, input and weight gradient), descending, or `None`.
pub fn conv_report() -> Option<String> {
    let rows = |p: &Profile| {
        let rows = p
            .by_conv
            .iter()
            .map(|(key, (calls, t))| (key.clone(), *calls, t.to_vec()));
        time_table(
            "conv (k/stride cin->cout NxHxW, path)",
            &["fwd_s", "dx_s", "dw_s"],
            rows,
        )
    };
    enabled().then(|| PROFILE.with(|p| rows(&p.borrow())))
}

/// The table so far (ops by total time, descending), or `None` when profiling is off.
pub fn report() -> Option<String> {
    let rows = |p: &Profile| {
        let rows = p
            .by_op
            .iter()
            .map(|(name, (f, calls, b))| (name.to_string(), *calls, vec![*f, *b]));
        time_table("op", &["fwd_s", "bwd_s"], rows)
    };
    enabled().then(|| PROFILE.with(|p| rows(&p.borrow())))
}

/// A table of `(name, calls, times of the parts)` rows, by total time descending, with each
/// row's share of the whole.
fn time_table(
    name: &str,
    parts: &[&str],
    rows: impl Iterator<Item = (String, u64, Vec<Duration>)>,
) -> String {
    let mut rows: Vec<_> = rows.collect();
    let sum = |t: &[Duration]| t.iter().sum::<Duration>();
    rows.sort_by_key(|(_, _, t)| std::cmp::Reverse(sum(t)));
    let total: f64 = rows.iter().map(|(_, _, t)| sum(t).as_secs_f64()).sum();
    let width = rows
        .iter()
        .map(|r| r.0.len())
        .chain([name.len()])
        .max()
        .unwrap_or(0);
    let mut out = format!("{name:<width$} {:>8}", "calls");
    parts.iter().for_each(|part| out += &format!(" {part:>10}"));
    out += &format!(" {:>6}\n", "share");
    for (key, calls, t) in rows {
        out += &format!("{key:<width$} {calls:>8}");
        t.iter()
            .for_each(|d| out += &format!(" {:>10.4}", d.as_secs_f64()));
        let share = 100.0 * sum(&t).as_secs_f64() / total.max(1e-12);
        out += &format!(" {share:>5.1}%\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{take_flops, time_table};
    use crate::autograd::gradcheck::random_input;
    use crate::autograd::ops::Conv2dOpts;
    use crate::autograd::{Tape, Var};
    use std::time::Duration;

    #[test]
    fn conv_flops_are_counted_per_product_forward_and_backward() {
        // x [2, 6, 5, 7], w [4, 3, 3, 3] in 2 groups, stride 2, padding 1: out 3 x 4, and
        // for each of 2 images x 2 groups a [2, 27] x [27, 12] product of 2 * 2 * 27 * 12 FLOPs
        let tape = Tape::new();
        let x = tape.leaf(random_input(&[2, 6, 5, 7], 40));
        let w = tape.leaf(random_input(&[4, 3, 3, 3], 41));
        take_flops();
        let y = x.conv2d(&w, None, Conv2dOpts::new().stride(2).padding(1).groups(2));
        assert_eq!(y.shape(), &[2, 4, 3, 4]);
        let product = 4 * (2 * 2 * 27 * 12);
        assert_eq!(take_flops(), product);
        y.sum_all().backward();
        // the input and the weight gradient: one product each
        assert_eq!(take_flops(), 2 * product);
        // a constant input: the weight gradient alone
        let y = Var::constant(random_input(&[2, 6, 5, 7], 42)).conv2d(
            &w,
            None,
            Conv2dOpts::new().stride(2).padding(1).groups(2),
        );
        y.sum_all().backward();
        assert_eq!(take_flops(), 2 * product);
    }

    #[test]
    fn matmul_and_linear_flops_are_counted_per_product() {
        let tape = Tape::new();
        let (a, b) = (
            tape.leaf(random_input(&[2, 3, 4], 50)),
            tape.leaf(random_input(&[2, 4, 5], 51)),
        );
        take_flops();
        let y = a.matmul(&b);
        assert_eq!(take_flops(), 2 * 2 * 3 * 4 * 5);
        y.sum_all().backward();
        assert_eq!(take_flops(), 2 * (2 * 2 * 3 * 4 * 5));
        // linear: [6, 4] rows by a [5, 4] weight; backward without the input's gradient
        let w = tape.leaf(random_input(&[5, 4], 52));
        let y = Var::constant(random_input(&[2, 3, 4], 53)).linear(&w, None);
        assert_eq!(take_flops(), 2 * 6 * 4 * 5);
        y.sum_all().backward();
        assert_eq!(take_flops(), 2 * 6 * 4 * 5);
    }

    #[test]
    fn time_table_sorts_by_total_and_gives_shares() {
        let ms = Duration::from_millis;
        let rows = [
            ("small".to_string(), 2, vec![ms(10), ms(15)]),
            ("a-longer-name".to_string(), 1, vec![ms(50), ms(25)]),
        ];
        let table = time_table("op", &["fwd_s", "bwd_s"], rows.into_iter());
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3);
        let header: Vec<&str> = lines[0].split_whitespace().collect();
        assert_eq!(header, ["op", "calls", "fwd_s", "bwd_s", "share"]);
        let first: Vec<&str> = lines[1].split_whitespace().collect();
        assert_eq!(first, ["a-longer-name", "1", "0.0500", "0.0250", "75.0%"]);
        let second: Vec<&str> = lines[2].split_whitespace().collect();
        assert_eq!(second, ["small", "2", "0.0100", "0.0150", "25.0%"]);
    }
}
