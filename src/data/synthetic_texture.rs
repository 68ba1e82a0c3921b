//! Procedural textures for the synthetic FlyingChairs: continuous functions of a point, so a
//! moved object can be re-sampled exactly at any sub-pixel position in either frame.
//!
//! The textures are built to have natural-image statistics rather than a single period (a
//! checkerboard or stripes of one period give the correlation volume many equal peaks, and a
//! network trained on them learns little flow in minutes):
//! - a colour field: two fractal-noise (fBm) fields, each a sum of value-noise octaves on a
//!   rotated lattice with amplitudes falling by a random gain per octave (a roughly `1/f^β`
//!   spectrum), pick the mix of a three-colour palette; a third, finer field adds grain;
//! - sprinkles: hard-edged ellipses (blobs) at two scales and line segments (strokes), each
//!   element placed at a random position inside its cell of a rotated lattice and present only
//!   in some cells, with its own size, shape and colour. Positions, sizes and colours are
//!   hashes of the cell, so nothing repeats, and the corners, ends and blobs give FAST/ORB,
//!   Harris and DoG detectors plenty to fire on, as the real chairs and Flickr backgrounds do.

use rand::Rng;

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

/// A rotation `(cos, sin)` applied to texture coordinates before a lattice is looked up, so no
/// lattice axis lines up with the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rotation(f32, f32);

impl Rotation {
    fn random(rng: &mut impl Rng) -> Self {
        let (s, c) = rng.gen_range(0.0..std::f32::consts::PI).sin_cos();
        Rotation(c, s)
    }

    fn apply(self, x: f32, y: f32) -> (f32, f32) {
        (self.0 * x - self.1 * y, self.1 * x + self.0 * y)
    }
}

/// Fractal noise: `octaves` value-noise layers, the first of period `cell` pixels, each next
/// one at half the period and `gain` times the amplitude. Values in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Fbm {
    cell: f32,
    octaves: u32,
    gain: f32,
    seed: u32,
    rotation: Rotation,
}

impl Fbm {
    fn random(rng: &mut impl Rng, cell: f32) -> Self {
        Fbm {
            cell,
            octaves: rng.gen_range(3..6),
            gain: rng.gen_range(0.45..0.7),
            seed: rng.gen(),
            rotation: Rotation::random(rng),
        }
    }

    /// The noise at `(x, y)`, contrast-stretched so that summed octaves (which cluster around
    /// 0.5) span most of `[0, 1]`.
    pub fn value(&self, x: f32, y: f32) -> f32 {
        let (x, y) = self.rotation.apply(x, y);
        let (mut sum, mut amp, mut norm, mut scale) = (0.0, 1.0, 0.0, 1.0 / self.cell);
        for o in 0..self.octaves {
            sum += amp * value_noise(x * scale, y * scale, self.seed.wrapping_add(o * 7919));
            norm += amp;
            amp *= self.gain;
            scale *= 2.0;
        }
        ((sum / norm - 0.5) * 2.4 + 0.5).clamp(0.0, 1.0)
    }
}

/// The kind of element a [`Sprinkle`] places in its cells.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Element {
    /// A filled ellipse with semi-axes up to 0.5 of the cell.
    Blob,
    /// A line segment of half-length up to one cell (so only the 3x3 neighbouring cells can
    /// reach a point) and width up to 0.2 of the cell.
    Stroke,
}

/// Elements scattered over a rotated lattice of spacing `cell`: cell `(i, j)` holds one element
/// with probability `density`, at a hashed position inside the cell, with a hashed size, shape
/// and colour. Where elements overlap, the one with the larger hashed depth is in front.
#[derive(Clone, Debug, PartialEq)]
pub struct Sprinkle {
    element: Element,
    cell: f32,
    density: f32,
    seed: u32,
    rotation: Rotation,
}

