//! Parity of the ORB and GFTT detectors with OpenCV 4.7 on committed photo crops.
//!
//! Fixtures: `tests/fixtures/keypoints/<stem>.{png,ppm}`, OpenCV's gray input
//! `<stem>.imread_gray.png` and its points `<stem>.<detector>.json`, all made by
//! `scripts/fixtures/make_keypoint_fixtures.py` (opencv-python-headless 4.7.0.72).
//! Targets (issue 4): GFTT precision and recall at r = 0 >= 0.99, ORB >= 0.95 at r = 1, point
//! counts within 2 %.

use std::path::{Path, PathBuf};

use focusflow::data::keypoints::gftt::{detect_gftt, GfttParams};
use focusflow::data::keypoints::gray::{load_gray, GrayMode};
use focusflow::data::keypoints::orb::{detect_orb, OrbParams};
use focusflow::data::keypoints::{GrayImage, KeyPoint};

#[derive(serde::Deserialize)]
struct Fixture {
    image: String,
    height: usize,
    width: usize,
    points: Vec<[f64; 4]>,
}

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/keypoints")
}

/// Every `<stem>.<detector>.json` fixture, sorted.
fn fixtures(detector: &str) -> Vec<(String, Fixture)> {
    let suffix = format!(".{detector}.json");
    let mut names: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(&suffix))
        .collect();
    names.sort();
    assert!(
        names.len() >= 3,
        "expected >= 3 {detector} fixtures, got {names:?}"
    );
    names
        .into_iter()
        .map(|n| {
            let text = std::fs::read_to_string(dir().join(&n)).unwrap();
            (n, serde_json::from_str(&text).unwrap())
        })
        .collect()
}

/// One-to-one matches within `r` px, pairs taken greedily by increasing distance.
fn matches(ours: &[(f32, f32)], reference: &[(f32, f32)], r: f64) -> usize {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, a) in ours.iter().enumerate() {
        for (j, b) in reference.iter().enumerate() {
            let d = (f64::from(a.0) - f64::from(b.0)).hypot(f64::from(a.1) - f64::from(b.1));
            if d <= r {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_a, mut used_b) = (vec![false; ours.len()], vec![false; reference.len()]);
    let mut n = 0;
    for (_, i, j) in pairs {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            n += 1;
        }
    }
    n
}

/// Loads the fixture's image as `cv.imread(path, 0)` and checks it against OpenCV's gray.
fn gray_of(fx: &Fixture) -> GrayImage {
    let path = dir().join(&fx.image);
    let gray = load_gray(&path, GrayMode::Imread).unwrap();
    assert_eq!(gray.dim(), (fx.height, fx.width), "{}", fx.image);
    let stem = path.file_stem().unwrap().to_string_lossy().to_string();
    let cv = image::open(dir().join(format!("{stem}.imread_gray.png")))
        .unwrap()
        .to_luma8();
    assert_eq!(
        gray.as_slice().unwrap(),
        cv.as_raw().as_slice(),
        "gray of {}",
        fx.image
    );
    gray
}

/// Checks counts and precision / recall at radius `r` against `target`; returns the figures.
fn check(detector: &str, r: f64, target: f64, detect: impl Fn(&GrayImage) -> Vec<KeyPoint>) {
    for (name, fx) in fixtures(detector) {
        let gray = gray_of(&fx);
        let ours: Vec<(f32, f32)> = detect(&gray).iter().map(|p| (p.x, p.y)).collect();
        let reference: Vec<(f32, f32)> = fx
            .points
            .iter()
            .map(|p| (p[0] as f32, p[1] as f32))
            .collect();
        let m = matches(&ours, &reference, r) as f64;
        let (precision, recall) = (
            m / ours.len().max(1) as f64,
            m / reference.len().max(1) as f64,
        );
        let count_ratio = ours.len() as f64 / reference.len().max(1) as f64;
        println!(
            "{name}: ours {} opencv {} P@{r} {precision:.4} R@{r} {recall:.4}",
            ours.len(),
            reference.len()
        );
        assert!(
            (count_ratio - 1.0).abs() <= 0.02,
            "{name}: counts {} vs {}",
            ours.len(),
            reference.len()
        );
        assert!(
            precision >= target && recall >= target,
            "{name}: P {precision} R {recall}"
        );
    }
}

#[test]
fn gftt_matches_opencv_at_r0() {
    check("gftt", 0.0, 0.99, |g| {
        detect_gftt(&g.view(), &GfttParams::default()).unwrap()
    });
}

#[test]
fn gftt_responses_are_opencv_min_eigenvalues() {
    // goodFeaturesToTrackWithQuality's quality is the raw λ_min; ours must be bit-equal.
    for (name, fx) in fixtures("gftt") {
        let gray = gray_of(&fx);
        let ours = detect_gftt(&gray.view(), &GfttParams::default()).unwrap();
        let same = ours
            .iter()
            .zip(&fx.points)
            .filter(|(a, b)| a.x == b[0] as f32 && a.y == b[1] as f32 && a.response == b[2] as f32)
            .count();
        assert!(
            same as f64 >= 0.99 * fx.points.len() as f64,
            "{name}: {same}/{}",
            fx.points.len()
        );
    }
}

#[test]
fn orb_matches_opencv_at_r0() {
    // Stronger than the target (0.95 at r = 1): the ORB pipeline is integer-exact.
    check("orb", 0.0, 0.99, |g| {
        detect_orb(&g.view(), &OrbParams::default())
    });
}

#[test]
fn orb_matches_opencv_at_r1() {
    check("orb", 1.0, 0.95, |g| {
        detect_orb(&g.view(), &OrbParams::default())
    });
}
