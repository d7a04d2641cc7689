//! Bad arguments to the analysis commands are one-line errors that name the problem.

use std::process::Command;

fn fails_with(args: &[&str], needle: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_corvid"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "corvid {args:?} succeeded");
    assert!(
        err.contains(needle),
        "corvid {args:?}: {err:?} lacks {needle:?}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn analysis_commands_reject_bad_input_clearly() {
    let empty = std::env::temp_dir().join(format!("corvid-empty-{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let e = empty.to_str().unwrap();
    let out = empty.join("o");
    let o = out.to_str().unwrap();
    fails_with(
        &["eval", "--expert", "--policy", "greedy", "--out", o],
        "--policy",
    );
    fails_with(
        &["eval", "--expert", "--tools", "hammer", "--out", o],
        "hammer",
    );
    fails_with(
        &["eval", "--expert", "--episodes", "0", "--out", o],
        "--episodes",
    );
    fails_with(
        &["eval", "--checkpoint", e, "--out", o],
        "neither a checkpoint",
    );
    fails_with(
        &[
            "eval",
            "--checkpoint",
            e,
            "--claws-open-until",
            "NaN",
            "--out",
            o,
        ],
        "--claws-open-until",
    );
    fails_with(
        &[
            "eval",
            "--expert",
            "--tool-file",
            "/nonexistent.toml",
            "--out",
            o,
        ],
        "nonexistent",
    );
    fails_with(
        &["expert", "--claw-noise=-1", "--episodes", "1"],
        "--claw-noise",
    );
    fails_with(&["analyze", "--traces", e], "no trace files");
    fails_with(&["plot", "--run-dir", e, "--out", o], "metrics.csv");
    fails_with(
        &["render", "--trace", "/nonexistent.json", "--out", o],
        "nonexistent",
    );
    // JSON that is not a trace is skipped with a notice (here nothing else is left).
    std::fs::write(empty.join("eval.json"), "{\"tools\": {}}").unwrap();
    fails_with(&["analyze", "--traces", e], "no trace files");
    std::fs::write(empty.join("bad.json"), "{\"format\": \"corvid-trace\"").unwrap();
    fails_with(&["analyze", "--traces", e], "bad.json");
    let _ = std::fs::remove_dir_all(&empty);
}