impl Sprinkle {
    fn random(rng: &mut impl Rng, element: Element, cell: f32) -> Self {
        Sprinkle {
            element,
            cell,
            density: rng.gen_range(0.25..0.7),
            seed: rng.gen(),
            rotation: Rotation::random(rng),
        }
    }

    /// The colour of the front-most element covering `(x, y)`, if any.
    pub fn colour(&self, x: f32, y: f32) -> Option<[f32; 3]> {
        let (u, v) = self.rotation.apply(x / self.cell, y / self.cell);
        // a blob reaches at most half a cell from its own cell: only the 2x2 cells on the
        // point's side can hold one that covers it; a stroke can come from any of the 3x3
        let near = |t: f32| {
            let c = t.floor() as i32;
            match self.element {
                Element::Blob if t - t.floor() < 0.5 => c - 1..=c,
                Element::Blob => c..=c + 1,
                Element::Stroke => c - 1..=c + 1,
            }
        };
        let mut best: Option<(f32, [f32; 3])> = None;
        for j in near(v) {
            for i in near(u) {
                let h = |k: u32| hash01(i, j, self.seed.wrapping_add(k.wrapping_mul(0x9e37_79b9)));
                if h(0) >= self.density {
                    continue;
                }
                let (dx, dy) = (u - i as f32 - h(1), v - j as f32 - h(2));
                let reach = match self.element {
                    Element::Blob => 0.5,
                    Element::Stroke => 1.1,
                };
                if dx * dx + dy * dy > reach * reach {
                    continue;
                }
                let (s, c) = (h(3) * std::f32::consts::PI).sin_cos();
                let (a, b) = (c * dx + s * dy, -s * dx + c * dy);
                let inside = match self.element {
                    Element::Blob => {
                        let (ra, rb) = (0.12 + 0.38 * h(4), 0.12 + 0.38 * h(5));
                        (a / ra).powi(2) + (b / rb).powi(2) <= 1.0
                    }
                    Element::Stroke => {
                        let half = 0.3 + 0.7 * h(4);
                        let width = 0.04 + 0.16 * h(5);
                        let along = a.clamp(-half, half);
                        (a - along).powi(2) + b * b <= 0.25 * width * width
                    }
                };
                if !inside {
                    continue;
                }
                let depth = h(6);
                if best.is_none_or(|(d, _)| depth > d) {
                    best = Some((depth, [255.0 * h(7), 255.0 * h(8), 255.0 * h(9)]));
                }
            }
        }
        best.map(|(_, c)| c)
    }
}

/// A random colour.
fn random_colour(rng: &mut impl Rng) -> [f32; 3] {
    [
        rng.gen_range(0.0..255.0),
        rng.gen_range(0.0..255.0),
        rng.gen_range(0.0..255.0),
    ]
}

/// A colour field with sprinkles painted over it, in texture coordinates (pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    /// Mixed by `mix.0` (first to second colour) and `mix.1` (towards the third).
    palette: [[f32; 3]; 3],
    mix: (Fbm, Fbm),
    /// Fine luminance grain, `±grain_amplitude` grey levels.
    grain: Fbm,
    grain_amplitude: f32,
    /// Painted in order; later sprinkles cover earlier ones.
    sprinkles: Vec<Sprinkle>,
}

impl Texture {
    /// A random texture whose largest structures are around `scale` pixels: colour noise of
    /// period 1-3 `scale`, blobs at `scale` and at 0.3-0.5 `scale`, strokes at 0.5-1.5 `scale`.
    pub fn random(rng: &mut impl Rng, scale: f32) -> Self {
        let palette = [random_colour(rng), random_colour(rng), random_colour(rng)];
        let mut cell = |lo: f32, hi: f32| scale * rng.gen_range(lo..hi);
        let cells = [
            cell(1.0, 3.0),
            cell(1.0, 3.0),
            cell(0.8, 1.4),
            cell(0.5, 1.5),
            cell(0.3, 0.5),
        ];
        let mix = (Fbm::random(rng, cells[0]), Fbm::random(rng, cells[1]));
        let grain_cell = rng.gen_range(1.5..4.0);
        let grain = Fbm::random(rng, grain_cell);
        let mut sprinkles = vec![
            Sprinkle::random(rng, Element::Blob, cells[2]),
            Sprinkle::random(rng, Element::Stroke, cells[3]),
            Sprinkle::random(rng, Element::Blob, cells[4]),
        ];
        // a third of the textures are plainer: no fine blobs
        if rng.gen_range(0..3) == 0 {
            sprinkles.pop();
        }
        Texture {
            palette,
            mix,
            grain,
            grain_amplitude: rng.gen_range(4.0..20.0),
            sprinkles,
        }
    }

