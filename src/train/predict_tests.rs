//! `focusflow eval` on tiny Sintel and KITTI trees written in the official layouts: exact
//! figures through the metric path with a model-independent predictor (ground truth plus a
//! known offset), and every bad input as a one-line error naming the file and the fix.

use std::path::Path;

use anyhow::Result;
use ndarray::Array3;

use super::*;
use crate::data::datasets::{Pass, Split};
use crate::eval::evaluate::markdown_table;
use crate::eval::fixtures::{config_text, kitti, kitti_valid, sintel, temp_root};
use crate::eval::sets::EvalDataset;
use crate::train::config::Config;
use crate::train::data::evaluation_set;

/// Predicts ground truth plus `offsets[k]` on the `k`-th call (1000 px off where the ground
/// truth is unknown, which must not count), with all-zero features.
fn oracle(offsets: Vec<[f32; 2]>) -> impl FnMut(&Sample) -> Result<PairOutput> {
    let mut calls = 0;
    move |s: &Sample| {
        let o = offsets[calls];
        calls += 1;
        let (h, w, _) = s.img1.dim();
        let flow = Array3::from_shape_fn((2, h, w), |(c, y, x)| {
            if s.valid[[y, x]] {
                s.flow[[y, x, c]] + o[c]
            } else {
                1000.0
            }
        });
        let features = Array3::zeros((4, h.div_ceil(8), w.div_ceil(8)));
        Ok(PairOutput { flow, features })
    }
}

fn config(root: &Path, model: &str) -> Config {
    Config::parse(&config_text(root, model), Path::new("test.toml"), &[]).unwrap()
}

const ORACLE: Predictor = Predictor {
    name: "oracle",
    uses_mask: true,
};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

