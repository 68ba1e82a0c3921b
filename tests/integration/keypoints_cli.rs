//! `focusflow keypoints` on bad input gives errors that name the file, and on good input writes
//! the mask and JSON.

use std::path::{Path, PathBuf};

use focusflow::cli::keypoints::{run, Detector, GrayArg, KeypointsArgs};
use focusflow::data::keypoints::tree::Dataset;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff_kpcli_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn args(input: &Path, out: &Path, detector: Detector) -> KeypointsArgs {
    KeypointsArgs {
        detector,
        input: Some(input.to_path_buf()),
        out: out.to_path_buf(),
        json: true,
        gray: GrayArg::Imread,
        dataset: None,
        root: None,
    }
}

fn err_text(a: &KeypointsArgs) -> String {
    format!("{:#}", run(a).expect_err("must fail"))
}

#[test]
fn bad_inputs_are_clear_errors() {
    let d = tmp("bad");
    let out = d.join("out");
    // Empty folder.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(err_text(&args(&empty, &out, Detector::Orb)).contains("no images"));
    // Missing file.
    let missing = d.join("missing.png");
    assert!(err_text(&args(&missing, &out, Detector::Orb)).contains("does not exist"));
    // A truncated / garbage PNG.
    let junk = d.join("junk.png");
    std::fs::write(&junk, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let e = err_text(&args(&junk, &out, Detector::Gftt));
    assert!(
        e.contains("cannot read image") && e.contains("junk.png"),
        "{e}"
    );
    // A 16-bit PNG.
    let deep = d.join("deep.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(40, 30, image::Luma([1000]))
        .save(&deep)
        .unwrap();
    let e = err_text(&args(&deep, &out, Detector::Orb));
    assert!(e.contains("16 bits") && e.contains("deep.png"), "{e}");
    // --dataset with --root one folder too high (where `synth chairs --out` writes) names
    // the folder that was meant
    let above = d.join("synth");
    std::fs::create_dir_all(above.join("FlyingChairs_release/data")).unwrap();
    std::fs::write(above.join("FlyingChairs_release/data/00001_img1.ppm"), b"").unwrap();
    let mut a = args(&empty, &out, Detector::Orb);
    (a.input, a.dataset, a.root) = (None, Some(Dataset::Chairs), Some(above.clone()));
    let e = err_text(&a);
    let meant = above.join("FlyingChairs_release");
    assert!(
        e.contains("no chairs frames") && e.contains(&format!("itself: {}", meant.display())),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn writes_mask_and_json() {
    let d = tmp("good");
    let src =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/keypoints/coffee_240x320.png");
    let out = d.join("out");
    run(&args(&src, &out, Detector::Gftt)).unwrap();
    let mask = image::open(out.join("coffee_240x320.png"))
        .unwrap()
        .to_luma8();
    assert_eq!(mask.dimensions(), (320, 240));
    assert!(mask.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    let pts: Vec<[f32; 4]> =
        serde_json::from_str(&std::fs::read_to_string(out.join("coffee_240x320.json")).unwrap())
            .unwrap();
    let on = mask.pixels().filter(|p| p.0[0] == 255).count();
    // GFTT points are integer and >= 10 px apart, so each gets its own mask pixel.
    assert_eq!(on, pts.len());
    assert!(pts
        .iter()
        .all(|p| mask.get_pixel(p[0] as u32, p[1] as u32).0[0] == 255));
    std::fs::remove_dir_all(&d).unwrap();
}
