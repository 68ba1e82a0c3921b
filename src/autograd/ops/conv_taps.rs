//! Conv weights in tap-major order, the layout the implicit GEMMs of `conv_implicit` want.
//!
//! A stride-1 conv is one GEMM per kernel tap `(ki, kj)`, whose right operand is that tap's
//! `[ci, co]` weight matrix. PyTorch stores weights `[co, ci, kh, kw]`, so a tap's matrix has
//! row stride `kh kw`, and the `gemm` crate then packs it for every block of every call.
//! Copied once per call into `[g][tap][co][ci]` (`ci` contiguous: row stride 1) it is read in
//! place, and the weight gradient is written into the same layout before PyTorch's
//! (`docs/performance.md`, *Why the conv code is shaped so*).

use std::any::Any;
use std::cell::RefCell;
use std::rc::{Rc, Weak};

use ndarray::ArrayD;
use rayon::prelude::*;

use super::im2col::ConvGeom;
use super::layout::contiguous;
use super::send_ptr::SendPtr;
use crate::autograd::gemm::Strided;
use crate::autograd::Float;

/// Most tap-major copies [`TapMajor::cached`] keeps (oldest dropped first); those of weights
/// that no longer exist are dropped at every call.
const TAP_CACHE_ENTRIES: usize = 256;

/// One cached copy: the weights it was made from, which way, and the copy.
struct CacheEntry {
    weights: Weak<dyn Any>,
    orientation: Orientation,
    taps: Rc<dyn Any>,
}

thread_local! {
    /// Per thread, as the `Rc`s it is keyed on (convs run on the thread that builds the tape).
    static TAP_CACHE: RefCell<Vec<CacheEntry>> = const { RefCell::new(Vec::new()) };
}

/// Stored output channels per task of [`TapMajor::gather`].
const BLOCK: usize = 16;

/// Which weights [`TapMajor::gather`] copies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Orientation {
    /// The conv's own weights.
    Plain,
    /// The weights of its input gradient, flipped and transposed per group:
    /// `w'[ci, co, ki, kj] = w[co, ci, kh - 1 - ki, kw - 1 - kj]`.
    Flipped,
}

/// `[g][tap][co][ci]` weights (`ci` contiguous) of a conv with `groups` groups, `cout_g` output
/// and `cin_g` input channels per group and `kh x kw` taps.
pub(crate) struct TapMajor<F> {
    pub data: Vec<F>,
    cin_g: usize,
    cout_g: usize,
    taps: usize,
}

impl<F: Float> TapMajor<F> {
    /// Zeros shaped for `geom`'s weights.
    pub fn zeros(geom: &ConvGeom) -> Self {
        TapMajor {
            data: vec![F::zero(); geom.cout * geom.k()],
            cin_g: geom.cin_g(),
            cout_g: geom.cout_g(),
            taps: geom.kh * geom.kw,
        }
    }

