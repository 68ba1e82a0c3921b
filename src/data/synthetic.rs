//! A synthetic FlyingChairs: procedurally textured irregular objects flying over a textured
//! background, each moved by its own random affine transform, with exact per-pixel ground truth.
//! Written in the real dataset's layout so [`crate::data::datasets::chairs`] reads it unchanged.
//!
//! Model (as in Dosovitskiy et al. 2015, with procedural instead of photographed content; the
//! textures are non-periodic, with natural-image statistics, see [`super::synthetic_texture`]): the
//! background and every object carry a texture in their own coordinates; frame 1 places them
//! with poses `P1`, frame 2 with `M ∘ P1`, where `M(p) = c + t + s·R(θ)·(p - c)` is the layer's
//! affine motion about its centre `c`. Objects are drawn in z-order (later ones in front). Frame
//! 1's flow at pixel `p` is `M(p) - p` of the front-most layer covering `p`: the exact motion of
//! what is visible in frame 1, defined also where it becomes occluded in frame 2, like the real
//! dataset's flow. Pixel `(x, y)` samples the scene at the point `(x, y)`.

use super::io::{self, IoError};
use super::keypoints::detect::{detect_mask, Detector};
use super::keypoints::gray::{GrayFormula, GrayMode};
use super::keypoints::{GrayImage, KeyPoint};
use super::synthetic_texture::Texture;
use ndarray::Array3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::f32::consts::PI;
use std::path::{Path, PathBuf};

/// A 2-D affine map `p -> A p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    pub a: [[f32; 2]; 2],
    pub t: [f32; 2],
}

impl Affine {
    /// `p -> c + shift + scale · R(angle) · (p - c)`.
    pub fn about(c: [f32; 2], shift: [f32; 2], angle: f32, scale: f32) -> Self {
        let (s, co) = angle.sin_cos();
        let a = [[scale * co, -scale * s], [scale * s, scale * co]];
        let t = [
            c[0] + shift[0] - a[0][0] * c[0] - a[0][1] * c[1],
            c[1] + shift[1] - a[1][0] * c[0] - a[1][1] * c[1],
        ];
        Self { a, t }
    }

    pub fn apply(&self, p: [f32; 2]) -> [f32; 2] {
        [
            self.a[0][0] * p[0] + self.a[0][1] * p[1] + self.t[0],
            self.a[1][0] * p[0] + self.a[1][1] * p[1] + self.t[1],
        ]
    }

    /// The inverse map (the matrices used here are similarity transforms, never singular).
    pub fn inverse(&self) -> Self {
        let [[a, b], [c, d]] = self.a;
        let det = a * d - b * c;
        let ai = [[d / det, -b / det], [-c / det, a / det]];
        let t = [
            -(ai[0][0] * self.t[0] + ai[0][1] * self.t[1]),
            -(ai[1][0] * self.t[0] + ai[1][1] * self.t[1]),
        ];
        Self { a: ai, t }
    }
}

/// An irregular star-convex object: radius `R(1 + Σ a_k cos(kφ + φ_k))` around its centre.
#[derive(Clone, Debug, PartialEq)]
struct Object {
    centre: [f32; 2],
    radius: f32,
    harmonics: Vec<(f32, f32, f32)>,
    texture: Texture,
    tex_offset: [f32; 2],
    motion: Affine,
    inverse_motion: Affine,
}

impl Object {
    /// Does the object at its frame-1 pose cover point `p` (frame-1 coordinates)?
    fn covers(&self, p: [f32; 2]) -> bool {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        // the outline lies between R(1 - Σa) and R(1 + Σa): decide most points without trig
        let d2 = dx * dx + dy * dy;
        let spread: f32 = self.harmonics.iter().map(|h| h.1).sum();
        if d2 > (self.radius * (1.0 + spread)).powi(2) {
            return false;
        }
        if d2 < (self.radius * (1.0 - spread)).powi(2) {
            return true;
        }
        let phi = dy.atan2(dx);
        let r = self.radius
            * (1.0
                + self
                    .harmonics
                    .iter()
                    .map(|&(k, a, ph)| a * (k * phi + ph).cos())
                    .sum::<f32>());
        d2 <= r * r
    }

