//! `corvid eval`, `analyze`, `render`, `plot` and `report` on a real (short) training run, and
//! the report opened in headless Chromium: every image on the page must load.

use std::path::Path;
use std::process::Command;

fn corvid(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_corvid"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "corvid {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

#[test]
fn the_report_of_a_short_run_opens_in_a_browser_with_every_image() {
    let root = std::env::temp_dir().join(format!("corvid-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let fast = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/fast.toml"
    ))
    .unwrap();
    let cfg = root.join("tiny.toml");
    let text: String = fast
        .lines()
        .map(|l| match l {
            l if l.starts_with("workers") => "workers = [\"T\", \"L_left\", \"I\"]".into(),
            l if l.starts_with("num_steps") => "num_steps = 200".into(),
            l => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&cfg, text).unwrap();
    let run = root.join("run");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    corvid(&[
        "train",
        "--config",
        &s(&cfg),
        "--run-dir",
        &s(&run),
        "--updates",
        "3",
    ]);

    // eval on the checkpoint, with JSON; analyze; render; plot.
    let ev = root.join("eval");
    let json = corvid(&[
        "eval",
        "--checkpoint",
        &s(&run),
        "--episodes",
        "2",
        "--out",
        &s(&ev),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    for tool in ["T", "L", "I"] {
        assert_eq!(v["tools"][tool]["episodes"], 2, "{json}");
        assert!(v["tools"][tool]["success_rate"].is_number());
    }
    let a = corvid(&["analyze", "--traces", &s(&ev.join("traces")), "--json"]);
    let a: serde_json::Value = serde_json::from_str(&a).unwrap();
    assert_eq!(a["episodes"].as_array().unwrap().len(), 6);
    // The eval folder itself (eval.json beside traces/) is accepted too, with the same result.
    let b = corvid(&["analyze", "--traces", &s(&ev), "--json"]);
    assert_eq!(serde_json::from_str::<serde_json::Value>(&b).unwrap(), a);
    assert!(a["tables"]["table4_correct_throw"].is_object());
    let trace = ev.join("traces/T_000.json");
    corvid(&[
        "render",
        "--trace",
        &s(&trace),
        "--out",
        &s(&root.join("t.gif")),
        "--scale",
        "2",
        "--strip",
        &s(&root.join("t.png")),
        "--frames",
        "0,10,20",
    ]);
    assert!(std::fs::metadata(root.join("t.gif")).unwrap().len() > 1000);
    corvid(&[
        "plot",
        "--run-dir",
        &s(&run),
        &s(&run),
        "--out",
        &s(&root.join("fig.png")),
    ]);
    // The expert evaluates the same way.
    let ex = corvid(&[
        "eval",
        "--expert",
        "--episodes",
        "2",
        "--tools",
        "T",
        "--out",
        &s(&root.join("ex")),
        "--json",
    ]);
    assert!(ex.contains("\"success_rate\""));

    // The report (evaluates by itself into RUN/eval), then the browser.
    corvid(&[
        "report",
        "--run-dir",
        &s(&run),
        "--episodes",
        "2",
        "--per-label",
        "1",
    ]);
    let page = run.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    let images = html.matches("<img ").count();
    assert!(images >= 2, "the curves and at least one GIF");
    assert!(html.contains("Table 1") && html.contains("Table 3"));
    if std::env::var("CORVID_SKIP_BROWSER").is_ok() {
        eprintln!("CORVID_SKIP_BROWSER set: not opening the report in a browser");
        return;
    }
    let browser = chromium().expect(
        "the report test needs Chromium (apt-get install chromium; scripts/test installs it), \
         or CORVID_SKIP_BROWSER=1 to skip this part",
    );
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--virtual-time-budget=15000",
            "--dump-dom",
        ])
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let want = format!("data-images-ok=\"{images}/{images}\"");
    assert!(
        dom.contains(&want),
        "{want} not in the rendered page; stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&root);
}
