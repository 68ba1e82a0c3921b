//! SIFT parity with OpenCV 4.7 on natural photos: `tests/fixtures/keypoints/sift/*.png` (gray
//! crops) and OpenCV's `cv.SIFT_create().detect` points for them (`*.json`, `[x, y, response,
//! size]`), written by `scripts/fixtures/make_sift_fixtures.py`.
//!
//! Per image: the point count within 2 % of OpenCV's, and recall and precision >= 0.95 with
//! one-to-one greedy matching (closest pairs first) within 1 px. Matched points must also
//! agree on size and response, and the FocusFlow masks (`mask[int(y), int(x)] = 255`) must
//! agree on 99 % of their pixels (intersection over union).

use std::collections::HashSet;

use std::path::{Path, PathBuf};

use focusflow::data::keypoints::sift::{detect_sift, SiftParams};
use focusflow::data::keypoints::{GrayImage, KeyPoint};

const FIXTURES: &str = "tests/fixtures/keypoints/sift";
const IMAGES: [&str; 4] = [
    "coffee_384x512",
    "astronaut_256x320",
    "chelsea_217x301",
    "camera_160x200",
];

fn load_gray(path: &Path) -> GrayImage {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let image::DynamicImage::ImageLuma8(gray) = img else {
        panic!("{}: not an 8-bit gray PNG", path.display());
    };
    let (w, h) = gray.dimensions();
    GrayImage::from_shape_vec((h as usize, w as usize), gray.into_raw()).expect("w*h bytes")
}

fn load_points(path: &Path) -> Vec<[f32; 4]> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// One-to-one greedy matching within `radius`: all pairs closer than `radius`, closest first,
/// each point used at most once. Returns the matched index pairs.
fn greedy_match(ours: &[KeyPoint], theirs: &[[f32; 4]], radius: f32) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for (i, a) in ours.iter().enumerate() {
        for (j, b) in theirs.iter().enumerate() {
            let d = ((a.x - b[0]).powi(2) + (a.y - b[1]).powi(2)).sqrt();
            if d <= radius {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|p, q| p.0.total_cmp(&q.0));
    let (mut used_a, mut used_b) = (vec![false; ours.len()], vec![false; theirs.len()]);
    let mut matched = Vec::new();
    for (_, i, j) in pairs {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            matched.push((i, j));
        }
    }
    matched
}

/// The mask pixels `(int(x), int(y))` of a point list (coordinates are >= 0, so `as` truncates
/// like Python's `int`).
fn mask_pixels(points: impl Iterator<Item = (f32, f32)>) -> HashSet<(i64, i64)> {
    points.map(|(x, y)| (x as i64, y as i64)).collect()
}

#[test]
fn sift_matches_opencv_on_natural_photos() {
    let mut failures = Vec::new();
    for name in IMAGES {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(FIXTURES);
        let img = load_gray(&dir.join(format!("{name}.png")));
        let theirs = load_points(&dir.join(format!("{name}.json")));
        let ours = detect_sift(&img, &SiftParams::default());
        let matched = greedy_match(&ours, &theirs, 1.0);
        let exact = greedy_match(&ours, &theirs, 1e-3).len();
        let recall = matched.len() as f64 / theirs.len() as f64;
        let precision = matched.len() as f64 / ours.len().max(1) as f64;
        let count_err = (ours.len() as f64 - theirs.len() as f64).abs() / theirs.len() as f64;
        // Matched points: size and response as OpenCV reports them.
        let attr_ok = matched
            .iter()
            .filter(|&&(i, j)| {
                let (a, b) = (&ours[i], &theirs[j]);
                (a.size - b[3]).abs() <= 1e-3 * b[3] && (a.response - b[2]).abs() <= 1e-3 * b[2]
            })
            .count() as f64
            / matched.len().max(1) as f64;
        let ours_mask = mask_pixels(ours.iter().map(|k| (k.x, k.y)));
        let their_mask = mask_pixels(theirs.iter().map(|k| (k[0], k[1])));
        let inter = ours_mask.intersection(&their_mask).count();
        let iou = inter as f64 / (ours_mask.len() + their_mask.len() - inter).max(1) as f64;
        println!(
            "{name}: ours {} opencv {} (count err {:.2} %), r=1: recall {recall:.4} precision \
             {precision:.4}, r=0.001: {exact} matched, size/response agree on {:.2} %, mask IoU \
             {iou:.4}",
            ours.len(),
            theirs.len(),
            100.0 * count_err,
            100.0 * attr_ok
        );
        if count_err > 0.02 || recall < 0.95 || precision < 0.95 || attr_ok < 0.95 || iou < 0.99 {
            failures.push(name);
        }
    }
    assert!(failures.is_empty(), "parity below target on {failures:?}");
}
