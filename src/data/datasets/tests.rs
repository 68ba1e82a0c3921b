//! Listing and loading tests on small trees written in the real layouts with the `io` writers.

use super::*;
use crate::data::io;
use crate::data::synthetic::{self, SynthConfig};
use ndarray::{Array2, Array3};
use std::path::Path;

/// A frame whose every pixel encodes `id` (R = id, G = 255 - id, B = 7).
fn frame(h: usize, w: usize, id: u8) -> Array3<u8> {
    Array3::from_shape_fn((h, w, 3), |(_, _, c)| [id, 255 - id, 7][c])
}

fn flow_field(h: usize, w: usize, id: f32) -> Array3<f32> {
    Array3::from_shape_fn((h, w, 2), |(y, x, c)| {
        if c == 0 {
            id + 0.25 * x as f32
        } else {
            -0.5 * y as f32
        }
    })
}

fn mkdir(p: &Path) {
    std::fs::create_dir_all(p).unwrap();
}

/// A one-point mask stored as RGB with channel 0 carrying the point (channels 1, 2 differ).
fn write_mask(path: &Path, h: usize, w: usize, y: usize, x: usize) {
    mkdir(path.parent().unwrap());
    let mut m = Array3::<u8>::zeros((h, w, 3));
    m[[y, x, 0]] = 255;
    m[[0, 0, 1]] = 9;
    io::write_png_rgb(path, &m.view()).unwrap();
}

#[test]
fn chairs_reads_what_synth_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        pairs: 6,
        height: 24,
        width: 32,
        seed: 5,
        val_fraction: 0.34,
    };
    synthetic::write_chairs(tmp.path(), &cfg).unwrap();
    let flags = synthetic::split_flags(&cfg);
    let train = chairs::flying_chairs(tmp.path(), Split::Train).unwrap();
    let val = chairs::flying_chairs(&tmp.path().join("FlyingChairs_release"), Split::Val).unwrap();
    assert_eq!(val.len(), 2);
    assert_eq!(train.len() + val.len(), 6);
    // Pair order and content: the loader's k-th val pair is the k-th pair flagged 2.
    let val_ids: Vec<usize> = (0..6).filter(|&i| flags[i] == 2).collect();
    for (k, &i) in val_ids.iter().enumerate() {
        let s = val.load(k).unwrap();
        let (img1, img2, flow) = synthetic::synth_pair(24, 32, 5, i);
        assert_eq!((s.img1, s.img2, s.flow), (img1, img2, flow));
        assert!(s.valid.iter().all(|&v| v));
        assert!(s.mask1.is_none());
    }
}

#[test]
fn chairs_rejects_missing_split_file_and_odd_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        pairs: 2,
        height: 8,
        width: 8,
        seed: 1,
        val_fraction: 0.0,
    };
    let root = synthetic::write_chairs(tmp.path(), &cfg).unwrap();
    std::fs::remove_file(root.join(chairs::SPLIT_FILE)).unwrap();
    let err = chairs::flying_chairs(&root, Split::Train)
        .unwrap_err()
        .to_string();
    assert!(err.contains("FlyingChairs_train_val.txt"), "{err}");
    std::fs::write(root.join(chairs::SPLIT_FILE), "1\n1\n").unwrap();
    std::fs::remove_file(root.join("data/00002_img2.ppm")).unwrap();
    let err = chairs::flying_chairs(&root, Split::Train)
        .unwrap_err()
        .to_string();
    assert!(err.contains("3 .ppm frames for 2 .flo"), "{err}");
}

#[test]
fn chairs_masks_load_channel_zero_and_missing_folder_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        pairs: 3,
        height: 16,
        width: 20,
        seed: 2,
        val_fraction: 0.0,
    };
    synthetic::write_chairs(tmp.path(), &cfg).unwrap();
    let mask_root = tmp.path().join("mask/FlyingChairs_release");
    for i in 1..=3 {
        for j in 1..=2 {
            write_mask(
                &mask_root.join(format!("orb/{i:05}_img{j}.png")),
                16,
                20,
                i + j,
                2 * i,
            );
        }
    }
    let d = chairs::flying_chairs(tmp.path(), Split::Train).unwrap();
    let err = d
        .clone()
        .with_masks(&MaskSource::new(&mask_root, MaskKind::Sift))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&mask_root.join("sift").display().to_string()),
        "{err}"
    );
    let d = d
        .with_masks(&MaskSource::new(&mask_root, MaskKind::Orb))
        .unwrap();
    let s = d.load(1).unwrap();
    let (m1, m2) = (s.mask1.unwrap(), s.mask2.unwrap());
    assert_eq!(m1.iter().filter(|&&v| v == 255).count(), 1);
    assert_eq!(m1[[3, 4]], 255); // pair 2, frame 1: (y, x) = (2 + 1, 4)
    assert_eq!(m2[[4, 4]], 255);
    assert_eq!(m1[[0, 0]], 0, "channel 1 must not leak into the mask");
}