#[test]
fn kitti_figures_follow_the_official_protocol_exactly() {
    let root = temp_root("kitti-oracle");
    kitti(&root, 24, 32);
    let set = evaluation_set(
        &config(&root, "focusraft"),
        EvalDataset::Kitti,
        Split::Val,
        Pass::Clean,
    )
    .unwrap();
    assert!(set.sparse);
    assert_eq!(set.by_detector[0].1.len(), 2, "000000 is in KITTI-train");
    let r = evaluate_with(
        &set,
        ORACLE,
        false,
        oracle(vec![[3.0, 4.0], [0.0; 2]]),
        |_, _, _, _| Ok(()),
    )
    .unwrap();
    let n0 = kitti_valid(24, 32, 0).iter().filter(|&&v| v).count() as f64;
    let n1 = kitti_valid(24, 32, 1).iter().filter(|&&v| v).count() as f64;
    assert_eq!((r.dataset.as_str(), r.pairs), ("kitti", 2));
    // pair 0: EPE 5 at every valid pixel, pair 1: EPE 0
    assert!(close(r.overall_epe, 2.5), "mean of per-image means");
    assert!(close(r.overall.epe, 5.0 * n0 / (n0 + n1)), "per pixel");
    assert!(close(r.fl_all.unwrap(), 100.0 * n0 / (n0 + n1)));
    // key points: 3 valid (one more is invalid) in pair 0, 5 in pair 1
    let orb = &r.keypoints["orb"];
    assert_eq!((orb.count, orb.images), (8, 2));
    assert!(close(r.keypoint_epe["orb"], 2.5) && close(orb.epe, 15.0 / 8.0));
    assert_eq!(r.lc, Some(0.0), "identical features everywhere");
    let table = markdown_table(std::slice::from_ref(&r));
    assert!(table.contains("| oracle | kitti | 2.500 | ") && table.contains("Fl-all"));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn sintel_uses_the_scene_split_and_dense_ground_truth() {
    let root = temp_root("sintel-oracle");
    sintel(&root, 16, 24);
    let cfg = config(&root, "raft");
    let set = evaluation_set(&cfg, EvalDataset::Sintel, Split::Val, Pass::Final).unwrap();
    assert_eq!((set.name.as_str(), set.sparse), ("sintel-final", false));
    let plain = Predictor {
        name: "oracle",
        uses_mask: false,
    };
    let r = evaluate_with(
        &set,
        plain,
        false,
        oracle(vec![[0.6, 0.8], [3.0, 4.0]]),
        |_, _, _, _| Ok(()),
    )
    .unwrap();
    assert_eq!(r.pairs, 2, "only ambush_5 is in Sintel-val");
    assert!(close(r.overall_epe, 3.0) && close(r.keypoint_epe["orb"], 3.0));
    assert_eq!(r.fl_all, None);
    let train = evaluation_set(&cfg, EvalDataset::Sintel, Split::Train, Pass::Clean).unwrap();
    assert_eq!(train.name, "sintel-clean-train");
    let r = evaluate_with(
        &train,
        plain,
        false,
        oracle(vec![[0.0; 2]; 2]),
        |_, _, _, _| Ok(()),
    )
    .unwrap();
    assert!(close(r.overall_epe, 0.0) && r.pairs == 2);
    std::fs::remove_dir_all(&root).unwrap();
}

/// The error of building Sintel-val after `break_it` damaged a fresh tree.
fn sintel_error(name: &str, break_it: impl Fn(&Path)) -> String {
    let root = temp_root(name);
    sintel(&root, 16, 24);
    break_it(&root);
    let set = evaluation_set(
        &config(&root, "raft"),
        EvalDataset::Sintel,
        Split::Val,
        Pass::Clean,
    );
    let err = format!("{:#}", set.err().expect("the damaged tree is refused"));
    std::fs::remove_dir_all(&root).unwrap();
    assert!(!err.contains('\n') && err.contains("fix: "), "{err}");
    err
}

#[test]
fn bad_trees_fail_in_one_line_naming_the_file_and_the_fix() {
    let masks = "mask/Sintel-custom/orb/training/clean/ambush_5";
    let frames = "Sintel/training/clean/ambush_5";
    let err = sintel_error("missing", |r| {
        std::fs::remove_dir_all(r.join("Sintel/training/clean")).unwrap()
    });
    assert!(
        err.contains("Sintel/training/clean") && err.contains("TRAIN.DATA_ROOT"),
        "{err}"
    );

    let err = sintel_error("nomask", |r| {
        std::fs::remove_file(r.join(masks).join("frame_0002.png")).unwrap()
    });
    assert!(
        err.contains("frame_0002.png")
            && err.contains("focusflow keypoints --detector orb --dataset sintel"),
        "{err}"
    );

    let err = sintel_error("extramask", |r| {
        std::fs::copy(
            r.join(masks).join("frame_0002.png"),
            r.join(masks).join("frame_0009.png"),
        )
        .unwrap();
    });
    assert!(
        err.contains("4 masks for the 3 frames") && err.contains(masks),
        "{err}"
    );

    let err = sintel_error("masksize", |r| {
        let m = ndarray::Array2::<u8>::zeros((20, 30));
        crate::data::io::write_png_gray(&r.join(masks).join("frame_0001.png"), &m.view()).unwrap();
    });
    assert!(
        err.contains("frame_0001.png: mask is 30x20 but its frame"),
        "{err}"
    );

    let err = sintel_error("pairsize", |r| {
        let img = crate::eval::fixtures::frame(16, 20, 0);
        crate::data::io::write_png_rgb(&r.join(frames).join("frame_0003.png"), &img.view())
            .unwrap();
    });
    assert!(
        err.contains("frame_0003.png: frame 2 is 20x16 but frame 1"),
        "{err}"
    );
    assert!(err.contains("same size"), "{err}");
}

#[test]
fn iterations_per_dataset_as_the_official_evaluate_unless_set() {
    let mut c = Config::default();
    c.model.iters = 3; // the training setting: not used by evaluation
    assert_eq!(eval_iters(&c, EvalDataset::Chairs, None), 12);
    assert_eq!(eval_iters(&c, EvalDataset::Sintel, None), 32);
    assert_eq!(eval_iters(&c, EvalDataset::Kitti, None), 32);
    let c = Config::parse("[CRITERION]\nVAL_ITERS = 5\n", Path::new("t.toml"), &[]).unwrap();
    assert_eq!(eval_iters(&c, EvalDataset::Sintel, None), 5);
    assert_eq!(eval_iters(&c, EvalDataset::Chairs, Some(7)), 7);
}

/// `InputPadder.pad` replicates the border of every input, the key-point mask included.
#[test]
fn padded_mask_replicates_the_border() {
    let (h, w) = (30, 44);
    let mut mask = ndarray::Array2::<u8>::zeros((h, w));
    mask[[0, 0]] = 255;
    mask[[h - 1, 17]] = 255;
    let img = Array3::from_shape_fn((h, w, 3), |(y, x, c)| ((y * 5 + x * 3 + c) % 256) as u8);
    let sample = Sample {
        img1: img.clone(),
        img2: img,
        flow: Array3::zeros((h, w, 2)),
        valid: ndarray::Array2::from_elem((h, w), true),
        mask1: Some(mask),
        mask2: None,
    };
    for (mode, top) in [(PadMode::Centered, 1), (PadMode::Kitti, 0)] {
        let p = pad_sample(&sample, mode);
        let m = p.mask1.unwrap();
        assert_eq!((m.dim(), p.top, p.left), ((1, 1, 32, 48), top, 2));
        // the corner point fills the padded corner; the bottom point its padded column
        for y in 0..=top {
            for x in 0..=2 {
                assert_eq!(m[[0, 0, y, x]], 255.0, "{mode:?} ({y}, {x})");
            }
        }
        for y in top + h..32 {
            assert_eq!(m[[0, 0, y, 2 + 17]], 255.0, "{mode:?} row {y}");
            assert_eq!(m[[0, 0, y, 2 + 18]], 0.0);
        }
        assert_eq!(
            m.iter().filter(|&&v| v > 0.0).count(),
            (top + 1) * 3 + 32 - h - top + 1
        );
        // frames follow the same rule
        assert_eq!(p.img1[[0, 1, 0, 0]], sample.img1[[0, 0, 1]] as f32);
    }
}
