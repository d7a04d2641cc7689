//! `corvid analyze`: behaviour labels and Tables 2–4 of a folder of traces.

use super::*;

pub(crate) fn cmd_analyze(traces: &Path, out: Option<&Path>, as_json: bool) -> Result<()> {
    use corvid_analysis::{behaviour, tables};
    // `corvid eval --out DIR` writes DIR/eval.json and DIR/traces/: take the eval folder too.
    let sub = traces.join("traces");
    let traces = if sub.is_dir() { sub.as_path() } else { traces };
    let mut files: Vec<PathBuf> = Vec::new();
    let mut listed: Vec<PathBuf> = std::fs::read_dir(traces)
        .with_context(|| format!("reading {}", traces.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    listed.sort();
    for f in listed {
        // JSON that is not a trace (an eval.json, an analysis) is skipped with a notice; a file
        // that claims to be a trace, or is not JSON at all, must load or the command fails.
        let text =
            std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
        let is_trace = match serde_json::from_str::<serde_json::Value>(&text) {
            Ok(v) => {
                v.get("format").and_then(|x| x.as_str()) == Some(corvid_env::trace::TRACE_FORMAT)
            }
            Err(_) => true,
        };
        if is_trace {
            files.push(f);
        } else {
            eprintln!("skipping {}: not an episode trace", f.display());
        }
    }
    if files.is_empty() {
        bail!("{}: no trace files (*.json)", traces.display());
    }
    let labelled: Vec<behaviour::EpisodeLabels> = files
        .par_iter()
        .map(|f| {
            let trace = corvid_env::trace::Trace::load(f)?;
            let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("?");
            Ok(behaviour::label(&trace, name))
        })
        .collect::<Result<_>>()?;
    let t = tables::tables(&labelled);
    let report = json!({"episodes": labelled, "tables": t});
    if let Some(path) = out {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if as_json {
        say!("{report}");
    } else {
        say!("{}", tables::tables_text(&t));
        let mut counts = std::collections::BTreeMap::new();
        for e in &labelled {
            for l in &e.labels {
                *counts.entry(l.label).or_insert(0usize) += 1;
            }
        }
        say!("labels over {} episodes: {counts:?}", labelled.len());
    }
    Ok(())
}
