use super::*;
use crate::data::augment::{AugParams, FlowAugmentor, MaskAug};
use crate::data::datasets::{chairs, MaskKind, MaskSource, Split};
use crate::data::synthetic::{self, SynthConfig};

fn masked_chairs(dir: &std::path::Path) -> FlowDataset {
    let cfg = SynthConfig {
        pairs: 7,
        height: 24,
        width: 32,
        seed: 3,
        val_fraction: 0.0,
    };
    synthetic::write_chairs(dir, &cfg).unwrap();
    // Masks from a stand-in detector: the brightest pixel of the red channel.
    let detector = |img: &ndarray::Array3<u8>| {
        let (mut best, mut at) = (0u8, (0, 0));
        for ((y, x, c), &v) in img.indexed_iter() {
            if c == 0 && v >= best {
                (best, at) = (v, (x, y));
            }
        }
        vec![crate::data::keypoints::KeyPoint {
            x: at.0 as f32 + 0.7,
            y: at.1 as f32,
            response: 1.0,
            size: 7.0,
        }]
    };
    assert_eq!(
        synthetic::write_chairs_masks(dir, "orb", detector).unwrap(),
        14
    );
    chairs::flying_chairs(dir, Split::Train)
        .unwrap()
        .with_augmentation(AugParams::chairs((16, 24)))
        .with_masks(&MaskSource::new(
            dir.join("mask/FlyingChairs_release"),
            MaskKind::Orb,
        ))
        .unwrap()
}

fn run_epoch(pool_threads: usize, data: &FlowDataset, epoch: u64) -> Vec<Batch> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(pool_threads)
        .build()
        .unwrap();
    let loader = Loader::new(
        data,
        LoaderConfig {
            batch_size: 3,
            seed: 11,
            shuffle: true,
            drop_last: true,
        },
    );
    pool.install(|| loader.epoch(epoch).collect::<Result<Vec<_>, _>>().unwrap())
}

#[test]
fn batches_are_identical_for_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let data = masked_chairs(tmp.path());
    let one = run_epoch(1, &data, 0);
    let two = run_epoch(2, &data, 0);
    assert_eq!(one.len(), 2, "7 pairs, batch 3, drop_last");
    assert_eq!(one, two);
    let b = &one[0];
    assert_eq!(b.img1.shape(), &[3, 3, 16, 24]);
    assert_eq!(b.flow.shape(), &[3, 2, 16, 24]);
    assert_eq!(b.valid.shape(), &[3, 1, 16, 24]);
    let m = b.mask1.as_ref().unwrap();
    assert_eq!(m.shape(), &[3, 1, 16, 24]);
    // the default `MASK_AUG = official` resizes masks bilinearly: whole numbers in 0..=255,
    // grey where a rescale spread a key point (0/255 only under `points`, tested below)
    assert!(m
        .iter()
        .all(|&v| (0.0..=255.0).contains(&v) && v.fract() == 0.0));
    // Another epoch reshuffles and re-augments.
    let next = run_epoch(2, &data, 1);
    assert_ne!(one[0].indices, next[0].indices);
}

