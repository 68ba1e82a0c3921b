//! Photometric augmentation: torchvision's `ColorJitter` applied to PIL images, as RAFT's
//! augmentors call it.
//!
//! `ColorJitter(brightness=b, contrast=c, saturation=s, hue=h)` draws one factor per transform
//! (`U(1-b, 1+b)`, `U(1-c, 1+c)`, `U(1-s, 1+s)`, `U(-h, h)`) and applies the four transforms in
//! a random order (`torch.randperm(4)`). On PIL images each of the first three is
//! `ImageEnhance.*.enhance(f)`, i.e. `Image.blend(degenerate, img, f)`, where the degenerate
//! image is black (brightness), the rounded mean grey level of the whole image (contrast) or the
//! image's own grey version (saturation); PIL's blend truncates toward zero and clamps to
//! `[0, 255]`. Hue converts to PIL's 8-bit HSV, adds `uint8(h * 255)` to the hue byte with
//! wrap-around, and converts back.
//!
//! RAFT jitters the two frames "symmetrically" by stacking them vertically into one PIL image, so
//! both get the same factors and the contrast mean is taken over both; [`ColorJitter::apply`]
//! takes a slice of images for exactly that reason.

use ndarray::{Array3, Axis};
use rand::seq::SliceRandom;
use rand::Rng;

/// The four jitter strengths of torchvision's `ColorJitter`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorJitter {
    pub brightness: f64,
    pub contrast: f64,
    pub saturation: f64,
    pub hue: f64,
}

/// PIL's `L` conversion: ITU-R 601-2 luma in 16-bit fixed point, rounded.
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 * 19595 + g as u32 * 38470 + b as u32 * 7471 + 0x8000) >> 16) as u8
}

/// PIL's `Image.blend(a, b, alpha)` for one byte: `a + alpha (b - a)`, truncated and clamped.
fn blend(a: f32, b: u8, alpha: f32) -> u8 {
    let t = a + alpha * (b as f32 - a);
    if t <= 0.0 {
        0
    } else if t >= 255.0 {
        255
    } else {
        t as u8
    }
}

impl ColorJitter {
    /// `ColorJitter(brightness, contrast, saturation, hue)`.
    pub fn new(brightness: f64, contrast: f64, saturation: f64, hue: f64) -> Self {
        Self {
            brightness,
            contrast,
            saturation,
            hue,
        }
    }

    /// Draws one set of factors and the order, then applies them to every image in `images`
    /// as if they were one stacked PIL image (the contrast mean is over all of them).
    pub fn apply(&self, images: &mut [&mut Array3<u8>], rng: &mut impl Rng) {
        let mut order = [0usize, 1, 2, 3];
        order.shuffle(rng);
        // torchvision: factors from U(max(0, 1 - x), 1 + x), hue from U(-h, h).
        let mut factor = |x: f64| super::uniform(rng, (1.0 - x).max(0.0), 1.0 + x) as f32;
        let (b, c, s) = (
            factor(self.brightness),
            factor(self.contrast),
            factor(self.saturation),
        );
        let h = super::uniform(rng, -self.hue, self.hue);
        // torchvision skips a transform whose strength is 0 (its parameter becomes None).
        for step in order {
            match step {
                0 if self.brightness > 0.0 => adjust_brightness(images, b),
                1 if self.contrast > 0.0 => adjust_contrast(images, c),
                2 if self.saturation > 0.0 => adjust_saturation(images, s),
                3 if self.hue > 0.0 => adjust_hue(images, h),
                _ => {}
            }
        }
    }
}

/// `ImageEnhance.Brightness`: blend with black.
fn adjust_brightness(images: &mut [&mut Array3<u8>], f: f32) {
    for img in images.iter_mut() {
        img.mapv_inplace(|v| blend(0.0, v, f));
    }
}

/// `ImageEnhance.Contrast`: blend with the constant `int(mean(L) + 0.5)`.
fn adjust_contrast(images: &mut [&mut Array3<u8>], f: f32) {
    let (mut sum, mut count) = (0u64, 0u64);
    for img in images.iter() {
        for px in img.lanes(Axis(2)) {
            sum += luma(px[0], px[1], px[2]) as u64;
            count += 1;
        }
    }
    if count == 0 {
        return;
    }
    let mean = ((sum as f64 / count as f64) + 0.5).floor() as f32;
    for img in images.iter_mut() {
        img.mapv_inplace(|v| blend(mean, v, f));
    }
}

