//! `focusflow eval-flows` and `focusflow infer --frames` through the built binary, on a tiny
//! synthetic FlyingChairs (`focusflow synth chairs`, every pair in the val split).

use std::path::{Path, PathBuf};
use std::process::Command;

use focusflow::autograd::params::ParamStore;
use focusflow::data::io::{read_flo, read_rgb, write_flo};
use focusflow::nets::raft::{Raft, RaftConfig};

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");
const PAIRS: usize = 3;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff_evalflows_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary; `Ok(stderr)` on success, `Err(stderr)` on failure.
fn run(args: &[&str]) -> Result<String, String> {
    let out = Command::new(BIN)
        .args(args)
        .output()
        .expect("run focusflow");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    if out.status.success() {
        Ok(err)
    } else {
        Err(err)
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `d/FlyingChairs_release` with [`PAIRS`] 96x128 pairs, all in the val split.
fn chairs(d: &Path) -> PathBuf {
    run(&[
        "synth",
        "chairs",
        "--out",
        s(d),
        "--pairs",
        "3",
        "--val-fraction",
        "1",
    ])
    .unwrap();
    d.join("FlyingChairs_release")
}

/// Writes every pair's ground truth + `(du, dv)` to `pred/<NNNNN><suffix>.flo`.
fn predictions(root: &Path, pred: &Path, suffix: &str, du: f32, dv: f32) {
    std::fs::create_dir_all(pred).unwrap();
    for i in 1..=PAIRS {
        let mut f = read_flo(&root.join(format!("data/{i:05}_flow.flo"))).unwrap();
        f.outer_iter_mut().for_each(|mut row| {
            row.outer_iter_mut().for_each(|mut uv| {
                uv[0] += du;
                uv[1] += dv;
            })
        });
        write_flo(&pred.join(format!("{i:05}{suffix}.flo")), &f.view()).unwrap();
    }
}

fn eval(root: &Path, pred: &Path, out: &Path, extra: &[&str]) -> Result<serde_json::Value, String> {
    let mut a = vec![
        "eval-flows",
        "--dataset",
        "chairs",
        "--root",
        s(root),
        "--pred",
        s(pred),
        "--out",
        s(out),
    ];
    a.extend_from_slice(extra);
    run(&a)?;
    let text = std::fs::read_to_string(out.join("eval.json")).unwrap();
    Ok(serde_json::from_str::<serde_json::Value>(&text).unwrap()[0].clone())
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_f64()
        .unwrap_or_else(|| panic!("{path:?} in {v}"))
}

#[test]
fn ground_truth_scores_zero_and_a_known_offset_scores_it() {
    let d = tmp("exact");
    let root = chairs(&d);
    predictions(&root, &d.join("gt"), "_flow", 0.0, 0.0);
    let r = eval(&root, &d.join("gt"), &d.join("out_gt"), &[]).unwrap();
    assert_eq!(r["pairs"], PAIRS);
    assert_eq!(num(&r, &["overall_epe"]), 0.0);
    for det in ["orb", "sift", "goodfeature"] {
        assert_eq!(num(&r, &["keypoint_epe", det]), 0.0, "{det}");
    }
    // +0.5 px in u, written under the other accepted name (NNNNN_img1.flo)
    predictions(&root, &d.join("half"), "_img1", 0.5, 0.0);
    let out = d.join("out_half");
    let r = eval(&root, &d.join("half"), &out, &["--detectors", "orb,gftt"]).unwrap();
    for v in [
        num(&r, &["overall_epe"]),
        num(&r, &["overall", "epe_image_mean"]),
        num(&r, &["keypoint_epe", "orb"]),
        num(&r, &["keypoint_epe", "goodfeature"]),
    ] {
        assert!((v - 0.5).abs() < 1e-6, "EPE {v}, want 0.5");
    }
    assert_eq!(num(&r, &["overall", "px1"]), 1.0);
    assert!(
        r["keypoint_epe"].get("sift").is_none(),
        "only the detectors asked for"
    );
    let csv = std::fs::read_to_string(out.join("per_image.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), PAIRS + 1, "{csv}");
    assert!(lines[0].ends_with("orb_points,orb_epe,goodfeature_points,goodfeature_epe"));
    assert!(lines[1].contains("00001_img1.flo") && lines[1].contains(",0.500000,1.000000,"));
    assert!(std::fs::read_to_string(out.join("eval.md"))
        .unwrap()
        .contains("| half | chairs | 0.500 |"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn missing_and_mis_sized_predictions_name_the_file_or_are_counted() {
    let d = tmp("missing");
    let root = chairs(&d);
    let pred = d.join("pred");
    predictions(&root, &pred, "_flow", 0.25, 0.0);
    std::fs::remove_file(pred.join("00002_flow.flo")).unwrap();
    let e = eval(&root, &pred, &d.join("o1"), &["--detectors", "none"]).unwrap_err();
    assert!(
        e.contains(&pred.join("00002_flow.flo").display().to_string())
            && e.contains("--allow-missing"),
        "{e}"
    );
    let small = ndarray::Array3::<f32>::zeros((10, 12, 2));
    write_flo(&pred.join("00003_flow.flo"), &small.view()).unwrap();
    predictions(&root, &d.join("p2"), "_flow", 0.0, 0.0);
    std::fs::copy(pred.join("00003_flow.flo"), d.join("p2/00003_flow.flo")).unwrap();
    let e = eval(
        &root,
        &d.join("p2"),
        &d.join("o2"),
        &["--detectors", "none"],
    )
    .unwrap_err();
    assert!(
        e.contains("00003_flow.flo") && e.contains("is 12x10 but the frames are 128x96"),
        "{e}"
    );
    let out = d.join("o3");
    let r = eval(
        &root,
        &pred,
        &out,
        &["--detectors", "orb", "--allow-missing"],
    )
    .unwrap();
    assert_eq!(r["pairs"], 1, "one of three pairs left");
    assert!((num(&r, &["overall_epe"]) - 0.25).abs() < 1e-6);
    let skipped = std::fs::read_to_string(out.join("skipped.txt")).unwrap();
    assert_eq!(skipped.lines().count(), 2, "{skipped}");
    assert!(
        skipped.contains("00002_flow.flo\tmissing") && skipped.contains("00003_flow.flo\tis 12x10")
    );
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(
        md.contains("1 of 3 pairs evaluated, 2 predictions skipped"),
        "{md}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn detector_masks_equal_the_keypoint_command_s() {
    let d = tmp("masks");
    let root = chairs(&d);
    let pred = d.join("zero");
    predictions(&root, &pred, "_flow", 0.0, 0.0);
    // a prediction that is wrong differently at every pixel, so that the masks matter
    for i in 1..=PAIRS {
        let p = pred.join(format!("{i:05}_flow.flo"));
        let mut f = read_flo(&p).unwrap();
        f.indexed_iter_mut()
            .for_each(|((y, x, c), v)| *v += ((x * 3 + y * 5 + c) % 7) as f32);
        write_flo(&p, &f.view()).unwrap();
    }
    let kp = d.join("kp");
    for det in ["orb", "sift", "gftt"] {
        run(&[
            "keypoints",
            "--detector",
            det,
            "--dataset",
            "chairs",
            "--root",
            s(&root),
            "--out",
            s(&kp),
        ])
        .unwrap();
    }
    let out = d.join("computed");
    let computed = eval(&root, &pred, &out, &[]).unwrap();
    let mut points = 0;
    for kind in ["orb", "sift", "goodfeature"] {
        for i in 1..=PAIRS {
            let name = format!("{kind}/{i:05}_img1.png");
            let ours = read_rgb(&out.join("masks/FlyingChairs_release").join(&name)).unwrap();
            let theirs = read_rgb(&kp.join("FlyingChairs_release").join(&name)).unwrap();
            assert_eq!(ours, theirs, "{name}");
            points += ours.iter().filter(|&&v| v > 0).count();
        }
    }
    assert!(points > 0, "the detectors found key points");
    // the same figures from the keypoint command's tree (--masks finds FlyingChairs_release/)
    let read = eval(&root, &pred, &d.join("read"), &["--masks", s(&kp)]).unwrap();
    assert_eq!(computed, read);
    assert!(num(&read, &["keypoint_epe", "orb"]) > 0.0);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn infer_over_frames_writes_one_flow_per_pair() {
    let d = tmp("infer");
    let root = chairs(&d);
    let store = ParamStore::<f32>::new(3);
    Raft::new(&store.root(), RaftConfig::raft_small());
    let weights = d.join("raft_small.safetensors");
    store.save_safetensors(&weights).unwrap();
    let glob = root.join("data/*_img1.ppm");
    for (pairs, want) in [
        (
            "consecutive",
            ["00001_img1_to_00002_img1", "00002_img1_to_00003_img1"],
        ),
        (
            "first",
            ["00001_img1_to_00002_img1", "00001_img1_to_00003_img1"],
        ),
    ] {
        let out = d.join(pairs);
        run(&[
            "infer",
            "--model",
            "raft-small",
            "--weights",
            s(&weights),
            "--frames",
            s(&glob),
            "--pairs",
            pairs,
            "--detector",
            "orb",
            "--iters",
            "2",
            "--out",
            s(&out),
        ])
        .unwrap();
        let mut flows: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".flo"))
            .collect();
        flows.sort();
        let want: Vec<String> = want.iter().map(|w| format!("{w}.flo")).collect();
        assert_eq!(flows, want, "{pairs}");
        for w in &want {
            assert_eq!(read_flo(&out.join(w)).unwrap().dim(), (96, 128, 2));
            assert!(out.join(w.replace(".flo", ".png")).is_file());
        }
        for i in 1..=PAIRS {
            assert!(out.join(format!("{i:05}_img1_orb.png")).is_file());
        }
    }
    // a folder with one frame is refused, naming it
    let one = d.join("one");
    std::fs::create_dir_all(&one).unwrap();
    std::fs::copy(root.join("data/00001_img1.ppm"), one.join("a.ppm")).unwrap();
    let e = run(&[
        "infer",
        "--model",
        "raft-small",
        "--weights",
        s(&weights),
        "--frames",
        s(&one),
        "--out",
        s(&d.join("o")),
    ])
    .unwrap_err();
    assert!(e.contains("1 frame(s) found") && e.contains(s(&one)), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}
