//! The binary's errors say their cause once (issue 32): a missing or broken weights file, a
//! missing config, and a garbage PNG given to `keypoints` and to `infer`. Each line used to
//! repeat the cause, because an error type put it in its message and also returned it as its
//! `source()`, and the binary printed the whole chain.

use std::path::Path;
use std::process::Command;

use focusflow::autograd::params::ParamStore;
use focusflow::nets::cce::FusionType;
use focusflow::nets::raft::{Raft, RaftConfig};

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");

/// A fresh temp folder, removed when dropped.
fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

/// The error line the binary prints for `args` (it must fail).
fn error_of(args: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(args)
        .output()
        .expect("run focusflow");
    assert!(!out.status.success(), "focusflow {args:?} succeeded");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = stderr
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_else(|| panic!("no error line in {stderr}"));
    line.to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts `line` names `path` and says `cause`, each exactly once.
fn once(line: &str, path: &Path, cause: &str) {
    assert_eq!(line.matches(s(path)).count(), 1, "{path:?} in {line}");
    assert_eq!(line.matches(cause).count(), 1, "{cause:?} in {line}");
}

/// The innermost message of the `image` crate's error for `path`: the decoder's own words.
fn decoder_message(path: &Path) -> String {
    let err = image::open(path).expect_err("garbage");
    let mut e: &dyn std::error::Error = &err;
    while let Some(next) = e.source() {
        e = next;
    }
    e.to_string()
}

const NOT_FOUND: &str = "No such file or directory";

#[test]
fn weights_and_config_errors_say_their_cause_once() {
    let dir = tmp();
    let d = dir.path();
    let (img, out) = (d.join("a.png"), d.join("o.flo"));
    let infer = |weights: &Path| {
        error_of(&[
            "infer",
            "--model",
            "raft",
            "--weights",
            s(weights),
            "--img1",
            s(&img),
            "--img2",
            s(&img),
            "--out",
            s(&out),
        ])
    };
    for missing in ["none.safetensors", "none.pth"] {
        let path = d.join(missing);
        let line = infer(&path);
        once(&line, &path, NOT_FOUND);
        assert!(line.starts_with("error: loading raft weights"), "{line}");
    }
    // Not a safetensors file: its header length is 8 ASCII bytes, far too large.
    let garbage = d.join("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file").unwrap();
    let line = infer(&garbage);
    once(&line, &garbage, "HeaderTooLarge");
    let config = d.join("none.toml");
    once(
        &error_of(&["train", "--config", s(&config)]),
        &config,
        NOT_FOUND,
    );
}

#[test]
fn garbage_png_says_the_decoders_message_once() {
    let dir = tmp();
    let d = dir.path();
    // A PNG signature, then no IHDR chunk.
    let junk = d.join("junk.png");
    std::fs::write(&junk, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let line = error_of(&[
        "keypoints",
        "--detector",
        "orb",
        "--input",
        s(&junk),
        "--out",
        s(&d.join("masks")),
    ]);
    once(&line, &junk, &decoder_message(&junk));

    // Ends in an IEND chunk (so it reaches the decoder), with a corrupt IHDR chunk.
    let mut bytes = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR garbage garbage".to_vec();
    bytes.extend([0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82]);
    let corrupt = d.join("corrupt.png");
    std::fs::write(&corrupt, &bytes).unwrap();
    let cause = decoder_message(&corrupt);
    let weights = d.join("raft_small.safetensors");
    let store = ParamStore::<f32>::new(0);
    let cfg = RaftConfig::by_name("raft-small", FusionType::default(), true).unwrap();
    let _net = Raft::new(&store.root(), cfg);
    store.save_safetensors(&weights).unwrap();
    let line = error_of(&[
        "infer",
        "--model",
        "raft-small",
        "--weights",
        s(&weights),
        "--img1",
        s(&corrupt),
        "--img2",
        s(&corrupt),
        "--out",
        s(&d.join("o.flo")),
    ]);
    once(&line, &corrupt, &cause);
}
