//! The geometry of a 2-D convolution and the data movement that turns it into GEMMs.
//!
//! `im2col` copies, for a block of output rows of one image and one channel group, every input
//! value each output pixel sees into a `[K, P]` matrix (`K = Cin/groups * kh * kw` rows in
//! PyTorch's weight order `(ci, ki, kj)`, `P` pixels of the block as columns); zero padding
//! becomes zeros. `col2im` is its adjoint: it adds such a matrix back onto the input, which
//! is how gradients (and transposed convolutions) reach the input.
//!
//! Input row `iy = oy * stride - padding + ki * dilation` and column likewise, as in
//! `torch.nn.functional.conv2d`.

/// Shapes and hyper-parameters of one `conv2d`: input `[n, cin, h, w]`, weight
/// `[cout, cin / groups, kh, kw]`, output `[n, cout, ho, wo]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    pub n: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: (usize, usize),
    pub padding: (usize, usize),
    pub dilation: (usize, usize),
    pub groups: usize,
    pub ho: usize,
    pub wo: usize,
}

impl ConvGeom {
    /// Output size along one axis, as PyTorch: `floor((i + 2p - d (k - 1) - 1) / s) + 1`, or
    /// `None` when the dilated kernel does not fit in the padded input.
    pub fn out_len(i: usize, k: usize, s: usize, p: usize, d: usize) -> Option<usize> {
        let span = d * (k - 1) + 1;
        (i + 2 * p >= span).then(|| (i + 2 * p - span) / s + 1)
    }

    /// Input channels per group.
    pub fn cin_g(&self) -> usize {
        self.cin / self.groups
    }

    /// Output channels per group.
    pub fn cout_g(&self) -> usize {
        self.cout / self.groups
    }

    /// The GEMM's inner dimension: weights per output channel.
    pub fn k(&self) -> usize {
        self.cin_g() * self.kh * self.kw
    }

