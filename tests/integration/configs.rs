//! Every shipped experiment config parses and passes validation, so none of them rots.

use focusflow::train::config::Config;

#[test]
fn every_config_in_configs_is_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let c = Config::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
            assert!(!c.global.name.is_empty(), "{}", path.display());
            n += 1;
        }
    }
    assert!(
        n >= 20,
        "expected the official experiments and ablations, found {n} configs"
    );
}
