//! Every config shipped in `configs/` parses and passes validation, so a renamed or
//! mis-combined field is caught here and not an hour into a run.

use std::path::Path;

#[test]
fn every_shipped_config_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("the configs folder") {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            if let Err(e) = corvid_rl::run::load_config(&path) {
                panic!("{}: {e}", path.display());
            }
            seen += 1;
        }
    }
    assert!(seen >= 3, "found only {seen} configs in {}", dir.display());
}