    /// A 1x1 stride-1 unpadded conv: the input plane already is the `[K, P]` matrix.
    pub fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == (1, 1) && self.padding == (0, 0)
    }

    /// The range of output indices `o` whose input index `o * s + off` lies in `0..len`.
    fn valid(out: usize, len: usize, s: usize, off: isize) -> (usize, usize) {
        let lo = if off >= 0 {
            0
        } else {
            (-off as usize).div_ceil(s)
        };
        let last = len as isize - 1 - off;
        let hi = if last < 0 {
            0
        } else {
            (last as usize / s + 1).min(out)
        };
        (lo.min(hi), hi)
    }

    /// The input row read by output row `oy` at kernel row `ki`, if inside the image.
    fn in_row(&self, oy: usize, ki: usize) -> Option<usize> {
        let iy = (oy * self.stride.0 + ki * self.dilation.0) as isize - self.padding.0 as isize;
        (0..self.h as isize).contains(&iy).then_some(iy as usize)
    }

    /// Column offset of kernel column `kj`: output column `ox` reads `ox * sw + off`.
    fn col_offset(&self, kj: usize) -> isize {
        (kj * self.dilation.1) as isize - self.padding.1 as isize
    }

    /// Fills `col` (`[K, (r1 - r0) * wo]`, row-major) from `planes`, the `cin_g` input planes
    /// `[cin_g, h, w]` of one image and group, for output rows `r0..r1`.
    pub fn im2col<F: Copy + Default>(&self, planes: &[F], r0: usize, r1: usize, col: &mut [F]) {
        let (h, w, wo, sw, kw) = (self.h, self.w, self.wo, self.stride.1, self.kw);
        let pixels = (r1 - r0) * wo;
        assert_eq!(col.len(), self.k() * pixels, "im2col: buffer size");
        assert_eq!(planes.len(), self.cin_g() * h * w, "im2col: input size");
        // With a column stride, each input row is first split into its `sw` phases
        // (`phased[r * pl + q] = row[q * sw + r]`), so every kernel column is a plain copy.
        let pl = w.div_ceil(sw);
        let mut phased = vec![F::default(); if sw > 1 { sw * pl } else { 0 }];
        let spans: Vec<(usize, usize, usize)> = (0..kw)
            .map(|kj| {
                let off = self.col_offset(kj);
                let (lo, hi) = Self::valid(wo, w, sw, off);
                if lo >= hi {
                    // the whole kernel column lies in the padding: nothing to copy
                    return (lo, lo, 0);
                }
                let first = (lo as isize * sw as isize + off) as usize;
                let start = if sw == 1 {
                    first
                } else {
                    (first % sw) * pl + first / sw
                };
                (lo, hi, start)
            })
            .collect();
        for (ci, plane) in planes.chunks_exact(h * w).enumerate() {
            for ki in 0..self.kh {
                for oy in r0..r1 {
                    let at = |kj: usize| ((ci * self.kh + ki) * kw + kj) * pixels + (oy - r0) * wo;
                    let Some(iy) = self.in_row(oy, ki) else {
                        (0..kw).for_each(|kj| col[at(kj)..][..wo].fill(F::default()));
                        continue;
                    };
                    let mut src = &plane[iy * w..(iy + 1) * w];
                    if sw > 1 {
                        for (q, chunk) in src.chunks(sw).enumerate() {
                            for (r, &v) in chunk.iter().enumerate() {
                                phased[r * pl + q] = v;
                            }
                        }
                        src = &phased;
                    }
                    for (kj, &(lo, hi, start)) in spans.iter().enumerate() {
                        let dst = &mut col[at(kj)..][..wo];
                        dst[..lo].fill(F::default());
                        dst[hi..].fill(F::default());
                        dst[lo..hi].copy_from_slice(&src[start..start + hi - lo]);
                    }
                }
            }
        }
    }

    /// The adjoint of [`ConvGeom::im2col`]: adds `col` (`[K, (r1 - r0) * wo]`) onto the input
    /// planes of one image and group, given as `row(ci, iy) -> &mut [F]` (length `w`), so that
    /// callers may hand out disjoint rows of a shared buffer to parallel blocks.
    pub fn col2im<'a, F: num_traits::Float + 'a>(
        &self,
        col: &[F],
        r0: usize,
        r1: usize,
        mut row: impl FnMut(usize, usize) -> &'a mut [F],
    ) {
        let (w, wo, sw) = (self.w, self.wo, self.stride.1);
        let pixels = (r1 - r0) * wo;
        assert_eq!(col.len(), self.k() * pixels, "col2im: buffer size");
        let mut rows = col.chunks_exact(pixels);
        for ci in 0..self.cin_g() {
            for ki in 0..self.kh {
                for kj in 0..self.kw {
                    let src_row = rows.next().expect("K rows");
                    let off = self.col_offset(kj);
                    let (lo, hi) = Self::valid(wo, w, sw, off);
                    if lo >= hi {
                        continue; // this kernel column only ever reads padding
                    }
                    for (oy, src) in (r0..r1).zip(src_row.chunks_exact(wo)) {
                        let Some(iy) = self.in_row(oy, ki) else {
                            continue;
                        };
                        let dst = row(ci, iy);
                        let start = (lo as isize * sw as isize + off) as usize;
                        for (d, s) in dst[start..].iter_mut().step_by(sw).zip(&src[lo..hi]) {
                            *d = *d + *s;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
impl ConvGeom {
    /// The stride-1 geometry of input `x` and weights `w` (shared by the conv tests).
    pub fn stride1(
        x: [usize; 4],
        w: [usize; 4],
        p: (usize, usize),
        d: (usize, usize),
        groups: usize,
    ) -> ConvGeom {
        let ho = ConvGeom::out_len(x[2], w[2], 1, p.0, d.0).unwrap();
        let wo = ConvGeom::out_len(x[3], w[3], 1, p.1, d.1).unwrap();
        ConvGeom {
            n: x[0],
            cin: x[1],
            h: x[2],
            w: x[3],
            cout: w[0],
            kh: w[2],
            kw: w[3],
            stride: (1, 1),
            padding: p,
            dilation: d,
            groups,
            ho,
            wo,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom(
        h: usize,
        w: usize,
        k: (usize, usize),
        s: (usize, usize),
        p: (usize, usize),
        d: (usize, usize),
    ) -> ConvGeom {
        ConvGeom {
            n: 1,
            cin: 2,
            h,
            w,
            cout: 1,
            kh: k.0,
            kw: k.1,
            stride: s,
            padding: p,
            dilation: d,
            groups: 1,
            ho: ConvGeom::out_len(h, k.0, s.0, p.0, d.0).unwrap(),
            wo: ConvGeom::out_len(w, k.1, s.1, p.1, d.1).unwrap(),
        }
    }

    /// im2col written the obvious way, one element at a time.
    fn naive_im2col(g: &ConvGeom, x: &[f64], r0: usize, r1: usize) -> Vec<f64> {
        let mut col = Vec::new();
        for ci in 0..g.cin_g() {
            for ki in 0..g.kh {
                for kj in 0..g.kw {
                    for oy in r0..r1 {
                        for ox in 0..g.wo {
                            let iy = (oy * g.stride.0 + ki * g.dilation.0) as isize
                                - g.padding.0 as isize;
                            let ix = (ox * g.stride.1 + kj * g.dilation.1) as isize
                                - g.padding.1 as isize;
                            let inside =
                                (0..g.h as isize).contains(&iy) && (0..g.w as isize).contains(&ix);
                            col.push(if inside {
                                x[(ci * g.h + iy as usize) * g.w + ix as usize]
                            } else {
                                0.0
                            });
                        }
                    }
                }
            }
        }
        col
    }

    /// (kernel, stride, padding, dilation), each (height, width).
    type Case = [(usize, usize); 4];

    const CASES: &[Case] = &[
        [(3, 3), (1, 1), (1, 1), (1, 1)],
        [(1, 5), (1, 1), (0, 2), (1, 1)],
        [(5, 1), (2, 1), (2, 0), (1, 1)],
        [(3, 2), (2, 3), (2, 1), (2, 1)],
        [(7, 7), (2, 2), (3, 3), (1, 1)],
        [(2, 3), (1, 2), (0, 0), (3, 2)],
    ];

    #[test]
    fn im2col_matches_elementwise_definition() {
        for &[k, s, p, d] in CASES {
            let g = geom(9, 11, k, s, p, d);
            let x: Vec<f64> = (0..2 * 9 * 11).map(|i| i as f64 + 1.0).collect();
            for (r0, r1) in [(0, g.ho), (1, g.ho.min(3))] {
                let mut col = vec![f64::NAN; g.k() * (r1 - r0) * g.wo];
                g.im2col(&x, r0, r1, &mut col);
                assert_eq!(col, naive_im2col(&g, &x, r0, r1), "{k:?} {s:?} {p:?} {d:?}");
            }
        }
    }

    /// <im2col(x), c> == <x, col2im(c)> for every x and c: col2im is the adjoint.
    #[test]
    fn col2im_is_the_adjoint_of_im2col() {
        for &[k, s, p, d] in CASES {
            let g = geom(9, 11, k, s, p, d);
            let x: Vec<f64> = (0..2 * 9 * 11)
                .map(|i| ((i * 37) % 17) as f64 - 8.0)
                .collect();
            let n = g.k() * g.ho * g.wo;
            let c: Vec<f64> = (0..n).map(|i| ((i * 13) % 11) as f64 - 5.0).collect();
            let mut col = vec![0.0; n];
            g.im2col(&x, 0, g.ho, &mut col);
            let lhs: f64 = col.iter().zip(&c).map(|(a, b)| a * b).sum();
            let mut dx = vec![0.0; x.len()];
            let (w, h) = (g.w, g.h);
            let base = dx.as_mut_ptr();
            // SAFETY: row (ci, iy) of the `[cin_g, h, w]` planes lies inside `dx`, and col2im
            // is done with each row before it asks for the next.
            g.col2im(&c, 0, g.ho, |ci, iy| unsafe {
                std::slice::from_raw_parts_mut(base.add((ci * h + iy) * w), w)
            });
            let rhs: f64 = x.iter().zip(&dx).map(|(a, b)| a * b).sum();
            assert!(
                (lhs - rhs).abs() < 1e-9,
                "{k:?} {s:?} {p:?} {d:?}: {lhs} vs {rhs}"
            );
        }
    }
}