    /// The PyTorch-layout weights `w` of `geom` (`Plain`) or of the conv whose input gradient
    /// `geom` is (`Flipped`: `geom` is that adjoint conv), copied tap-major. `w` is read once,
    /// in order; each worker takes [`BLOCK`] of its output channels at a time.
    pub fn gather(geom: &ConvGeom, w: &[F], orientation: Orientation) -> Self {
        let mut out = Self::zeros(geom);
        let (n, k, taps) = (out.cout_g, out.cin_g, out.taps);
        // The stored weights' channels per group: (rows, columns) of each tap's matrix.
        let (w_rows, w_cols) = match orientation {
            Orientation::Plain => (n, k),
            Orientation::Flipped => (k, n),
        };
        let groups = out.data.len() / (n * k * taps);
        // A pointer from the `&mut` (writes through one from `as_ptr` would be undefined).
        let dst = SendPtr(out.data.as_mut_ptr());
        let blocks = w_rows.div_ceil(BLOCK);
        (0..groups * blocks).into_par_iter().for_each(|gb| {
            let (g, r0) = (gb / blocks, gb % blocks * BLOCK);
            let src = &w[g * n * k * taps..][..n * k * taps];
            let dst = |t: usize, row: usize, col: usize| {
                // SAFETY: (t, row, col) is inside group g's taps (t < taps, row < n, col < k,
                // g < groups: inside `out.data`, which outlives the loop); workers own disjoint
                // (group, stored rows r0..r0 + BLOCK) and each reference is dropped at once, so
                // no element is written twice or referenced by two threads.
                unsafe { &mut *dst.get().add(((g * taps + t) * n + row) * k + col) }
            };
            // One BLOCK x BLOCK block of stored channels (all taps) at a time: it stays in L1
            // while every tap of it is written (a plain pass over `w` per tap, or one pass
            // writing every tap at once, thrashes the cache: the taps' matrices are a
            // multiple of 4 KiB apart, so their writes evict each other).
            let r1 = (r0 + BLOCK).min(w_rows);
            for c0 in (0..w_cols).step_by(BLOCK) {
                let c1 = (c0 + BLOCK).min(w_cols);
                for t in 0..taps {
                    for r in r0..r1 {
                        for c in c0..c1 {
                            let v = src[(r * w_cols + c) * taps + t];
                            match orientation {
                                // tap t of w[co = r, ci = c] -> [t][co][ci]
                                Orientation::Plain => *dst(t, r, c) = v,
                                // tap t of w[co = r, ci = c] is tap taps-1-t of the adjoint's
                                // [ci][co] matrix
                                Orientation::Flipped => *dst(taps - 1 - t, c, r) = v,
                            }
                        }
                    }
                }
            }
        });
        out
    }

    /// [`TapMajor::gather`] of `w`, reusing the copy made for the same buffer: RAFT's update
    /// block runs each conv once per iteration with the same weights (12 gathers per pass).
    /// The cache holds a `Weak` to the weights' `Rc`: while it exists the allocation cannot be
    /// reused and its value cannot change (`Rc::make_mut` moves a value that has weak
    /// references, as the optimizers' in-place update does), so a match is always current.
    pub fn cached(geom: &ConvGeom, w: &Rc<ArrayD<F>>, orientation: Orientation) -> Rc<Self> {
        let key: Weak<dyn Any> = Rc::downgrade(w) as Weak<dyn Any>;
        let fits = |t: &Self| t.cin_g == geom.cin_g() && t.cout_g == geom.cout_g();
        TAP_CACHE.with(|cache| {
            let mut cache = cache.borrow_mut();
            cache.retain(|e| e.weights.strong_count() > 0);
            let hit = cache.iter().find_map(|e| {
                let same = e.orientation == orientation && Weak::ptr_eq(&e.weights, &key);
                same.then(|| Rc::clone(&e.taps).downcast::<Self>().ok())?
            });
            if let Some(taps) = hit.filter(|t| fits(t)) {
                return taps;
            }
            let taps = Rc::new(Self::gather(geom, &contiguous(w), orientation));
            if cache.len() == TAP_CACHE_ENTRIES {
                cache.remove(0);
            }
            cache.push(CacheEntry {
                weights: key,
                orientation,
                taps: Rc::clone(&taps) as Rc<dyn Any>,
            });
            taps
        })
    }

    /// Tap `t = ki kw + kj` of group `g` as a GEMM right operand `[ci, co]` (row stride 1).
    pub fn tap(&self, g: usize, t: usize) -> Strided<F> {
        Strided {
            ptr: self.data[self.tap_offset(g, t)..].as_ptr(),
            rs: 1,
            cs: self.cin_g as isize,
        }
    }

    /// Tap `t` of group `g` as a GEMM destination `[ci, co]`: (pointer, column stride).
    pub fn tap_mut(&mut self, g: usize, t: usize) -> (*mut F, usize) {
        let at = self.tap_offset(g, t);
        (self.data[at..].as_mut_ptr(), self.cin_g)
    }