/// `ImageEnhance.Color`: blend with the image's own grey version.
fn adjust_saturation(images: &mut [&mut Array3<u8>], f: f32) {
    for img in images.iter_mut() {
        for mut px in img.lanes_mut(Axis(2)) {
            let grey = luma(px[0], px[1], px[2]) as f32;
            for ch in 0..3 {
                px[ch] = blend(grey, px[ch], f);
            }
        }
    }
}

/// `F.adjust_hue` on a PIL image: hue byte shifted by `uint8(h * 255)` modulo 256.
fn adjust_hue(images: &mut [&mut Array3<u8>], h: f64) {
    let shift = ((h * 255.0) as i32).rem_euclid(256) as u8;
    for img in images.iter_mut() {
        for mut px in img.lanes_mut(Axis(2)) {
            let [hh, s, v] = rgb_to_hsv([px[0], px[1], px[2]]);
            let rgb = hsv_to_rgb([hh.wrapping_add(shift), s, v]);
            for ch in 0..3 {
                px[ch] = rgb[ch];
            }
        }
    }
}

/// PIL's `rgb2hsv` (libImaging/Convert.c): all three channels scaled to bytes, truncated.
pub fn rgb_to_hsv([r, g, b]: [u8; 3]) -> [u8; 3] {
    let maxc = r.max(g).max(b);
    let minc = r.min(g).min(b);
    if maxc == minc {
        return [0, 0, maxc];
    }
    let (rf, gf, bf) = (r as f32, g as f32, b as f32);
    let cr = (maxc - minc) as f32;
    let s = cr / maxc as f32;
    let rc = (maxc as f32 - rf) / cr;
    let gc = (maxc as f32 - gf) / cr;
    let bc = (maxc as f32 - bf) / cr;
    let h = if r == maxc {
        bc - gc
    } else if g == maxc {
        2.0 + rc - bc
    } else {
        4.0 + gc - rc
    };
    let h = (h / 6.0 + 1.0) % 1.0;
    let to_byte = |x: f32| (x * 255.0).clamp(0.0, 255.0) as u8;
    [to_byte(h), to_byte(s), maxc]
}