    fn colour(&self, p: [f32; 2]) -> [f32; 3] {
        self.texture.colour(
            p[0] - self.centre[0] + self.tex_offset[0],
            p[1] - self.centre[1] + self.tex_offset[1],
        )
    }
}

/// One synthetic scene: a moving background and objects in z-order (last in front).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    height: usize,
    width: usize,
    background: Texture,
    bg_motion: Affine,
    bg_inverse: Affine,
    objects: Vec<Object>,
}

/// A uniformly random direction whose length is log-normal: `median * exp(0.6 z)`, `z ~ N(0, 1)`,
/// clipped to `[lo, hi]`. FlyingChairs' displacements are heavy-tailed in the same way: most are
/// small, a few are many times the median (Dosovitskiy et al. 2015, Fig. 4).
fn random_shift(rng: &mut impl Rng, median: f32, lo: f32, hi: f32) -> [f32; 2] {
    let z: f32 = rng.sample(rand_distr::StandardNormal);
    let len = (median * (0.6 * z).exp()).clamp(lo, hi);
    let dir = rng.gen_range(-PI..PI);
    [len * dir.cos(), len * dir.sin()]
}

impl Scene {
    /// A random scene of `height x width`. Sizes are fractions of the frame, so the statistics
    /// stay the same at any size (a heavy-tailed, FlyingChairs-like distribution of
    /// displacements, scaled to the frame):
    /// - the background moves by a median 1.5 % of the width (at most 10 %), rotates up to ±3°
    ///   and scales by 0.95-1.05;
    /// - 3 to 7 objects with radii 12-30 % of the short side move by a median 3 % of the
    ///   width (at least 0.5 px, at most 20 %), rotate up to ±10° and scale by 0.9-1.1.
    ///
    /// At 96x128 the mean flow magnitude is about 3 px with a tail to about 20 px.
    pub fn random(height: usize, width: usize, rng: &mut impl Rng) -> Self {
        let (h, w) = (height as f32, width as f32);
        let short = h.min(w);
        let background = Texture::random(rng, (short / 6.0).max(2.0));
        let bg_motion = Affine::about(
            [w / 2.0, h / 2.0],
            random_shift(rng, 0.015 * w, 0.0, 0.10 * w),
            rng.gen_range(-3.0..3.0f32).to_radians(),
            rng.gen_range(0.95..1.05),
        );
        let n = rng.gen_range(3..=7);
        let objects = (0..n)
            .map(|_| {
                let centre = [rng.gen_range(0.0..w), rng.gen_range(0.0..h)];
                let radius = short * rng.gen_range(0.12..0.30);
                let harmonics: Vec<(f32, f32, f32)> = (2..=5)
                    .map(|k| (k as f32, rng.gen_range(0.0..0.12), rng.gen_range(-PI..PI)))
                    .collect();
                let texture = Texture::random(rng, (radius / 2.0).max(2.0));
                let tex_offset = [rng.gen_range(-500.0..500.0), rng.gen_range(-500.0..500.0)];
                let motion = Affine::about(
                    centre,
                    random_shift(rng, 0.03 * w, 0.5, 0.2 * w),
                    rng.gen_range(-10.0..10.0f32).to_radians(),
                    rng.gen_range(0.9..1.1),
                );
                Object {
                    centre,
                    radius,
                    harmonics,
                    texture,
                    tex_offset,
                    inverse_motion: motion.inverse(),
                    motion,
                }
            })
            .collect();
        Self {
            height,
            width,
            background,
            bg_motion,
            bg_inverse: bg_motion.inverse(),
            objects,
        }
    }

    /// Frame 1 at point `p`: the visible layer (0 = background, `k + 1` = object `k`), its
    /// colour, and where that layer's point is in frame 2.
    pub fn frame1_at(&self, p: [f32; 2]) -> (usize, [f32; 3], [f32; 2]) {
        match self
            .objects
            .iter()
            .enumerate()
            .rev()
            .find(|(_, o)| o.covers(p))
        {
            Some((k, o)) => (k + 1, o.colour(p), o.motion.apply(p)),
            None => (
                0,
                self.background.colour(p[0], p[1]),
                self.bg_motion.apply(p),
            ),
        }
    }

