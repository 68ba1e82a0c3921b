//! Augmentation keeps frames, flow, validity and masks consistent.

use super::*;
use ndarray::{Array2, Array3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A smooth colour field, the "scene" frame 2 shows.
fn scene(x: f32, y: f32) -> [f32; 3] {
    [
        128.0 + 90.0 * (0.11 * x + 0.05 * y).sin(),
        128.0 + 90.0 * (0.07 * y - 0.04 * x).cos(),
        128.0 + 60.0 * (0.06 * (x + y)).sin(),
    ]
}

/// Affine ground-truth flow.
fn gt_flow(x: f32, y: f32) -> [f32; 2] {
    [3.5 + 0.03 * x - 0.01 * y, -2.25 + 0.02 * y]
}

/// A pair with `img1(p) = img2(p + flow(p))` exactly (both frames sampled from `scene`).
fn smooth_pair(h: usize, w: usize) -> Sample {
    let px = |c: [f32; 3]| c.map(|v| v.round() as u8);
    let img2 = Array3::from_shape_fn((h, w, 3), |(y, x, c)| px(scene(x as f32, y as f32))[c]);
    let img1 = Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
        let f = gt_flow(x as f32, y as f32);
        px(scene(x as f32 + f[0], y as f32 + f[1]))[c]
    });
    let flow = Array3::from_shape_fn((h, w, 2), |(y, x, c)| gt_flow(x as f32, y as f32)[c]);
    Sample {
        img1,
        img2,
        flow,
        valid: Array2::from_elem((h, w), true),
        mask1: None,
        mask2: None,
    }
}

