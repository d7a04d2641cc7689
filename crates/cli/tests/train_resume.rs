//! `corvid train` killed mid-run and resumed gives exactly the metrics of a run never stopped.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn corvid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_corvid"))
}

/// A small run: 2 workers, 25 steps per update (an episode ends every 20 updates).
fn small_config(dir: &Path) -> PathBuf {
    let fast = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/fast.toml"
    ))
    .unwrap();
    let text: String = fast
        .lines()
        .map(|l| {
            if l.starts_with("workers") {
                "workers = [\"T\", \"random\"]".to_string()
            } else if l.starts_with("num_steps") {
                "num_steps = 25".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let path = dir.join("small.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// metrics.csv without its wall-clock column.
fn metrics(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let clock = text
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "env_steps_per_s")
        .expect("the wall-clock column");
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != clock)
                .map(|(_, v)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

#[test]
fn a_killed_and_resumed_run_matches_an_unbroken_one() {
    let root = std::env::temp_dir().join(format!("corvid-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = small_config(&root);
    let (straight, broken) = (root.join("straight"), root.join("broken"));
    let run = |dir: &Path, updates: &str, extra: &[&str]| {
        let out = corvid()
            .args(["train", "--config"])
            .arg(&cfg)
            .arg("--run-dir")
            .arg(dir)
            .args(["--updates", updates, "--checkpoint-every", "3"])
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&straight, "30", &[]);

    // The same run, killed (SIGKILL) once a checkpoint exists, then resumed.
    let mut child = corvid()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&broken)
        .args(["--updates", "1000", "--checkpoint-every", "3"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let latest = broken.join("checkpoints/latest");
    let t0 = Instant::now();
    while !latest.exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let at = std::fs::read_to_string(&latest).unwrap();
    assert!(at.starts_with("update-"), "{at}");
    run(&broken, "30", &["--resume"]);
    assert_eq!(metrics(&straight).len(), 31);
    assert_eq!(metrics(&straight), metrics(&broken), "killed at {at}");

    // Bad input is a clear error.
    let out = corvid()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&straight)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
    let out = corvid()
        .args(["train", "--resume", "--run-dir"])
        .arg(root.join("nothing"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to resume"));

    // A shaping curriculum: a resumed run may change k_w; the change is logged and saved.
    let out = corvid()
        .args([
            "train",
            "--resume",
            "--updates",
            "33",
            "--reward-shaping-scale=-1",
        ])
        .arg("--run-dir")
        .arg(&broken)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("shaping scale"));
    run(
        &broken,
        "33",
        &["--resume", "--reward-shaping-scale", "0.1"],
    );
    let log = std::fs::read_to_string(broken.join("config_changes.txt")).unwrap();
    assert!(
        log.contains("update 30: reward_shaping_scale_m 1.15"),
        "{log}"
    );
    let saved = std::fs::read_to_string(broken.join("config.toml")).unwrap();
    assert!(saved.contains("reward_shaping_scale_m = 0.1"), "{saved}");
    assert_eq!(metrics(&broken).len(), 34);

    // ... and K-FAC's learning rate, likewise.
    let out = corvid()
        .args(["train", "--resume", "--updates", "35", "--kfac-lr", "0"])
        .arg("--run-dir")
        .arg(&broken)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("kfac_lr"));
    run(&broken, "35", &["--resume", "--kfac-lr", "0.5"]);
    let log = std::fs::read_to_string(broken.join("config_changes.txt")).unwrap();
    assert!(log.contains("update 33: kfac_lr 0.25 -> 0.5"), "{log}");
    let saved = std::fs::read_to_string(broken.join("config.toml")).unwrap();
    assert!(saved.contains("kfac_lr = 0.5"), "{saved}");
    assert_eq!(metrics(&broken).len(), 36);
    let _ = std::fs::remove_dir_all(&root);
}