/// `training/{clean,final}/<scene>/frame_%04d.png`, `training/flow/<scene>/frame_%04d.flo`.
fn write_sintel(root: &Path, scenes: &[(&str, usize)]) {
    for (si, &(scene, frames)) in scenes.iter().enumerate() {
        for pass in ["clean", "final"] {
            let dir = root.join("training").join(pass).join(scene);
            mkdir(&dir);
            for f in 1..=frames {
                let img = frame(6, 10, (10 * si + f) as u8);
                io::write_png_rgb(&dir.join(format!("frame_{f:04}.png")), &img.view()).unwrap();
            }
        }
        let fdir = root.join("training/flow").join(scene);
        mkdir(&fdir);
        for f in 1..frames {
            io::write_flo(
                &fdir.join(format!("frame_{f:04}.flo")),
                &flow_field(6, 10, (10 * si + f) as f32).view(),
            )
            .unwrap();
        }
    }
}

#[test]
fn sintel_pairs_consecutive_frames_and_follows_the_scene_split() {
    let tmp = tempfile::tempdir().unwrap();
    // alley_1 and bamboo_1 are train scenes of the paper's split, ambush_5 is val.
    write_sintel(
        tmp.path(),
        &[("alley_1", 4), ("ambush_5", 3), ("bamboo_1", 2)],
    );
    let train = sintel::mpi_sintel(tmp.path(), Pass::Final, Split::Train).unwrap();
    let val = sintel::mpi_sintel(tmp.path(), Pass::Clean, Split::Val).unwrap();
    assert_eq!((train.len(), val.len()), (3 + 1, 2));
    let s = train.load(2).unwrap(); // alley_1 frame 3 -> 4
    assert_eq!((s.img1[[0, 0, 0]], s.img2[[0, 0, 0]]), (3, 4));
    assert_eq!(s.flow, flow_field(6, 10, 3.0));
    let s = train.load(3).unwrap(); // bamboo_1 (scene index 2) frame 1 -> 2
    assert_eq!((s.img1[[0, 0, 0]], s.img2[[0, 0, 0]]), (21, 22));
    let s = val.load(1).unwrap();
    assert_eq!((s.img1[[0, 0, 0]], s.img2[[0, 0, 0]]), (12, 13));

    // Masks in the published re-split folders: train scenes under training/, val under val/.
    let mroot = tmp.path().join("mask/Sintel");
    for (scene, split, frames) in [
        ("alley_1", "training", 4),
        ("bamboo_1", "training", 2),
        ("ambush_5", "val", 3),
    ] {
        for f in 1..=frames {
            write_mask(
                &mroot.join(format!("orb/{split}/final/{scene}/frame_{f:04}.png")),
                6,
                10,
                1,
                f,
            );
        }
    }
    let masked = train
        .with_masks(&MaskSource::new(&mroot, MaskKind::Orb))
        .unwrap();
    assert_eq!(masked.load(2).unwrap().mask2.unwrap()[[1, 4]], 255);
    let err = val
        .with_masks(&MaskSource::new(&mroot, MaskKind::Orb))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("val/clean/ambush_5/frame_0001.png"),
        "clean masks were never written: {err}"
    );
}

#[test]
fn kitti_keeps_sparse_validity_and_masks() {
    let tmp = tempfile::tempdir().unwrap();
    let (h, w) = (7, 12);
    let img_dir = tmp.path().join("training/image_2");
    let flow_dir = tmp.path().join("training/flow_occ");
    let mroot = tmp.path().join("mask/KITTI");
    mkdir(&img_dir);
    mkdir(&flow_dir);
    // 000000 and 000001 are train in KITTI_split.txt, 000003 is val.
    for (k, id) in ["000000", "000001", "000003"].iter().enumerate() {
        io::write_png_rgb(
            &img_dir.join(format!("{id}_10.png")),
            &frame(h, w, 2 * k as u8).view(),
        )
        .unwrap();
        io::write_png_rgb(
            &img_dir.join(format!("{id}_11.png")),
            &frame(h, w, 2 * k as u8 + 1).view(),
        )
        .unwrap();
        let flow = Array3::from_shape_fn((h, w, 2), |(y, x, c)| {
            if c == 0 {
                x as f32 - 3.5
            } else {
                y as f32 * 0.25 + k as f32
            }
        });
        let valid = Array2::from_shape_fn((h, w), |(y, x)| (x + y + k) % 3 == 0);
        io::write_kitti_flow(
            &flow_dir.join(format!("{id}_10.png")),
            &flow.view(),
            &valid.view(),
        )
        .unwrap();
        write_mask(
            &mroot.join(format!("goodfeature/training/{id}_10.png")),
            h,
            w,
            2,
            k,
        );
        write_mask(
            &mroot.join(format!("goodfeature/training/{id}_11.png")),
            h,
            w,
            3,
            k,
        );
    }
    let train = kitti::kitti_2015(tmp.path(), Split::Train).unwrap();
    let val = kitti::kitti_2015(tmp.path(), Split::Val).unwrap();
    assert!(train.sparse);
    assert_eq!((train.len(), val.len()), (2, 1));
    let val = val
        .with_masks(&MaskSource::new(&mroot, MaskKind::GoodFeature))
        .unwrap();
    let s = val.load(0).unwrap();
    assert_eq!((s.img1[[0, 0, 0]], s.img2[[0, 0, 0]]), (4, 5));
    for ((y, x), &v) in s.valid.indexed_iter() {
        assert_eq!(v, (x + y + 2) % 3 == 0);
        if v {
            assert_eq!(s.flow[[y, x, 0]], x as f32 - 3.5);
            assert_eq!(s.flow[[y, x, 1]], y as f32 * 0.25 + 2.0);
        }
    }
    assert_eq!(s.mask1.unwrap()[[2, 2]], 255);
    assert_eq!(s.mask2.unwrap()[[3, 2]], 255);
}