/// Bilinear sample of channel `c` (None outside the image).
fn bilinear(img: &Array3<u8>, x: f32, y: f32, c: usize) -> Option<f32> {
    let (h, w, _) = img.dim();
    if x < 0.0 || y < 0.0 || x > (w - 1) as f32 || y > (h - 1) as f32 {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let g = |yy: usize, xx: usize| img[[yy, xx, c]] as f32;
    let top = g(y0, x0) * (1.0 - fx) + g(y0, x1) * fx;
    let bot = g(y1, x0) * (1.0 - fx) + g(y1, x1) * fx;
    Some(top * (1.0 - fy) + bot * fy)
}

/// Mean |img1(p) - img2(p + sign * flow(p))| over valid pixels whose target is inside, and the
/// number of such pixels.
fn warp_error(s: &Sample, sign: f32) -> (f32, usize) {
    let (mut sum, mut n) = (0.0, 0usize);
    for ((y, x), &v) in s.valid.indexed_iter() {
        if !v {
            continue;
        }
        let (tx, ty) = (
            x as f32 + sign * s.flow[[y, x, 0]],
            y as f32 + sign * s.flow[[y, x, 1]],
        );
        for c in 0..3 {
            if let Some(v2) = bilinear(&s.img2, tx, ty, c) {
                sum += (s.img1[[y, x, c]] as f32 - v2).abs();
                n += 1;
            }
        }
    }
    (sum / n.max(1) as f32, n)
}

#[test]
fn dense_augmentation_keeps_img2_warped_by_flow_equal_to_img1() {
    let pair = smooth_pair(60, 80);
    let (base, _) = warp_error(&pair, 1.0);
    assert!(base < 1.0, "the fixture itself is consistent: {base}");
    let mut aug = FlowAugmentor::dense(AugParams::chairs((40, 56)));
    aug.eraser_aug_prob = 0.0; // the eraser deliberately breaks frame 2
    aug.asymmetric_color_aug_prob = 0.0; // so does per-frame jitter
    for seed in 0..16 {
        let out = aug
            .apply(pair.clone(), &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap();
        assert_eq!(out.img1.dim(), (40, 56, 3));
        assert_eq!(out.flow.dim(), (40, 56, 2));
        let (err, n) = warp_error(&out, 1.0);
        let (wrong, _) = warp_error(&out, -1.0);
        assert!(n > 1000, "seed {seed}: only {n} comparable pixels");
        assert!(err < 2.5, "seed {seed}: warp error {err}");
        assert!(
            wrong > 3.0 * err,
            "seed {seed}: reversed flow should not match ({wrong} vs {err})"
        );
    }
}

#[test]
fn sparse_augmentation_keeps_flow_on_valid_points_only() {
    let mut pair = smooth_pair(60, 80);
    pair.valid = Array2::from_shape_fn((60, 80), |(y, x)| (x * 7 + y * 13) % 10 < 3);
    for ((y, x), v) in pair.valid.indexed_iter() {
        if !v {
            pair.flow[[y, x, 0]] = 0.0;
            pair.flow[[y, x, 1]] = 0.0;
        }
    }
    let n_valid = pair.valid.iter().filter(|&&v| v).count() as f64;
    let mut aug = FlowAugmentor::sparse(AugParams::kitti_in_mix((36, 48)));
    aug.eraser_aug_prob = 0.0;
    for seed in 0..16 {
        let out = aug
            .apply(pair.clone(), &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap();
        let (err, n) = warp_error(&out, 1.0);
        assert!(n > 100, "seed {seed}: {n}");
        assert!(err < 2.5, "seed {seed}: warp error {err}");
        // Invalid pixels carry no flow, and re-gridding never creates validity: at most the
        // crop's share of the (at most one per target cell) scattered points.
        for ((y, x), &v) in out.valid.indexed_iter() {
            if !v {
                assert_eq!((out.flow[[y, x, 0]], out.flow[[y, x, 1]]), (0.0, 0.0));
            }
        }
        let kept = out.valid.iter().filter(|&&v| v).count() as f64;
        assert!(
            kept <= n_valid,
            "seed {seed}: {kept} valid after, {n_valid} before"
        );
    }
}

#[test]
fn dense_validity_is_rederived_from_the_augmented_flow() {
    let mut pair = smooth_pair(40, 40);
    for y in 0..40 {
        for x in 0..10 {
            pair.flow[[y, x, 0]] = 1e10; // Middlebury "unknown"
        }
    }
    let mut aug = FlowAugmentor::dense(AugParams::chairs((30, 30)));
    aug.spatial_aug_prob = 0.0;
    aug.params.do_flip = false;
    let out = aug.apply(pair, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    for ((y, x), &v) in out.valid.indexed_iter() {
        assert_eq!(v, out.flow[[y, x, 0]].abs() < 1000.0, "({y}, {x})");
    }
    // Without resizing the crop starts at x0 < 10, so some unknown columns remain.
    assert!(out.valid.iter().any(|&v| !v));
}

/// Frames with unique-colour 7x7 patches on black, and masks with one point per patch centre.
fn patch_pair(h: usize, w: usize) -> (Sample, Vec<[u8; 3]>) {
    let mut img = Array3::<u8>::zeros((h, w, 3));
    let mut mask = Array2::<u8>::zeros((h, w));
    let mut colours = Vec::new();
    for (k, (cy, cx)) in (0..4)
        .flat_map(|i| (0..5).map(move |j| (6 + 12 * i, 6 + 14 * j)))
        .enumerate()
    {
        let col = [
            40 + 10 * k as u8,
            250 - 9 * k as u8,
            if k % 2 == 0 { 60 } else { 200 },
        ];
        colours.push(col);
        for y in cy - 3..=cy + 3 {
            for x in cx - 3..=cx + 3 {
                for c in 0..3 {
                    img[[y, x, c]] = col[c];
                }
            }
        }
        mask[[cy, cx]] = 255;
    }
    let s = Sample {
        img1: img.clone(),
        img2: img,
        flow: Array3::zeros((h, w, 2)),
        valid: Array2::from_elem((h, w), true),
        mask1: Some(mask.clone()),
        mask2: Some(mask),
    };
    (s, colours)
}

/// Every mask pixel is 0 or 255, and each 255 sits on the patch of a distinct key point.
fn check_mask_points(img: &Array3<u8>, mask: &Array2<u8>, colours: &[[u8; 3]]) -> usize {
    let mut seen = std::collections::HashSet::new();
    for ((y, x), &m) in mask.indexed_iter() {
        assert!(m == 0 || m == 255, "mask value {m}");
        if m == 255 {
            let px = [img[[y, x, 0]], img[[y, x, 1]], img[[y, x, 2]]];
            let k = colours.iter().position(|c| {
                c.iter()
                    .zip(px)
                    .all(|(a, b)| (*a as i32 - b as i32).abs() <= 2)
            });
            let k = k.unwrap_or_else(|| {
                panic!("mask point ({y}, {x}) on {px:?}, not on a key-point patch")
            });
            assert!(seen.insert(k), "key point {k} appears twice");
        }
    }
    seen.len()
}

#[test]
fn masks_stay_binary_points_on_their_key_points() {
    let (pair, colours) = patch_pair(50, 72);
    for sparse in [false, true] {
        let params = AugParams {
            crop_size: (40, 56),
            min_scale: -0.5,
            max_scale: 1.0,
            do_flip: true,
        };
        let mut aug = if sparse {
            FlowAugmentor::sparse(params)
        } else {
            FlowAugmentor::dense(params)
        };
        aug.photo_aug = color::ColorJitter::new(0.0, 0.0, 0.0, 0.0); // colours identify patches
        aug.eraser_aug_prob = 0.0;
        aug.mask_aug = MaskAug::Points;
        let mut total = 0;
        for seed in 0..20 {
            let out = aug
                .apply(pair.clone(), &mut ChaCha8Rng::seed_from_u64(seed))
                .unwrap();
            let (m1, m2) = (out.mask1.as_ref().unwrap(), out.mask2.as_ref().unwrap());
            assert_eq!(m1.dim(), (40, 56));
            total += check_mask_points(&out.img1, m1, &colours);
            total += check_mask_points(&out.img2, m2, &colours);
        }
        assert!(total > 20 * 2 * 5, "too few key points survived: {total}");
    }
}

#[test]
fn too_small_images_are_an_error_not_a_panic() {
    let pair = smooth_pair(10, 12);
    let mut aug = FlowAugmentor::dense(AugParams::chairs((16, 16)));
    aug.spatial_aug_prob = 0.0;
    let err = aug
        .apply(pair, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap_err();
    assert_eq!(
        err,
        AugmentError::TooSmall {
            h: 10,
            w: 12,
            crop_h: 16,
            crop_w: 16
        }
    );
}

/// `MaskAug::Official` is `cv2.resize(mask, INTER_LINEAR)` of OpenCV 4.7
/// (`scripts/fixtures/make_mask_resize_fixture.py`): the same grey blob around every key point.
#[test]
fn official_mask_resize_equals_opencv() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mask_resize_cv2.json"
    );
    let fx: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let dim = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap() as usize;
    let mut mask = Array2::<u8>::zeros((dim(&fx, "height"), dim(&fx, "width")));
    for p in fx["points"].as_array().unwrap() {
        mask[[
            p[0].as_u64().unwrap() as usize,
            p[1].as_u64().unwrap() as usize,
        ]] = 255;
    }
    for case in fx["cases"].as_array().unwrap() {
        let (sx, sy) = (case["fx"].as_f64().unwrap(), case["fy"].as_f64().unwrap());
        let got = spatial::resize_linear_mask(&mask, sx, sy);
        let mut want = Array2::<u8>::zeros((dim(case, "height"), dim(case, "width")));
        for v in case["nonzero"].as_array().unwrap() {
            let at = |i: usize| v[i].as_u64().unwrap() as usize;
            want[[at(0), at(1)]] = at(2) as u8;
        }
        assert_eq!(got.dim(), want.dim(), "size at {sx} x {sy}");
        // OpenCV's 8-bit resize sums 11-bit fixed-point weights; ours rounds the f32 sum: the
        // values may differ by one grey level, the blob (the pixels > 0 the losses see) not.
        for ((y, x), &g) in got.indexed_iter() {
            let w = want[[y, x]];
            assert!(
                (g as i32 - w as i32).abs() <= 1,
                "({y}, {x}) at {sx} x {sy}: {g} vs {w}"
            );
            assert_eq!(
                g > 0,
                w > 0,
                "blob differs at ({y}, {x}) at {sx} x {sy}: {g} vs {w}"
            );
        }
    }
}

#[test]
fn sparse_crop_is_focusflows_uniform_corner_by_default_and_raft_margin_as_an_option() {
    let official = FlowAugmentor::sparse(AugParams::kitti((24, 32)));
    assert_eq!(official.sparse_crop, SparseCrop::Official);
    let raft = FlowAugmentor {
        sparse_crop: SparseCrop::Raft,
        ..official.clone()
    };
    let (slack_y, slack_x) = (10usize, 20usize);
    let draws = 4000;
    let corners = |aug: &FlowAugmentor| {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        (0..draws)
            .map(|_| aug.crop_corner(slack_y, slack_x, &mut rng))
            .collect::<Vec<_>>()
    };
    let share = |c: &[(usize, usize)], f: &dyn Fn(&(usize, usize)) -> bool| {
        c.iter().filter(|p| f(p)).count() as f64 / draws as f64
    };
    // FocusFlow: randint(0, slack) per axis: every corner in [0, slack), each about 1/slack
    let c = corners(&official);
    assert!(c.iter().all(|&(y, x)| y < slack_y && x < slack_x));
    for x in 0..slack_x {
        let s = share(&c, &|p| p.0 < slack_y && p.1 == x);
        assert!((s - 1.0 / slack_x as f64).abs() < 0.02, "x0 = {x}: {s}");
    }
    // RAFT: x from [-50, slack + 50) clipped: 51 of 120 values land on 0, 50 on the slack
    let c = corners(&raft);
    let at0 = share(&c, &|p| p.1 == 0);
    let at_end = share(&c, &|p| p.1 == slack_x);
    assert!((at0 - 51.0 / 120.0).abs() < 0.03, "{at0}");
    assert!((at_end - 50.0 / 120.0).abs() < 0.03, "{at_end}");
    assert!(
        share(&c, &|p| p.0 == slack_y) > 0.5,
        "y from [0, slack + 20) clipped"
    );
    // no slack: the corner is 0 on that axis either way
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    assert_eq!(official.crop_corner(0, 0, &mut rng), (0, 0));
    assert_eq!(raft.crop_corner(0, 0, &mut rng), (0, 0));
    // the override reaches the augmentor
    let o = AugOverrides {
        sparse_crop: Some(SparseCrop::Raft),
        ..AugOverrides::default()
    };
    assert_eq!(
        official.clone().with_overrides(&o).sparse_crop,
        SparseCrop::Raft
    );
    assert_eq!(
        official
            .clone()
            .with_overrides(&AugOverrides::default())
            .sparse_crop,
        SparseCrop::Official
    );
}
