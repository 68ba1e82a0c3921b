//! `channel_affine`, the affine part of the norms: `y = x * w[c] + b[c]` with `c` the index
//! along one axis. One pass over the data in parallel chunks of whole runs (in standard
//! layout the input is a sequence of runs of `inner` elements of one channel each), with no
//! broadcast copies: the ndarray broadcast it replaced ran on one core and was 2.2% of a RAFT
//! forward (the context net's batch norms). With the channels innermost (`inner == 1`, layer
//! norm's affine) a run is a whole row of the `c` channels instead: runs of one element each,
//! a call and a modulo per element, made it 4.6-5.5% of a FlowFormer step.

use std::rc::Rc;

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use super::lane_sum::lane_sum;
use super::norm::{check_channel_param, three_axes};
use crate::autograd::tensor::collect_runs;
use crate::autograd::{Float, Var};

/// Elements per parallel task, at least (rounded up to whole runs).
const TASK: usize = 1 << 14;

/// How the runs of a `[outer, c, inner]` buffer are split into tasks: a run is the `inner`
/// elements of one channel, or for `inner == 1` a row of all `c` channels.
#[derive(Clone, Copy)]
struct Layout {
    c: usize,
    inner: usize,
    runs_per_task: usize,
}

impl Layout {
    fn new(c: usize, inner: usize) -> Self {
        let mut layout = Layout {
            c,
            inner,
            runs_per_task: 1,
        };
        layout.runs_per_task = (TASK / layout.run_len().max(1)).max(1);
        layout
    }

    /// Whether a run is a row of every channel (`inner == 1`).
    fn rows(&self) -> bool {
        self.inner == 1
    }

    /// Elements per run.
    fn run_len(&self) -> usize {
        if self.rows() {
            self.c
        } else {
            self.inner
        }
    }

    fn task_len(&self) -> usize {
        self.runs_per_task * self.run_len()
    }

    /// `f(channel, run)` for every run of task `t`'s chunk.
    fn for_runs<'a, T: 'a>(&self, t: usize, chunk: &'a [T], mut f: impl FnMut(usize, &'a [T])) {
        for (k, run) in chunk.chunks(self.inner).enumerate() {
            f((t * self.runs_per_task + k) % self.c, run);
        }
    }

    /// `out[i] = f(channel of i, x[i])`, in parallel.
    fn map<F: Float>(&self, x: &[F], f: impl Fn(usize, F) -> F + Sync) -> Vec<F> {
        let n = self.task_len();
        // SAFETY: task `t`'s chunk is elements `t n ..` of the output and `x` has as many
        // elements, so `x[t n ..]` is at least as long as the chunk; their runs of `inner`
        // pair up from the same start, each `x` run at least as long as its output run, and
        // every output element is written.
        unsafe {
            collect_runs(x.len(), n, |t, o| {
                let x = &x[t * n..];
                if self.rows() {
                    for (o, x) in o.chunks_mut(self.c).zip(x.chunks(self.c)) {
                        for (ch, (o, &v)) in o.iter_mut().zip(x).enumerate() {
                            o.write(f(ch, v));
                        }
                    }
                    return;
                }
                for (k, (o, x)) in o
                    .chunks_mut(self.inner)
                    .zip(x.chunks(self.inner))
                    .enumerate()
                {
                    let ch = (t * self.runs_per_task + k) % self.c;
                    o.iter_mut().zip(x).for_each(|(o, &v)| {
                        o.write(f(ch, v));
                    });
                }
            })
        }
    }

    /// Per channel, `sum g * x` (if `x` is given) and `sum g`, in f64: one partial sum per
    /// task (fixed by the sizes), added in task order whatever thread ran which.
    fn channel_sums<F: Float>(&self, g: &[F], x: Option<&[F]>) -> (Vec<f64>, Vec<f64>) {
        let n = self.task_len();
        let zeros = || (vec![0.0; self.c], vec![0.0; self.c]);
        let parts: Vec<(Vec<f64>, Vec<f64>)> = g
            .par_chunks(n)
            .enumerate()
            .map(|(t, gc)| {
                let (mut gx, mut gs) = zeros();
                let xc = x.map(|x| &x[t * n..][..gc.len()]);
                if self.rows() {
                    for (r, gr) in gc.chunks(self.c).enumerate() {
                        if let Some(xc) = xc {
                            let xr = &xc[r * self.c..][..gr.len()];
                            for ((s, g), x) in gx.iter_mut().zip(gr).zip(xr) {
                                *s += g.as_f64() * x.as_f64();
                            }
                        }
                        gs.iter_mut().zip(gr).for_each(|(s, g)| *s += g.as_f64());
                    }
                    return (gx, gs);
                }
                let mut offset = 0;
                self.for_runs(t, gc, |ch, gr| {
                    if let Some(xc) = xc {
                        let xr = &xc[offset..][..gr.len()];
                        gx[ch] += lane_sum(gr, xr, |p, q| p.as_f64() * q.as_f64());
                    }
                    gs[ch] += lane_sum(gr, gr, |p, _| p.as_f64());
                    offset += gr.len();
                });
                (gx, gs)
            })
            .collect();
        parts.into_iter().fold(zeros(), |(mut a, mut b), (c, d)| {
            a.iter_mut().zip(c).for_each(|(a, c)| *a += c);
            b.iter_mut().zip(d).for_each(|(b, d)| *b += d);
            (a, b)
        })
    }
}

