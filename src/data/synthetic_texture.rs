//! Procedural textures for the synthetic FlyingChairs: continuous functions of a point, so a
//! moved object can be re-sampled exactly at any sub-pixel position in either frame.
//!
//! Each texture is a base layer (multi-octave value noise, stripes or a checkerboard) with an
//! overlay layer (dots or fine stripes/checks at another scale) painted on top. Checker corners,
//! dot blobs and stripe ends at several scales give corner and blob detectors (FAST/ORB, Harris,
//! DoG) plenty to fire on, as the real chairs and Flickr backgrounds do.

use rand::Rng;

/// One procedural pattern; `value(x, y)` is in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub enum Pattern {
    /// Value noise summed over `octaves`, finest period `cell / 2^(octaves-1)` pixels.
    Noise { cell: f32, octaves: u32, seed: u32 },
    /// Hard-edged stripes of the given period and duty cycle, rotated by `angle`.
    Stripes { period: f32, duty: f32, angle: f32 },
    /// A rotated checkerboard with square cells.
    Checker { cell: f32, angle: f32 },
    /// Discs of `radius` on a jittered lattice of `spacing`, some cells left empty.
    Dots {
        spacing: f32,
        radius: f32,
        seed: u32,
    },
}

/// A two-colour layer: `lerp(a, b, pattern)`; an overlay layer is opaque where its pattern is 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    pub pattern: Pattern,
    pub a: [f32; 3],
    pub b: [f32; 3],
}

/// A base layer plus an overlay painted where the overlay's pattern is 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub base: Layer,
    pub overlay: Layer,
}

/// Integer hash (a 32-bit avalanche mix) of a lattice point, in `[0, 1)`.
fn hash01(x: i32, y: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Smooth value noise at unit lattice spacing, in `[0, 1]`.
fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (ix, iy) = (x0 as i32, y0 as i32);
    let v00 = hash01(ix, iy, seed);
    let v10 = hash01(ix + 1, iy, seed);
    let v01 = hash01(ix, iy + 1, seed);
    let v11 = hash01(ix + 1, iy + 1, seed);
    let top = v00 + (v10 - v00) * sx;
    let bot = v01 + (v11 - v01) * sx;
    top + (bot - top) * sy
}

fn rotate(x: f32, y: f32, angle: f32) -> (f32, f32) {
    let (s, c) = angle.sin_cos();
    (c * x - s * y, s * x + c * y)
}

impl Pattern {
    /// The pattern at point `(x, y)` (texture coordinates, pixels).
    pub fn value(&self, x: f32, y: f32) -> f32 {
        match *self {
            Pattern::Noise {
                cell,
                octaves,
                seed,
            } => {
                let (mut sum, mut amp, mut norm, mut scale) = (0.0, 1.0, 0.0, 1.0 / cell);
                for o in 0..octaves {
                    sum += amp * value_noise(x * scale, y * scale, seed.wrapping_add(o * 7919));
                    norm += amp;
                    amp *= 0.5;
                    scale *= 2.0;
                }
                // Stretch contrast: summed octaves cluster around 0.5.
                ((sum / norm - 0.5) * 2.2 + 0.5).clamp(0.0, 1.0)
            }
            Pattern::Stripes {
                period,
                duty,
                angle,
            } => {
                let (u, _) = rotate(x, y, angle);
                let phase = (u / period).rem_euclid(1.0);
                (phase < duty) as u8 as f32
            }
            Pattern::Checker { cell, angle } => {
                let (u, v) = rotate(x, y, angle);
                let parity = ((u / cell).floor() as i64 + (v / cell).floor() as i64).rem_euclid(2);
                parity as f32
            }
            Pattern::Dots {
                spacing,
                radius,
                seed,
            } => {
                let (gx, gy) = ((x / spacing).floor(), (y / spacing).floor());
                let (ix, iy) = (gx as i32, gy as i32);
                if hash01(ix, iy, seed ^ 0x5bd1) < 0.3 {
                    return 0.0;
                }
                let cx = (gx + 0.2 + 0.6 * hash01(ix, iy, seed)) * spacing;
                let cy = (gy + 0.2 + 0.6 * hash01(ix, iy, seed ^ 0x9e37)) * spacing;
                let r = radius * (0.6 + 0.8 * hash01(ix, iy, seed ^ 0x1234));
                let d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
                (d2 <= r * r) as u8 as f32
            }
        }
    }