    /// Where the point `p` of frame 1's visible layer is in frame 2 ([`Self::frame1_at`]
    /// without the colour).
    pub fn motion_at(&self, p: [f32; 2]) -> [f32; 2] {
        match self.objects.iter().rev().find(|o| o.covers(p)) {
            Some(o) => o.motion.apply(p),
            None => self.bg_motion.apply(p),
        }
    }

    /// Frame 2 at point `p`: each layer is pulled back to its frame-1 pose; front-most wins.
    pub fn frame2_at(&self, p: [f32; 2]) -> (usize, [f32; 3]) {
        self.objects
            .iter()
            .enumerate()
            .rev()
            .map(|(k, o)| (k, o, o.inverse_motion.apply(p)))
            .find(|(_, o, q)| o.covers(*q))
            .map(|(k, o, q)| (k + 1, o.colour(q)))
            .unwrap_or_else(|| {
                let q = self.bg_inverse.apply(p);
                (0, self.background.colour(q[0], q[1]))
            })
    }

    /// Renders frame 1, frame 2 and frame 1's flow. A pixel's colour is the mean of 2x2
    /// samples at `(x ± 1/4, y ± 1/4)` (anti-aliased edges, so sub-pixel motion shows in the
    /// frames); its flow is the motion of the point `(x, y)`.
    pub fn render(&self) -> (Array3<u8>, Array3<u8>, Array3<f32>) {
        const OFFSETS: [[f32; 2]; 4] = [[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]];
        let (h, w) = (self.height, self.width);
        let mut img1 = Array3::<u8>::zeros((h, w, 3));
        let mut img2 = Array3::<u8>::zeros((h, w, 3));
        let mut flow = Array3::<f32>::zeros((h, w, 2));
        for y in 0..h {
            for x in 0..w {
                let p = [x as f32, y as f32];
                let (mut c1, mut c2) = ([0.0f32; 3], [0.0f32; 3]);
                for o in OFFSETS {
                    let q = [p[0] + o[0], p[1] + o[1]];
                    let (a, b) = (self.frame1_at(q).1, self.frame2_at(q).1);
                    for c in 0..3 {
                        c1[c] += a[c] / 4.0;
                        c2[c] += b[c] / 4.0;
                    }
                }
                let moved = self.motion_at(p);
                for c in 0..3 {
                    img1[[y, x, c]] = to_byte(c1[c]);
                    img2[[y, x, c]] = to_byte(c2[c]);
                }
                flow[[y, x, 0]] = moved[0] - p[0];
                flow[[y, x, 1]] = moved[1] - p[1];
            }
        }
        (img1, img2, flow)
    }
}

fn to_byte(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthConfig {
    pub pairs: usize,
    pub height: usize,
    pub width: usize,
    pub seed: u64,
    /// Fraction of pairs marked 2 (= val) in the split file, chosen at random.
    pub val_fraction: f64,
}

/// The RNG of pair `index`: pairs are independent, so generation parallelises deterministically.
fn pair_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64 + 1);
    rng
}

/// Pair `index` of the synthetic dataset with `seed`: `(img1, img2, flow)`.
pub fn synth_pair(
    height: usize,
    width: usize,
    seed: u64,
    index: usize,
) -> (Array3<u8>, Array3<u8>, Array3<f32>) {
    Scene::random(height, width, &mut pair_rng(seed, index)).render()
}

/// `DIR/FlyingChairs_release`, the dataset root the chairs loader takes.
pub fn chairs_root(out: &Path) -> PathBuf {
    out.join("FlyingChairs_release")
}

/// The split: pair `i` is val (2) for `round(pairs * val_fraction)` seeded-random pairs, else 1.
pub fn split_flags(cfg: &SynthConfig) -> Vec<u8> {
    let n_val =
        ((cfg.pairs as f64 * cfg.val_fraction.clamp(0.0, 1.0)).round() as usize).min(cfg.pairs);
    let mut idx: Vec<usize> = (0..cfg.pairs).collect();
    idx.shuffle(&mut pair_rng(cfg.seed, usize::MAX - 1));
    let mut flags = vec![1u8; cfg.pairs];
    for &i in &idx[..n_val] {
        flags[i] = 2;
    }
    flags
}

