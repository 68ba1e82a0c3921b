//! `evaluate_flows` on the tiny Sintel and KITTI trees of `eval_fixtures`: predictions written
//! in the submission layouts give the figures `evaluate_with` gives for the same flows, and
//! computed masks go where `focusflow keypoints --dataset` puts them.

use std::path::{Path, PathBuf};

use ndarray::Array3;

use super::*;
use crate::data::io::{write_flo, write_kitti_flow};
use crate::data::keypoints::tree::dataset_jobs;
use crate::eval::fixtures::{kitti, sintel, temp_root};
use crate::eval::flow_masks::{mask_rel_path, tree_of};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

fn job(dataset: EvalDataset, data_root: &Path, pred: &Path) -> FlowsJob {
    FlowsJob {
        dataset,
        root: data_root.to_path_buf(),
        split: Split::Val,
        pass: Pass::Clean,
        single_pass: true,
        pred: pred.to_path_buf(),
        kinds: vec![MaskKind::Orb],
        // where eval_fixtures writes them: `focusflow keypoints --dataset D --out DATA_ROOT/mask`
        masks: Some(data_root.join("mask").join(tree_of(dataset).mask_folder())),
        mask_out: data_root.join("computed"),
        allow_missing: false,
        method: "files".into(),
        progress: false,
        keypoint_mean: KeypointMean::Pair,
    }
}

/// Ground truth of pair `e` plus `o` (`[H, W, 2]`).
fn shifted(e: &PairEntry, o: [f32; 2]) -> Array3<f32> {
    let gt = read_flow(&e.flow).unwrap().flow;
    Array3::from_shape_fn(gt.dim(), |(y, x, c)| gt[[y, x, c]] + o[c])
}

#[test]
fn sintel_submission_names_give_the_official_figures() {
    let root = temp_root("flows-sintel");
    sintel(&root, 16, 24);
    let pred = root.join("pred");
    let j = job(EvalDataset::Sintel, &root, &pred);
    let set = list_pairs(&j).unwrap();
    assert_eq!(set.len(), 2, "only ambush_5 is in Sintel-val");
    // RAFT's create_sintel_submission names: PRED/<scene>/frameNNNN.flo (one pass given)
    for (e, o) in set.entries.iter().zip([[0.6, 0.8], [3.0, 4.0]]) {
        let n = e.img1.file_stem().unwrap().to_string_lossy()[6..].to_string();
        let p = pred.join("ambush_5").join(format!("frame{n}.flo"));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        write_flo(&p, &shifted(e, o).view()).unwrap();
    }
    let r = evaluate_flows(&j).unwrap();
    assert_eq!(
        (r.report.dataset.as_str(), r.report.pairs),
        ("sintel-clean", 2)
    );
    assert!(close(r.report.overall_epe, 3.0), "{}", r.report.overall_epe);
    assert!(close(r.report.keypoint_epe["orb"], 3.0));
    assert!(close(r.rows[0].epe, 1.0) && close(r.rows[1].epe, 5.0));
    assert_eq!(r.rows[1].keypoints["orb"].0, 5);
    // the official Sintel mean pools the batch's key points: 4 at EPE 1 and 5 at EPE 5 give
    // 29 / 9, against (1 + 5) / 2 per pair; Overall EPE is per pixel either way
    let official = FlowsJob {
        keypoint_mean: KeypointMean::Official,
        ..j.clone()
    };
    let o = evaluate_flows(&official).unwrap().report;
    assert!(
        close(o.keypoint_epe["orb"], 29.0 / 9.0),
        "{:?}",
        o.keypoint_epe
    );
    assert!(close(o.overall_epe, 3.0));
    assert_eq!(
        o.keypoints["orb"], r.report.keypoints["orb"],
        "the summary stays per pixel"
    );
    // both passes: PRED/<pass>/<scene>/ is required, and the error names the file looked for
    let both = FlowsJob {
        single_pass: false,
        ..j
    };
    let e = format!("{:#}", evaluate_flows(&both).unwrap_err());
    let want = pred.join("clean/ambush_5/frame_0001.flo");
    assert!(e.contains(&want.display().to_string()), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn kitti_devkit_layout_gives_mean_of_image_means_and_fl_all() {
    let root = temp_root("flows-kitti");
    kitti(&root, 24, 32);
    let pred = root.join("pred");
    let j = job(EvalDataset::Kitti, &root, &pred);
    let set = list_pairs(&j).unwrap();
    std::fs::create_dir_all(pred.join("flow")).unwrap();
    for (e, o) in set.entries.iter().zip([[3.0, 4.0], [0.0, 0.0]]) {
        let name = e.img1.file_name().unwrap();
        let f = shifted(e, o);
        let all = ndarray::Array2::from_elem((f.dim().0, f.dim().1), true);
        write_kitti_flow(&pred.join("flow").join(name), &f.view(), &all.view()).unwrap();
    }
    let r = evaluate_flows(&j).unwrap();
    assert_eq!((r.report.dataset.as_str(), r.report.pairs), ("kitti", 2));
    // pair 0: EPE 5 at every valid pixel, pair 1: 0; mean of the two image means
    assert!(close(r.report.overall_epe, 2.5));
    assert!(r.report.fl_all.unwrap() > 0.0);
    assert!(close(r.report.keypoint_epe["orb"], 2.5));
    assert_eq!(r.report.keypoints["orb"].count, 8, "3 + 5 valid key points");
    let csv = per_image_csv(&r.rows, &["orb".into()]);
    assert_eq!(csv.lines().count(), 3);
    assert!(
        csv.lines().nth(1).unwrap().ends_with(",3,5.000000"),
        "{csv}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn computed_masks_go_where_the_keypoint_cli_writes_them() {
    let root = temp_root("flows-maskpaths");
    sintel(&root, 16, 24);
    kitti(&root, 24, 32);
    for (ds, dir) in [
        (EvalDataset::Sintel, root.join("Sintel")),
        (EvalDataset::Kitti, root.join("KITTI")),
    ] {
        let jobs = dataset_jobs(tree_of(ds), &dir, "orb");
        assert!(!jobs.is_empty());
        for j in jobs {
            let want: PathBuf = j.mask.components().skip(1).collect();
            assert_eq!(mask_rel_path(ds, &dir, &j.image), want, "{ds:?}");
        }
    }
    let chairs = Path::new("/d/FlyingChairs_release");
    assert_eq!(
        mask_rel_path(
            EvalDataset::Chairs,
            chairs,
            &chairs.join("data/00007_img1.ppm")
        ),
        PathBuf::from("00007_img1.png")
    );
    std::fs::remove_dir_all(&root).unwrap();
}