    /// `(input offset, tap)` pairs of group `g` as `(input offset, the tap's start in data)`.
    pub fn tap_offsets(&self, g: usize, taps: &[(usize, usize)]) -> Vec<(usize, usize)> {
        (taps.iter())
            .map(|&(xo, t)| (xo, self.tap_offset(g, t)))
            .collect()
    }

    fn tap_offset(&self, g: usize, t: usize) -> usize {
        (g * self.taps + t) * self.cout_g * self.cin_g
    }

    /// The weights in PyTorch's `[cout, cin_g, kh, kw]` order.
    pub fn to_pytorch(&self) -> Vec<F> {
        let (n, k, taps) = (self.cout_g, self.cin_g, self.taps);
        let mut out = vec![F::zero(); self.data.len()];
        out.par_chunks_mut(k * taps)
            .with_min_len(16)
            .enumerate()
            .for_each(|(gco, dst)| {
                let (g, co) = (gco / n, gco % n);
                for t in 0..taps {
                    let src = &self.data[self.tap_offset(g, t) + co * k..][..k];
                    let dst = dst[t..].iter_mut().step_by(taps);
                    dst.zip(src).for_each(|(d, &s)| *d = s);
                }
            });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;

    fn geom(cin: usize, cout: usize, kh: usize, kw: usize, groups: usize) -> ConvGeom {
        let w = [cout, cin / groups, kh, kw];
        ConvGeom::stride1([1, cin, 5, 5], w, (0, 0), (1, 1), groups)
    }

    /// Each tap's matrix is the weight slice it names, plain and flipped, and the round trip
    /// through `to_pytorch` is the identity.
    #[test]
    fn gather_orders_taps_and_round_trips() {
        let g = geom(6, 4, 2, 3, 2);
        let w = random_input(&[4, 3, 2, 3], 5).into_raw_vec_and_offset().0;
        let at = |co: usize, ci: usize, ki: usize, kj: usize| w[((co * 3 + ci) * 2 + ki) * 3 + kj];
        let plain = TapMajor::gather(&g, &w, Orientation::Plain);
        assert_eq!(plain.to_pytorch(), w);
        // Adjoint geometry: 4 -> 6 channels, so per group n = 3 (its cout_g), k = 2 (its cin_g).
        let flipped = TapMajor::gather(&geom(4, 6, 2, 3, 2), &w, Orientation::Flipped);
        for grp in 0..2 {
            for (ki, kj) in [(0, 0), (1, 2), (0, 1)] {
                let t = ki * 3 + kj;
                for co in 0..2 {
                    for ci in 0..3 {
                        // SAFETY: element (ci, co) of a 3 x 2 tap matrix, inside `plain.data`.
                        let p = unsafe { *plain.tap(grp, t).ptr.add(co * 3 + ci) };
                        assert_eq!(p, at(grp * 2 + co, ci, ki, kj));
                        // SAFETY: element (co, ci) of a 2 x 3 tap matrix, inside `flipped.data`.
                        let f = unsafe { *flipped.tap(grp, t).ptr.add(ci * 2 + co) };
                        assert_eq!(f, at(grp * 2 + co, ci, 1 - ki, 2 - kj));
                    }
                }
            }
        }
    }

    /// The cache returns the copy of the same buffer, and a new copy after the optimizers'
    /// in-place update (`Rc::make_mut`), never a stale one.
    #[test]
    fn cache_follows_in_place_updates() {
        let g = geom(2, 3, 3, 3, 1);
        let mut w = Rc::new(random_input(&[3, 2, 3, 3], 6));
        let first = TapMajor::cached(&g, &w, Orientation::Plain);
        assert!(Rc::ptr_eq(
            &first,
            &TapMajor::cached(&g, &w, Orientation::Plain)
        ));
        Rc::make_mut(&mut w).mapv_inplace(|v| v + 1.0);
        let second = TapMajor::cached(&g, &w, Orientation::Plain);
        assert!(!Rc::ptr_eq(&first, &second));
        let want = w.as_slice().unwrap().to_vec();
        assert_eq!(second.to_pytorch(), want);
    }

    /// The cache is never stale, whichever way the optimizers and the store change a weight:
    /// after AdamW and SGD steps (`Rc::make_mut`), `ParamStore::set` (a new `Rc`) and a load
    /// from a safetensors file (`set` again), each once with the previous pass (its tape holds
    /// the old weights) alive and once with it dropped, the conv's output and input gradient
    /// (both tap-major copies, `Plain` and `Flipped`, come from the cache) equal the reference
    /// on the store's current value, and a pass without a change reuses the cached copy.
    #[test]
    fn cache_is_never_stale_after_optimizer_and_store_updates() {
        use crate::autograd::init::Init;
        use crate::autograd::ops::{conv_implicit, reference, Conv2dOpts};
        use crate::autograd::optim::{AdamW, AdamWConfig, Optimizer, Sgd, SgdConfig};
        use crate::autograd::params::ParamStore;
        use crate::autograd::{Tape, Var};

        let (store, other) = (ParamStore::<f64>::new(1), ParamStore::<f64>::new(2));
        let shape = [4, 8, 3, 3];
        let name = store.root().param("conv.weight", &shape, Init::Normal(0.3));
        other.root().param("conv.weight", &shape, Init::Normal(0.3));
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("other.safetensors");
        other.save_safetensors(&file).unwrap();
        let (x, seed) = (
            random_input(&[2, 8, 6, 7], 3),
            random_input(&[2, 4, 6, 7], 4),
        );
        let o = Conv2dOpts::new().padding(1);
        let g = super::super::conv::geometry("t", x.shape(), &shape, (1, 1), (1, 1), (1, 1), 1);
        assert!(
            conv_implicit::adjoint(&g).is_some(),
            "both tap-major copies in use"
        );
        let (mut adamw, mut sgd) = (
            AdamW::new(AdamWConfig::default()),
            Sgd::new(SgdConfig::new(0.1, 0.9)),
        );
        // One training pass: checks it against the reference; returns it (its output keeps
        // the tape and the weights it read alive) and the weight gradient.
        let pass = || {
            let tape = Tape::new();
            let ctx = store.ctx(&tape, true);
            let (xv, wv) = (tape.leaf(x.clone()), ctx.param(&name));
            let y = xv.conv2d(&wv, None, o);
            let grads = y.backward_with(seed.clone());
            let w = store.get(&name).unwrap();
            let close = |a: &ndarray::ArrayD<f64>, b: &ndarray::ArrayD<f64>| {
                a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-12)
            };
            assert!(
                close(y.value(), &reference::conv2d(&x, &w, None, o)),
                "stale forward"
            );
            let want = reference::conv2d_backward(&x, &w, &seed, o);
            assert!(
                close(grads.get(&xv).unwrap(), &want.x),
                "stale input gradient"
            );
            let cached = TapMajor::cached(&g, &wv.value_rc(), Orientation::Plain);
            assert_eq!(cached.to_pytorch(), w.as_slice().unwrap(), "stale copy");
            let dw = ctx.gradients(&grads);
            (y, cached, dw)
        };
        let (mut changes, mut kept): (usize, Vec<Var<f64>>) = (0, Vec::new());
        for keep_old in [true, false] {
            for how in 0..4 {
                let (y, cached, dw) = pass();
                // Unchanged weights: the same copy.
                assert!(Rc::ptr_eq(&cached, &pass().1), "the cache is not used");
                if keep_old {
                    kept.push(y);
                } else {
                    drop(y);
                }
                match how {
                    0 => adamw.step(&store, &dw),
                    1 => sgd.step(&store, &dw),
                    2 => store
                        .set(&name, store.get(&name).unwrap().mapv(|v| 0.5 - v))
                        .unwrap(),
                    _ => assert_eq!(store.load_safetensors(&file, true).unwrap().loaded, 1),
                }
                changes += 1;
            }
        }
        pass();
        assert_eq!((changes, kept.len()), (8, 4));
    }
}