/// PIL's `hsv2rgb`: six sectors, `p, q, t` rounded to bytes.
pub fn hsv_to_rgb([h, s, v]: [u8; 3]) -> [u8; 3] {
    if s == 0 {
        return [v, v, v];
    }
    let hf = h as f32 * 6.0 / 255.0;
    let i = hf.floor();
    let f = hf - i;
    let fs = s as f32 / 255.0;
    let vf = v as f32;
    let byte = |x: f32| x.round().clamp(0.0, 255.0) as u8;
    let p = byte(vf * (1.0 - fs));
    let q = byte(vf * (1.0 - fs * f));
    let t = byte(vf * (1.0 - fs * (1.0 - f)));
    match (i as i32) % 6 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn hsv_matches_pil() {
        // Pillow:
        //   a = np.array([[[200,30,90],[10,250,40],[5,6,200],[128,128,128],[255,0,0]]], np.uint8)
        //   h = np.array(Image.fromarray(a).convert('HSV'))
        //   np.array(Image.fromarray(h, 'HSV').convert('RGB'))
        let rgb = [
            [200, 30, 90],
            [10, 250, 40],
            [5, 6, 200],
            [128, 128, 128],
            [255, 0, 0],
        ];
        let hsv = [
            [240, 216, 200],
            [90, 244, 250],
            [169, 248, 200],
            [0, 0, 128],
            [0, 255, 255],
        ];
        let back = [
            [200, 31, 90],
            [11, 250, 39],
            [5, 10, 200],
            [128, 128, 128],
            [255, 0, 0],
        ];
        for k in 0..5 {
            assert_eq!(rgb_to_hsv(rgb[k]), hsv[k], "rgb_to_hsv({:?})", rgb[k]);
            assert_eq!(hsv_to_rgb(hsv[k]), back[k], "hsv_to_rgb({:?})", hsv[k]);
        }
    }

    #[test]
    fn single_adjustments_match_torchvision() {
        // Expected values: scripts/color_jitter_fixture.py (torchvision.transforms.functional on PIL).
        let img = Array3::from_shape_fn((4, 5, 3), |(y, x, c)| {
            ((37 * y + 11 * x + 70 * c) % 256) as u8
        });
        type Adjust = fn(&mut [&mut Array3<u8>]);
        let cases: [(&str, Adjust, Vec<u8>); 5] = [
            (
                "brightness 1.3",
                |i| adjust_brightness(i, 1.3),
                vec![
                    0, 91, 182, 14, 105, 196, 28, 119, 210, 42, 133, 224, 57, 148, 239, 48, 139,
                    230, 62, 153, 244, 76, 167, 255, 91, 182, 255, 105, 196, 255, 96, 187, 255,
                    110, 201, 255, 124, 215, 255, 139, 230, 255, 153, 244, 2, 144, 235, 255, 158,
                    249, 7, 172, 255, 22, 187, 255, 36, 201, 255, 50,
                ],
            ),
            (
                "contrast 0.7",
                |i| adjust_contrast(i, 0.7),
                vec![
                    38, 87, 136, 45, 94, 143, 53, 102, 151, 61, 110, 159, 68, 117, 166, 64, 113,
                    162, 71, 120, 169, 79, 128, 177, 87, 136, 185, 94, 143, 192, 89, 138, 187, 97,
                    146, 195, 105, 154, 203, 113, 162, 211, 120, 169, 39, 115, 164, 213, 123, 172,
                    42, 131, 180, 50, 138, 187, 57, 146, 195, 65,
                ],
            ),
            (
                "saturation 1.4",
                |i| adjust_saturation(i, 1.4),
                vec![
                    0, 75, 173, 0, 86, 184, 0, 97, 195, 10, 108, 206, 21, 119, 217, 14, 112, 210,
                    25, 123, 221, 36, 134, 232, 47, 145, 243, 58, 156, 254, 51, 149, 247, 62, 160,
                    255, 73, 171, 255, 84, 182, 255, 106, 204, 0, 88, 186, 255, 110, 208, 0, 121,
                    219, 0, 132, 230, 0, 143, 241, 0,
                ],
            ),
            (
                "hue 0.1",
                |i| adjust_hue(i, 0.1),
                vec![
                    10, 0, 140, 21, 11, 151, 32, 22, 162, 43, 33, 173, 54, 44, 184, 47, 37, 177,
                    58, 49, 188, 69, 59, 199, 80, 70, 210, 91, 81, 221, 85, 75, 214, 95, 86, 225,
                    106, 96, 236, 117, 108, 247, 11, 188, 2, 121, 111, 251, 15, 192, 6, 26, 203,
                    18, 37, 214, 29, 48, 225, 40,
                ],
            ),
            (
                "hue -0.13",
                |i| adjust_hue(i, -0.13),
                vec![
                    0, 140, 99, 11, 151, 110, 22, 162, 121, 33, 173, 132, 44, 184, 143, 37, 177,
                    136, 49, 188, 147, 59, 199, 158, 70, 210, 169, 81, 221, 180, 75, 214, 173, 86,
                    225, 184, 96, 236, 195, 108, 247, 206, 188, 111, 2, 111, 251, 210, 192, 115, 6,
                    203, 127, 18, 214, 138, 29, 225, 149, 40,
                ],
            ),
        ];
        for (name, adjust, want) in cases {
            let mut out = img.clone();
            adjust(&mut [&mut out]);
            assert_eq!(out.iter().copied().collect::<Vec<u8>>(), want, "{name}");
        }
    }

    #[test]
    fn brightness_only_scales_and_truncates() {
        let mut img = Array3::from_shape_fn((2, 3, 3), |(y, x, c)| (40 * y + 20 * x + c) as u8);
        let orig = img.clone();
        adjust_brightness(&mut [&mut img], 1.5);
        for (a, b) in img.iter().zip(orig.iter()) {
            assert_eq!(*a, ((*b as f32) * 1.5).min(255.0) as u8);
        }
    }

    #[test]
    fn symmetric_jitter_gives_equal_frames_equal_results() {
        let img = Array3::from_shape_fn((8, 9, 3), |(y, x, c)| (17 * y + 11 * x + 70 * c) as u8);
        let (mut a, mut b) = (img.clone(), img.clone());
        let jitter = ColorJitter::new(0.4, 0.4, 0.4, 0.5 / super::super::RAFT_PI);
        jitter.apply(&mut [&mut a, &mut b], &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert_ne!(a, img, "jitter with these strengths changes the image");
    }
}