/// Every mask value of every batch of epochs 0..6 (36 crops, each keeping its one key
/// point with a chance of about 1/4), with the augmentor changed by `set`.
fn epoch_mask_values(set: impl Fn(&mut FlowAugmentor)) -> Vec<f32> {
    let tmp = tempfile::tempdir().unwrap();
    let mut data = masked_chairs(tmp.path());
    set(data.augmentor.as_mut().unwrap());
    (0..6)
        .flat_map(|e| run_epoch(1, &data, e))
        .collect::<Vec<_>>()
        .iter()
        .flat_map(|b| {
            b.mask1
                .as_ref()
                .unwrap()
                .iter()
                .copied()
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn masks_are_binary_under_points_and_grey_under_the_official_resize() {
    // every sample upscaled by 2^0.5 (a fractional factor: bilinear weights between 0 and 1)
    let upscale = |a: &mut FlowAugmentor| {
        a.spatial_aug_prob = 1.0;
        a.stretch_prob = 0.0;
        (a.params.min_scale, a.params.max_scale) = (0.5, 0.5);
    };
    let points = epoch_mask_values(|a| {
        upscale(a);
        a.mask_aug = MaskAug::Points;
    });
    assert!(points.iter().all(|&v| v == 0.0 || v == 255.0));
    assert!(points.contains(&255.0), "every key point was cropped away");
    let official = epoch_mask_values(|a| {
        upscale(a);
        a.mask_aug = MaskAug::Official;
    });
    assert!(official
        .iter()
        .all(|&v| (0.0..=255.0).contains(&v) && v.fract() == 0.0));
    assert!(
        official.iter().any(|&v| v > 0.0 && v < 255.0),
        "a bilinear upscale spreads a key point into grey values"
    );
}

#[test]
fn order_is_a_seeded_permutation() {
    let tmp = tempfile::tempdir().unwrap();
    let data = masked_chairs(tmp.path());
    let cfg = LoaderConfig {
        batch_size: 2,
        seed: 5,
        shuffle: true,
        drop_last: false,
    };
    let loader = Loader::new(&data, cfg);
    let mut order = loader.order(3);
    assert_eq!(order, Loader::new(&data, cfg).order(3));
    assert_ne!(order, loader.order(4));
    order.sort();
    assert_eq!(order, (0..7).collect::<Vec<_>>());
    assert_eq!(loader.num_batches(), 4);
    let last = loader.batch(0, 3).unwrap();
    assert_eq!(
        last.img1.shape()[0],
        1,
        "the incomplete last batch is kept without drop_last"
    );
    // The batch holds exactly the samples the dataset gives for those RNG streams.
    let i = last.indices[0];
    let s = data.get(i, &mut sample_rng(5, 0, i as u64)).unwrap();
    assert_eq!(last.flow[[0, 1, 2, 3]], s.flow[[2, 3, 1]]);
    assert_eq!(last.img2[[0, 2, 5, 7]], s.img2[[5, 7, 2]] as f32);
}

#[test]
fn kitti_batches_keep_sparse_validity_and_masks() {
    use crate::data::datasets::kitti;
    use crate::data::io;
    let tmp = tempfile::tempdir().unwrap();
    let (h, w) = (30, 44);
    let (img_dir, flow_dir) = (
        tmp.path().join("training/image_2"),
        tmp.path().join("training/flow_occ"),
    );
    let mask_dir = tmp.path().join("mask/KITTI/orb/training");
    for d in [&img_dir, &flow_dir, &mask_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    for id in ["000000", "000001", "000002"] {
        let (img1, img2, _) = synthetic::synth_pair(h, w, 1, id.len());
        io::write_png_rgb(&img_dir.join(format!("{id}_10.png")), &img1.view()).unwrap();
        io::write_png_rgb(&img_dir.join(format!("{id}_11.png")), &img2.view()).unwrap();
        let flow = ndarray::Array3::from_elem((h, w, 2), 1.5f32);
        let valid = ndarray::Array2::from_shape_fn((h, w), |(y, x)| (x + 2 * y) % 5 == 0);
        io::write_kitti_flow(
            &flow_dir.join(format!("{id}_10.png")),
            &flow.view(),
            &valid.view(),
        )
        .unwrap();
        let mut mask = ndarray::Array2::<u8>::zeros((h, w));
        mask[[10, 20]] = 255;
        mask[[3, 40]] = 255;
        for f in ["10", "11"] {
            io::write_png_gray(&mask_dir.join(format!("{id}_{f}.png")), &mask.view()).unwrap();
        }
    }
    let data = kitti::kitti_2015(tmp.path(), Split::Train)
        .unwrap()
        .with_augmentation(AugParams::kitti_in_mix((24, 32)))
        .with_masks(&MaskSource::new(
            tmp.path().join("mask/KITTI"),
            MaskKind::Orb,
        ))
        .unwrap();
    assert_eq!(data.len(), 3);
    let cfg = LoaderConfig {
        batch_size: 3,
        seed: 2,
        shuffle: true,
        drop_last: true,
    };
    let b = Loader::new(&data, cfg).batch(0, 0).unwrap();
    assert_eq!(b.valid.shape(), &[3, 1, 24, 32]);
    for n in 0..3 {
        for y in 0..24 {
            for x in 0..32 {
                let v = b.valid[[n, 0, y, x]];
                assert!(v == 0.0 || v == 1.0);
                // Valid points carry (1.5, 1.5) times the common scale (sparse: no
                // stretch), possibly flipped; invalid ones keep whatever the file decodes to.
                let (u, fv) = (b.flow[[n, 0, y, x]], b.flow[[n, 1, y, x]]);
                if v == 1.0 {
                    assert!(
                        (u.abs() - fv).abs() < 1e-4 && fv > 1.0 && fv < 2.5,
                        "({u}, {fv})"
                    );
                }
            }
        }
    }
    let share = b.valid.sum() / b.valid.len() as f32;
    assert!(
        share > 0.05 && share < 0.35,
        "sparse share {share} (one pixel in five before resizing)"
    );
    // the official mask augmentation (bilinear, as the frames) keeps 0..255 grey blobs
    let m = b.mask1.unwrap();
    assert!(m
        .iter()
        .all(|&v| (0.0..=255.0).contains(&v) && v.fract() == 0.0));
    assert!(
        m.iter().any(|&v| v > 0.0),
        "every key point was cropped away"
    );
}