/// Writes the dataset: `DIR/FlyingChairs_release/data/NNNNN_img1.ppm`, `NNNNN_img2.ppm`,
/// `NNNNN_flow.flo` (numbered from 00001 as the real set), and
/// `DIR/FlyingChairs_release/FlyingChairs_train_val.txt` where FocusFlow's loader reads it.
pub fn write_chairs(out: &Path, cfg: &SynthConfig) -> Result<PathBuf, IoError> {
    let root = chairs_root(out);
    let data = root.join("data");
    std::fs::create_dir_all(&data).map_err(|error| IoError::Io {
        path: data.clone(),
        error,
    })?;
    (0..cfg.pairs).into_par_iter().try_for_each(|i| {
        let (img1, img2, flow) = synth_pair(cfg.height, cfg.width, cfg.seed, i);
        let stem = data.join(format!("{:05}", i + 1));
        io::write_ppm(
            &PathBuf::from(format!("{}_img1.ppm", stem.display())),
            &img1.view(),
        )?;
        io::write_ppm(
            &PathBuf::from(format!("{}_img2.ppm", stem.display())),
            &img2.view(),
        )?;
        io::write_flo(
            &PathBuf::from(format!("{}_flow.flo", stem.display())),
            &flow.view(),
        )
    })?;
    let split: String = split_flags(cfg).iter().map(|f| format!("{f}\n")).collect();
    let split_path = root.join(super::datasets::chairs::SPLIT_FILE);
    std::fs::write(&split_path, split).map_err(|error| IoError::Io {
        path: split_path,
        error,
    })?;
    Ok(root)
}

/// The hook for key-point masks: runs `detector` on every frame of the chairs tree at `out`
/// and writes `DIR/mask/FlyingChairs_release/<kind>/NNNNN_img{1,2}.png`, the official layout.
/// `detector` receives the RGB frame as decoded from the `.ppm`. Returns the number of masks.
pub fn write_chairs_masks<D>(out: &Path, kind: &str, detector: D) -> Result<usize, IoError>
where
    D: Fn(&Array3<u8>) -> Vec<KeyPoint> + Sync,
{
    write_masks_with(out, kind, |_, img| {
        let (h, w, _) = img.dim();
        Ok(crate::data::keypoints::mask::points_to_mask(
            &detector(img),
            h,
            w,
        ))
    })
}

/// [`write_chairs_masks`] with one of the paper's detectors, on the gray image the official
/// `scripts/maskGenerate.py` sees (`cv.imread(ppm, 0)`, the PNM formula).
pub fn write_chairs_detector_masks(out: &Path, detector: Detector) -> Result<usize, IoError> {
    let formula = GrayFormula::for_path(GrayMode::Imread, Path::new("frame.ppm"));
    write_masks_with(out, detector.mask_type(), |path, img| {
        detect_mask(img, detector, formula).map_err(|e| IoError::Format {
            path: path.to_path_buf(),
            problem: format!("{} detection failed: {e}", detector.mask_type()),
        })
    })
}

/// Writes `mask(frame path, RGB frame)` for every `.ppm` of the chairs tree at `out`.
fn write_masks_with<M>(out: &Path, kind: &str, mask: M) -> Result<usize, IoError>
where
    M: Fn(&Path, &Array3<u8>) -> Result<GrayImage, IoError> + Sync,
{
    let data = chairs_root(out).join("data");
    let dir = out.join("mask").join("FlyingChairs_release").join(kind);
    std::fs::create_dir_all(&dir).map_err(|error| IoError::Io {
        path: dir.clone(),
        error,
    })?;
    let rd = std::fs::read_dir(&data).map_err(|error| IoError::Io {
        path: data.clone(),
        error,
    })?;
    let frames: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "ppm"))
        .collect();
    frames.par_iter().try_for_each(|p| {
        let m = mask(p, &io::read_rgb(p)?)?;
        let name = p.with_extension("png");
        let name = name.file_name().map(PathBuf::from).unwrap_or_default();
        io::write_png_gray(&dir.join(name), &m.view())
    })?;
    Ok(frames.len())
}

#[cfg(test)]
#[path = "synthetic_tests.rs"]
mod tests;
