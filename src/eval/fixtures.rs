//! Tiny Sintel and KITTI trees in the official layouts, written by tests into a temporary
//! folder, with ground truth and key-point masks the tests know exactly. Masks go where
//! `focusflow keypoints --dataset ... --out DATA_ROOT/mask` puts them (same path code).

use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3};

use crate::data::io::{write_flo, write_kitti_flow, write_png_gray, write_png_rgb};
use crate::data::keypoints::tree::{dataset_jobs, Dataset};

/// A fresh empty folder under the system's temp dir.
pub fn temp_root(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A textured RGB frame (different per `seed`).
pub fn frame(h: usize, w: usize, seed: usize) -> Array3<u8> {
    Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
        ((x * 7 + y * 13 + c * 31 + seed * 29) % 251) as u8
    })
}

/// Ground truth of the tests: `u = x / 8, v = 1` (exact in KITTI's 1/64 steps); the pair of
/// a training-split scene gets a huge flow so that including it would show.
pub fn gt_flow(h: usize, w: usize, train_split: bool) -> Array3<f32> {
    let k = if train_split { 100.0 } else { 1.0 };
    Array3::from_shape_fn((h, w, 2), |(_, x, c)| {
        k * if c == 0 { x as f32 / 8.0 } else { 1.0 }
    })
}

/// KITTI validity of the tests: pair `i` = 0 misses every third diagonal, pair 1 only in its
/// top 10 rows.
pub fn kitti_valid(h: usize, w: usize, i: usize) -> Array2<bool> {
    Array2::from_shape_fn((h, w), |(y, x)| (x + y) % 3 != 0 || (i == 1 && y >= 10))
}

/// Key points (row, col) of the tests' masks: three valid ones and one invalid in KITTI's
/// pair 0 (`(1, 2)`: `1 + 2` is a multiple of 3), five valid ones in every other frame.
pub fn points(first_pair: bool) -> Vec<(usize, usize)> {
    if first_pair {
        vec![(2, 3), (4, 4), (1, 2), (7, 9)]
    } else {
        vec![(2, 3), (4, 4), (7, 9), (12, 13), (15, 16)]
    }
}

/// Writes one mask per frame of `dataset` under `data_root/mask/<tree>/orb/`, at the paths the
/// key-point CLI uses, with [`points`] (`first` picks the frames of the first pair).
pub fn write_masks(data_root: &Path, dataset: Dataset, root: &Path, first: &dyn Fn(&Path) -> bool) {
    let out = data_root.join("mask").join(dataset.mask_folder());
    for job in dataset_jobs(dataset, root, "orb") {
        let (w, h) = image::image_dimensions(&job.image).expect("frame written by the test");
        let mut m = Array2::<u8>::zeros((h as usize, w as usize));
        for (y, x) in points(first(&job.image)) {
            m[[y, x]] = 255;
        }
        let path = out.join(&job.mask);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        write_png_gray(&path, &m.view()).unwrap();
    }
}

/// `DATA_ROOT/Sintel/training/{clean,final,flow}/` with 3 frames (2 pairs) of `h x w` in
/// `ambush_5` (val) and `alley_1` (train), and their masks.
pub fn sintel(data_root: &Path, h: usize, w: usize) {
    let root = data_root.join("Sintel");
    for (scene, train) in [("alley_1", true), ("ambush_5", false)] {
        for pass in ["clean", "final"] {
            let dir = root.join("training").join(pass).join(scene);
            std::fs::create_dir_all(&dir).unwrap();
            for f in 1..=3 {
                let img = frame(h, w, f);
                write_png_rgb(&dir.join(format!("frame_{f:04}.png")), &img.view()).unwrap();
            }
        }
        let dir = root.join("training/flow").join(scene);
        std::fs::create_dir_all(&dir).unwrap();
        for f in 1..=2 {
            let flow = gt_flow(h, w, train);
            write_flo(&dir.join(format!("frame_{f:04}.flo")), &flow.view()).unwrap();
        }
    }
    write_masks(data_root, Dataset::Sintel, &root, &|p| {
        p.ends_with("frame_0001.png")
    });
}

/// `DATA_ROOT/KITTI/training/{image_2,flow_occ}/` with pairs 000000 (train split), 000003 and
/// 000004 (val split) of `h x w`, sparse ground truth ([`kitti_valid`]) and masks.
pub fn kitti(data_root: &Path, h: usize, w: usize) {
    let root = data_root.join("KITTI/training");
    std::fs::create_dir_all(root.join("image_2")).unwrap();
    std::fs::create_dir_all(root.join("flow_occ")).unwrap();
    for (i, id) in ["000000", "000003", "000004"].iter().enumerate() {
        for (k, suffix) in ["10", "11"].iter().enumerate() {
            let img = frame(h, w, 2 * i + k);
            let p = root.join(format!("image_2/{id}_{suffix}.png"));
            write_png_rgb(&p, &img.view()).unwrap();
        }
        let flow = gt_flow(h, w, i == 0);
        let valid = kitti_valid(h, w, i.saturating_sub(1));
        let p = root.join(format!("flow_occ/{id}_10.png"));
        write_kitti_flow(&p, &flow.view(), &valid.view()).unwrap();
    }
    write_masks(data_root, Dataset::Kitti, &data_root.join("KITTI"), &|p| {
        p.to_string_lossy().contains("000003_1")
    });
}

/// A config text for `data_root` and `model` (small, 2 iterations, ORB masks).
pub fn config_text(data_root: &Path, model: &str) -> String {
    format!(
        "[TRAIN]\nDATA_ROOT = {data_root:?}\n[MODEL]\nNAME = \"{model}\"\nSMALL = true\nITERS = 2\n\
         [CRITERION]\nVAL_DATASET = [\"chairs\"]\nVAL_MASKS = [\"orb\"]\n"
    )
}
