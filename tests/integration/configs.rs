//! Every shipped experiment config (`configs/tiny/`, `configs/official/`) parses and passes
//! validation, so none of them rots.

use std::path::{Path, PathBuf};

use focusflow::train::config::Config;

/// The `.toml` files under `dir`, at any depth.
fn tomls(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            found.extend(tomls(&path));
        } else if path.extension().is_some_and(|e| e == "toml") {
            found.push(path);
        }
    }
    found
}

#[test]
fn every_config_in_configs_is_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let all = tomls(&dir);
    for path in &all {
        let c = Config::load(path, &[]).unwrap_or_else(|e| panic!("{e}"));
        assert!(!c.global.name.is_empty(), "{}", path.display());
    }
    let tiny = all
        .iter()
        .filter(|p| p.starts_with(dir.join("tiny")))
        .count();
    assert_eq!(tiny, 2, "configs/tiny: the 2-core RAFT and FocusRAFT");
    assert_eq!(
        all.len(),
        tiny + 59,
        "configs/official: one twin per official YAML"
    );
}