    /// A random pattern whose features are around `scale` pixels.
    pub fn random(rng: &mut impl Rng, scale: f32, overlay: bool) -> Self {
        let angle = rng.gen_range(0.0..std::f32::consts::PI);
        let kind = if overlay {
            rng.gen_range(0..3) + 1
        } else {
            rng.gen_range(0..3)
        };
        match kind {
            0 => Pattern::Noise {
                cell: scale * rng.gen_range(1.0..3.0),
                octaves: rng.gen_range(2..5),
                seed: rng.gen(),
            },
            1 => Pattern::Stripes {
                period: scale * rng.gen_range(0.5..1.5),
                duty: rng.gen_range(0.2..0.6),
                angle,
            },
            2 => Pattern::Checker {
                cell: scale * rng.gen_range(0.4..1.2),
                angle,
            },
            _ => Pattern::Dots {
                spacing: scale * rng.gen_range(0.8..2.0),
                radius: scale * rng.gen_range(0.15..0.35),
                seed: rng.gen(),
            },
        }
    }
}

/// A random colour; `dark` picks the lower half of the range, so layers contrast.
fn random_colour(rng: &mut impl Rng, dark: bool) -> [f32; 3] {
    let (lo, hi) = if dark { (0.0, 120.0) } else { (135.0, 255.0) };
    [
        rng.gen_range(lo..hi),
        rng.gen_range(lo..hi),
        rng.gen_range(lo..hi),
    ]
}

impl Texture {
    /// A random two-layer texture with base features around `scale` pixels and the overlay at a
    /// different scale.
    pub fn random(rng: &mut impl Rng, scale: f32) -> Self {
        let dark_first = rng.gen::<bool>();
        let base = Layer {
            pattern: Pattern::random(rng, scale, false),
            a: random_colour(rng, dark_first),
            b: random_colour(rng, !dark_first),
        };
        let overlay_scale = scale
            * if rng.gen::<bool>() {
                rng.gen_range(0.25..0.6)
            } else {
                rng.gen_range(1.5..2.5)
            };
        let pattern = Pattern::random(rng, overlay_scale, true);
        let dark = rng.gen::<bool>();
        let overlay = Layer {
            pattern,
            a: [0.0; 3],
            b: random_colour(rng, dark),
        };
        Self { base, overlay }
    }

    /// RGB in `[0, 255]` at `(x, y)`.
    pub fn colour(&self, x: f32, y: f32) -> [f32; 3] {
        let t = self.base.pattern.value(x, y);
        let mut c = [0.0; 3];
        for (k, ck) in c.iter_mut().enumerate() {
            *ck = self.base.a[k] + (self.base.b[k] - self.base.a[k]) * t;
        }
        if self.overlay.pattern.value(x, y) >= 0.5 {
            c = self.overlay.b;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn patterns_stay_in_range_and_vary() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for overlay in [false, true] {
            for _ in 0..20 {
                let p = Pattern::random(&mut rng, 8.0, overlay);
                let vals: Vec<f32> = (0..400)
                    .map(|i| p.value((i % 20) as f32 * 1.7, (i / 20) as f32 * 1.3))
                    .collect();
                assert!(vals.iter().all(|v| (0.0..=1.0).contains(v)), "{p:?}");
                let (lo, hi) = vals
                    .iter()
                    .fold((1f32, 0f32), |(a, b), &v| (a.min(v), b.max(v)));
                assert!(hi - lo > 0.3, "{p:?} is nearly flat on a 34x26 patch");
            }
        }
    }

    #[test]
    fn noise_is_continuous() {
        let p = Pattern::Noise {
            cell: 10.0,
            octaves: 3,
            seed: 5,
        };
        for i in 0..100 {
            let x = i as f32 * 0.731;
            assert!((p.value(x, 3.3) - p.value(x + 1e-3, 3.3)).abs() < 0.01);
        }
    }
}