    /// RGB in `[0, 255]` at `(x, y)`.
    pub fn colour(&self, x: f32, y: f32) -> [f32; 3] {
        let painted = self.sprinkles.iter().rev().find_map(|s| s.colour(x, y));
        let mut c = painted.unwrap_or_else(|| {
            let (t, u) = (self.mix.0.value(x, y), self.mix.1.value(x, y));
            let p = &self.palette;
            std::array::from_fn(|k| {
                let ab = p[0][k] + (p[1][k] - p[0][k]) * t;
                ab + (p[2][k] - ab) * u * u
            })
        });
        let g = (self.grain.value(x, y) - 0.5) * 2.0 * self.grain_amplitude;
        for ck in &mut c {
            *ck = (*ck + g).clamp(0.0, 255.0);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Pixel values of a texture on a `n x n` grid of step 1.
    fn patch(t: &Texture, n: usize) -> Vec<f32> {
        (0..n * n)
            .map(|i| t.colour((i % n) as f32, (i / n) as f32)[0])
            .collect()
    }

    #[test]
    fn textures_stay_in_range_and_vary() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let t = Texture::random(&mut rng, 12.0);
            let vals = patch(&t, 40);
            assert!(vals.iter().all(|v| (0.0..=255.0).contains(v)));
            let mean = vals.iter().sum::<f32>() / vals.len() as f32;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / vals.len() as f32;
            assert!(var.sqrt() > 8.0, "nearly flat: std {}", var.sqrt());
        }
    }

    #[test]
    fn fbm_is_continuous() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let f = Fbm::random(&mut rng, 10.0);
        for i in 0..100 {
            let x = i as f32 * 0.731;
            assert!((f.value(x, 3.3) - f.value(x + 1e-3, 3.3)).abs() < 0.01);
        }
    }

    /// A texture has no single period: its autocorrelation along a row has no second peak
    /// near the first, as stripes or checkerboards would (their shift by one period
    /// correlates almost perfectly).
    #[test]
    fn textures_are_not_periodic() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10 {
            let t = Texture::random(&mut rng, 10.0);
            let row: Vec<f32> = (0..400).map(|x| t.colour(x as f32, 17.0)[1]).collect();
            let mean = row.iter().sum::<f32>() / row.len() as f32;
            let d: Vec<f32> = row.iter().map(|v| v - mean).collect();
            let corr = |lag: usize| {
                let n = d.len() - lag;
                let num: f32 = (0..n).map(|i| d[i] * d[i + lag]).sum();
                let den: f32 = (0..n).map(|i| d[i] * d[i]).sum();
                num / den.max(1e-6)
            };
            let best = (4..120).map(corr).fold(f32::MIN, f32::max);
            assert!(
                best < 0.8,
                "a shift repeats the texture: correlation {best}"
            );
        }
    }

    #[test]
    fn sprinkles_cover_part_of_the_plane() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let s = Sprinkle::random(&mut rng, Element::Blob, 8.0);
        let n = 80;
        let covered = (0..n * n)
            .filter(|i| s.colour((i % n) as f32, (i / n) as f32).is_some())
            .count();
        let frac = covered as f64 / (n * n) as f64;
        assert!(frac > 0.03 && frac < 0.7, "blob coverage {frac}");
    }
}