impl<F: Float> Var<F> {
    /// `y = x * w[c] + b[c]` with `c` the index along `axis` (the affine part of the norms).
    pub(crate) fn channel_affine(
        &self,
        axis: usize,
        weight: Option<&Var<F>>,
        bias: Option<&Var<F>>,
    ) -> Var<F> {
        if weight.is_none() && bias.is_none() {
            return self.clone();
        }
        let shape = self.shape().to_vec();
        let (_, c, inner) = three_axes(&shape, axis);
        for p in weight.iter().chain(bias.iter()) {
            check_channel_param("channel_affine", p, c, &shape);
        }
        // The input is kept for the weight's gradient: shared, not copied (a norm's output,
        // which the norm keeps too), unless it is not in standard layout.
        let x = match self.value().is_standard_layout() {
            true => self.value_rc(),
            false => Rc::new(self.value().as_standard_layout().into_owned()),
        };
        // A missing weight is all ones, a missing bias all zeros (`x * 1 + 0 == x`).
        let values = |p: Option<&Var<F>>, default: F| match p {
            Some(p) => p.value().iter().copied().collect(),
            None => vec![default; c],
        };
        let (w, b): (Vec<F>, Vec<F>) = (values(weight, F::one()), values(bias, F::zero()));
        let layout = Layout::new(c, inner);
        let y = layout.map(x.as_slice().expect("standard layout"), |ch, v| {
            v * w[ch] + b[ch]
        });
        let y = ArrayD::from_shape_vec(IxDyn(&shape), y).expect("one output per element");
        let mut inputs = vec![self];
        inputs.extend(weight);
        inputs.extend(bias);
        let has_bias = bias.is_some();
        let x = weight.is_some().then_some(x);
        Var::from_op("channel_affine", y, &inputs, move |g, need| {
            let g = g.as_standard_layout();
            let g = g.as_slice().expect("standard layout");
            let dx = need[0].then(|| layout.map(g, |ch, v| v * w[ch]));
            let mut grads =
                vec![dx.map(|d| ArrayD::from_shape_vec(IxDyn(&shape), d).expect("shape"))];
            let need_w = x.is_some() && need[1];
            let need_b = has_bias && need[need.len() - 1];
            let xs = x.as_ref().filter(|_| need_w);
            let xs = xs.map(|x| x.as_slice().expect("standard layout"));
            let (gx, gs) = match need_w || need_b {
                true => layout.channel_sums(g, xs),
                false => (Vec::new(), Vec::new()),
            };
            let per_channel = |v: Vec<f64>| {
                let v = v.into_iter().map(F::cast).collect();
                ArrayD::from_shape_vec(IxDyn(&[c]), v).expect("[C]")
            };
            if x.is_some() {
                grads.push(need_w.then(|| per_channel(gx)));
            }
            if has_bias {
                grads.push(need_b.then(|| per_channel(gs)));
            }
            grads
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::gradcheck::{gradcheck, random_input};

    #[test]
    fn affine_gradients() {
        let x = random_input(&[2, 6, 5, 7], 41);
        let (w, b) = (random_input(&[5], 42), random_input(&[5], 43));
        gradcheck("channel_affine", &[x.clone(), w.clone()], |v| {
            v[0].channel_affine(2, Some(&v[1]), None)
        });
        gradcheck("channel_affine", &[x.clone(), b.clone()], |v| {
            v[0].channel_affine(2, None, Some(&v[1]))
        });
        gradcheck("channel_affine", &[x.clone(), w, b], |v| {
            v[0].channel_affine(2, Some(&v[1]), Some(&v[2]))
        });
        // The last axis (runs of one element, as layer norm) and the first.
        let (w7, b2) = (random_input(&[7], 44), random_input(&[2], 45));
        gradcheck("channel_affine", &[x.clone(), w7], |v| {
            v[0].channel_affine(3, Some(&v[1]), None)
        });
        gradcheck("channel_affine", &[x, b2], |v| {
            v[0].channel_affine(0, None, Some(&v[1]))
        });
    }

    /// Enough elements for several parallel tasks, some of them splitting a channel's runs.
    #[test]
    fn affine_over_many_tasks_matches_the_definition() {
        let x = random_input(&[3, 5, 70, 90], 46);
        let (w, b) = (random_input(&[5], 47), random_input(&[5], 48));
        let y = crate::autograd::Var::constant(x.clone()).channel_affine(
            1,
            Some(&crate::autograd::Var::constant(w.clone())),
            Some(&crate::autograd::Var::constant(b.clone())),
        );
        for ((idx, &v), &got) in x.indexed_iter().zip(y.value().iter()) {
            assert_eq!(got, v * w[idx[1]] + b[idx[1]]);
        }
    }

    /// Channels innermost (layer norm's affine), over several tasks: values and the
    /// parameters' gradients against their definitions.
    #[test]
    fn last_axis_affine_over_many_tasks_matches_the_definition() {
        use crate::autograd::{Tape, Var};
        let x = random_input(&[3, 70, 90, 5], 49);
        let g = random_input(x.shape(), 50);
        let (w, b) = (random_input(&[5], 51), random_input(&[5], 52));
        let tape = Tape::new();
        let (wv, bv) = (tape.leaf(w.clone()), tape.leaf(b.clone()));
        let y = Var::constant(x.clone()).channel_affine(3, Some(&wv), Some(&bv));
        for ((idx, &v), &got) in x.indexed_iter().zip(y.value().iter()) {
            assert_eq!(got, v * w[idx[3]] + b[idx[3]]);
        }
        let grads = y.backward_with(g.clone());
        let (gw, gb) = (grads.get(&wv).unwrap(), grads.get(&bv).unwrap());
        for ch in 0..5 {
            let (mut sw, mut sb) = (0.0, 0.0);
            for ((idx, &v), &gi) in x.indexed_iter().zip(g.iter()) {
                if idx[3] == ch {
                    sw += gi * v;
                    sb += gi;
                }
            }
            assert!((gw[ch] - sw).abs() < 1e-9 && (gb[ch] - sb).abs() < 1e-9);
        }
    }
}
