//! Pooling and `unfold` on NCHW inputs, as PyTorch's `F.avg_pool2d` (no padding, floor
//! mode), `F.adaptive_avg_pool2d(x, 1)`, `F.adaptive_max_pool2d(x, 1)` and `F.unfold`
//! (stride 1, dilation 1: the im2col matrix as an op, used by RAFT's convex up-sampling).

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use super::im2col::ConvGeom;
use super::layout::{array, contiguous};
use crate::autograd::tensor::collect_runs;
use crate::autograd::{Float, Var};

fn dims4(op: &str, s: &[usize]) -> (usize, usize, usize, usize) {
    assert!(s.len() == 4, "{op}: input {s:?} must be 4-D (NCHW)");
    (s[0], s[1], s[2], s[3])
}

impl<F: Float> Var<F> {
    /// `F.avg_pool2d(self, kernel, stride)` without padding, rounding the output size down:
    /// `y[oy, ox] = mean_{i < kh, j < kw} x[oy sh + i, ox sw + j]`.
    pub fn avg_pool2d(&self, kernel: (usize, usize), stride: (usize, usize)) -> Var<F> {
        let (n, c, h, w) = dims4("avg_pool2d", self.shape());
        let (kh, kw) = kernel;
        let (sh, sw) = stride;
        assert!(
            kh > 0 && kw > 0 && sh > 0 && sw > 0 && kh <= h && kw <= w,
            "avg_pool2d: kernel {kernel:?} / stride {stride:?} do not fit input {:?}",
            self.shape()
        );
        let (ho, wo) = ((h - kh) / sh + 1, (w - kw) / sw + 1);
        let scale = F::cast(1.0 / (kh * kw) as f64);
        let x = contiguous(self.value());
        // SAFETY: each run is one `ho x wo` output plane, and the loops write all of its
        // `oy * wo + ox` (a shorter last run cannot occur: the length is a multiple of it).
        let y = unsafe {
            collect_runs(n * c * ho * wo, ho * wo, |p, yp| {
                let xp = &x[p * h * w..][..h * w];
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut s = F::zero();
                        for i in 0..kh {
                            let row = &xp[(oy * sh + i) * w + ox * sw..][..kw];
                            s += row.iter().copied().sum::<F>();
                        }
                        yp[oy * wo + ox].write(s * scale);
                    }
                }
            })
        };
        let shape = self.shape().to_vec();
        Var::from_op(
            "avg_pool2d",
            array(&[n, c, ho, wo], y),
            &[self],
            move |g, _| {
                // dx[oy sh + i, ox sw + j] += g[oy, ox] / (kh kw).
                let g = contiguous(g);
                let mut dx = vec![F::zero(); n * c * h * w];
                dx.par_chunks_mut(h * w)
                    .zip(g.par_chunks(ho * wo))
                    .for_each(|(dp, gp)| {
                        for oy in 0..ho {
                            for ox in 0..wo {
                                let v = gp[oy * wo + ox] * scale;
                                for i in 0..kh {
                                    let row = &mut dp[(oy * sh + i) * w + ox * sw..][..kw];
                                    row.iter_mut().for_each(|d| *d += v);
                                }
                            }
                        }
                    });
                vec![Some(array(&shape, dx))]
            },
        )
    }

    /// `F.adaptive_avg_pool2d(self, 1)`: the mean of each plane, shape `[n, c, 1, 1]`.
    pub fn adaptive_avg_pool2d_1x1(&self) -> Var<F> {
        let (n, c, h, w) = dims4("adaptive_avg_pool2d_1x1", self.shape());
        let plane = h * w;
        assert!(
            plane > 0,
            "adaptive_avg_pool2d_1x1: empty planes in {:?}",
            self.shape()
        );
        let scale = F::cast(1.0 / plane as f64);
        let x = contiguous(self.value());
        let y: Vec<F> = x
            .chunks_exact(plane)
            .map(|p| p.iter().copied().sum::<F>() * scale)
            .collect();
        let shape = self.shape().to_vec();
        Var::from_op(
            "adaptive_avg_pool2d_1x1",
            array(&[n, c, 1, 1], y),
            &[self],
            move |g, _| {
                let g = contiguous(g);
                let dx: Vec<F> = g
                    .iter()
                    .flat_map(|&v| std::iter::repeat_n(v * scale, plane))
                    .collect();
                vec![Some(array(&shape, dx))]
            },
        )
    }

    /// `F.adaptive_max_pool2d(self, 1)`: the max of each plane, shape `[n, c, 1, 1]`; the
    /// gradient goes to the first maximum of each plane.
    pub fn adaptive_max_pool2d_1x1(&self) -> Var<F> {
        let (n, c, h, w) = dims4("adaptive_max_pool2d_1x1", self.shape());
        let plane = h * w;
        assert!(
            plane > 0,
            "adaptive_max_pool2d_1x1: empty planes in {:?}",
            self.shape()
        );
        let x = contiguous(self.value());
        let arg: Vec<usize> = x
            .chunks_exact(plane)
            .map(|p| (1..plane).fold(0, |best, i| if p[i] > p[best] { i } else { best }))
            .collect();
        let y: Vec<F> = arg
            .iter()
            .enumerate()
            .map(|(k, &i)| x[k * plane + i])
            .collect();
        let shape = self.shape().to_vec();
        Var::from_op(
            "adaptive_max_pool2d_1x1",
            array(&[n, c, 1, 1], y),
            &[self],
            move |g, _| {
                let mut dx = ArrayD::zeros(IxDyn(&shape));
                let d = dx.as_slice_mut().expect("fresh array");
                for ((k, &i), &v) in arg.iter().enumerate().zip(g.iter()) {
                    d[k * plane + i] = v;
                }
                vec![Some(dx)]
            },
        )
    }

    /// `F.unfold(self, kernel, padding=padding)` with stride 1 and dilation 1:
    /// `[n, c, h, w] -> [n, c kh kw, L]`, `L = (h + 2 ph - kh + 1) (w + 2 pw - kw + 1)`, rows in
    /// `(c, ki, kj)` order, zeros outside the image. Backward adds the columns back (col2im).
    pub fn unfold(&self, kernel: (usize, usize), padding: (usize, usize)) -> Var<F> {
        let (n, c, h, w) = dims4("unfold", self.shape());
        let ho = ConvGeom::out_len(h, kernel.0, 1, padding.0, 1);
        let wo = ConvGeom::out_len(w, kernel.1, 1, padding.1, 1);
        let (Some(ho), Some(wo)) = (ho, wo) else {
            panic!(
                "unfold: kernel {kernel:?} does not fit input {:?} padded by {padding:?}",
                self.shape()
            );
        };
        assert!(
            kernel.0 > 0 && kernel.1 > 0,
            "unfold: empty kernel {kernel:?}"
        );
        let geom = ConvGeom {
            n,
            cin: c,
            h,
            w,
            cout: 1,
            kh: kernel.0,
            kw: kernel.1,
            stride: (1, 1),
            padding,
            dilation: (1, 1),
            groups: 1,
            ho,
            wo,
        };
        let (k, l) = (geom.k(), ho * wo);
        let x = contiguous(self.value());
        let mut y = vec![F::zero(); n * k * l];
        y.par_chunks_mut(k * l)
            .zip(x.par_chunks(c * h * w))
            .for_each(|(col, planes)| geom.im2col(planes, 0, ho, col));
        let shape = self.shape().to_vec();
        Var::from_op("unfold", array(&[n, k, l], y), &[self], move |g, _| {
            let g = contiguous(g);
            let mut dx = vec![F::zero(); n * c * h * w];
            dx.par_chunks_mut(c * h * w)
                .zip(g.par_chunks(k * l))
                .for_each(|(planes, col)| {
                    let base = planes.as_mut_ptr();
                    // SAFETY: row (ci, iy) lies inside this image's planes; col2im uses each
                    // returned row before it asks for the next one.
                    geom.col2im(col, 0, ho, |ci, iy| unsafe {
                        std::slice::from_raw_parts_mut(base.add((ci * h + iy) * w), w)
                    });
                });
            vec![Some(array(&shape, dx))]
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    #[test]
    fn avg_pool2d_gradients() {
        let x = random_input(&[2, 3, 5, 7], 1);
        gradcheck("avg_pool2d", std::slice::from_ref(&x), |v| {
            v[0].avg_pool2d((2, 2), (2, 2))
        });
        gradcheck("avg_pool2d", std::slice::from_ref(&x), |v| {
            v[0].avg_pool2d((3, 2), (1, 2))
        });
        gradcheck("avg_pool2d", &[x], |v| v[0].avg_pool2d((2, 3), (2, 1)));
    }

    #[test]
    fn adaptive_pools_gradients() {
        let x = random_input(&[2, 3, 5, 7], 2);
        gradcheck("adaptive_avg_pool2d_1x1", std::slice::from_ref(&x), |v| {
            v[0].adaptive_avg_pool2d_1x1()
        });
        // Lift one element per plane (at a different place in each) well above the rest, so
        // that the maximum stays put under the finite-difference steps.
        let mut x = x.into_shape_with_order((6, 35)).unwrap();
        for (k, mut plane) in x.outer_iter_mut().enumerate() {
            plane[(k * 11 + 3) % 35] += 2.0;
        }
        let x = x
            .into_shape_with_order(ndarray::IxDyn(&[2, 3, 5, 7]))
            .unwrap();
        gradcheck("adaptive_max_pool2d_1x1", &[x], |v| {
            v[0].adaptive_max_pool2d_1x1()
        });
    }

    #[test]
    fn unfold_gradients() {
        let x = random_input(&[2, 3, 5, 7], 3);
        gradcheck("unfold", std::slice::from_ref(&x), |v| {
            v[0].unfold((3, 3), (1, 1))
        });
        gradcheck("unfold", &[x], |v| v[0].unfold((2, 3), (0, 2)));
    }

    #[test]
    fn pools_match_hand_computed_values() {
        let x = ndarray::Array::from_shape_fn((1, 1, 3, 4), |(_, _, i, j)| (i * 4 + j) as f64)
            .into_dyn();
        let v = Var::constant(x);
        let y = v.avg_pool2d((2, 2), (2, 2));
        assert_eq!(y.value().as_slice().unwrap(), &[2.5, 4.5]);
        assert_eq!(
            v.adaptive_avg_pool2d_1x1().value().as_slice().unwrap(),
            &[5.5]
        );
        assert_eq!(
            v.adaptive_max_pool2d_1x1().value().as_slice().unwrap(),
            &[11.0]
        );
        let u = v.unfold((3, 3), (1, 1));
        assert_eq!(u.shape(), &[1, 9, 12]);
        // Row 4 is the kernel centre: the image itself; row 0 (up-left) at pixel 6 is pixel 1.
        assert_eq!(u.value()[[0, 4, 7]], 7.0);
        assert_eq!(u.value()[[0, 0, 6]], 1.0);
        assert_eq!(u.value()[[0, 0, 0]], 0.0);
    }
}