#[test]
fn things_uses_left_camera_both_directions() {
    let tmp = tempfile::tempdir().unwrap();
    let (h, w) = (5, 8);
    for seq in ["A/0000", "B/0001"] {
        let dir = tmp
            .path()
            .join("frames_cleanpass/TRAIN")
            .join(seq)
            .join("left");
        let right = tmp
            .path()
            .join("frames_cleanpass/TRAIN")
            .join(seq)
            .join("right");
        mkdir(&dir);
        mkdir(&right);
        for f in 6..=9u8 {
            io::write_png_rgb(&dir.join(format!("{f:04}.png")), &frame(h, w, f).view()).unwrap();
            io::write_png_rgb(
                &right.join(format!("{f:04}.png")),
                &frame(h, w, 100 + f).view(),
            )
            .unwrap();
        }
        for (dname, tag) in [("into_future", "Future"), ("into_past", "Past")] {
            let fdir = tmp
                .path()
                .join("optical_flow/TRAIN")
                .join(seq)
                .join(dname)
                .join("left");
            mkdir(&fdir);
            for f in 6..=9 {
                let sign = if tag == "Future" { 1.0 } else { -1.0 };
                let flow =
                    Array3::from_shape_fn(
                        (h, w, 3),
                        |(_, _, c)| if c == 2 { 0.0 } else { sign * f as f32 },
                    );
                io::write_pfm(
                    &fdir.join(format!("OptFlowInto{tag}_{f:04}_L.pfm")),
                    &flow.view(),
                )
                .unwrap();
            }
        }
    }
    let d = things::flying_things(tmp.path(), Pass::Clean).unwrap();
    // 2 sequences x 2 directions x (4 flows - 1).
    assert_eq!(d.len(), 12);
    let fut = d.load(0).unwrap();
    assert_eq!(
        (
            fut.img1[[0, 0, 0]],
            fut.img2[[0, 0, 0]],
            fut.flow[[0, 0, 0]]
        ),
        (6, 7, 6.0)
    );
    let past = d.load(6).unwrap(); // first into_past pair: frame 7 -> 6 with flow of 7
    assert_eq!(
        (
            past.img1[[0, 0, 0]],
            past.img2[[0, 0, 0]],
            past.flow[[0, 0, 0]]
        ),
        (7, 6, -7.0)
    );
    assert!(matches!(
        things::flying_things(tmp.path(), Pass::Final),
        Err(DatasetError::MissingFolder { .. })
    ));
}

#[test]
fn mixes_repeat_with_rafts_weights() {
    let tmp = tempfile::tempdir().unwrap();
    write_sintel(&tmp.path().join("Sintel"), &[("alley_1", 3)]);
    let mut roots = mixed::DataRoots {
        sintel: Some(tmp.path().join("Sintel")),
        ..Default::default()
    };
    assert!(
        mixed::stage_dataset(Stage::CTSK, &roots, (4, 4), None).is_err(),
        "KITTI root is required"
    );
    let cfg = SynthConfig {
        pairs: 2,
        height: 8,
        width: 8,
        seed: 1,
        val_fraction: 0.0,
    };
    roots.chairs = Some(synthetic::write_chairs(tmp.path(), &cfg).unwrap());
    let c = mixed::stage_dataset(Stage::C, &roots, (4, 4), None).unwrap();
    assert_eq!(c.len(), 2);
    let mut mix = MixedDataset::default();
    let sintel = sintel::mpi_sintel(&tmp.path().join("Sintel"), Pass::Clean, Split::Train).unwrap();
    mix.push(sintel.clone(), 100);
    mix.push(c.parts[0].0.clone(), 1);
    assert_eq!(mix.len(), 202);
    assert_eq!(
        mix.locate(3).map(|(d, i)| (d.name.clone(), i)),
        Some((sintel.name.clone(), 1))
    );
    assert_eq!(mix.locate(201).map(|(_, i)| i), Some(1));
    assert!(mix.locate(202).is_none());
}
