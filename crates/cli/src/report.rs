//! `corvid report`: one self-contained HTML page of a run.

use super::*;

pub(crate) fn load_traces(dir: &Path) -> Result<Vec<(String, corvid_env::trace::Trace)>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    files
        .par_iter()
        .map(|f| {
            let name = f
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("?")
                .to_string();
            Ok((name, corvid_env::trace::Trace::load(f)?))
        })
        .collect()
}

pub(crate) fn cmd_report(
    run_dir: &Path,
    eval_dir: Option<&Path>,
    episodes: usize,
    per_label: usize,
    out: Option<&Path>,
) -> Result<()> {
    use corvid_analysis::{behaviour, eval, pictures, report, tables};
    let eval_dir = eval_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("eval"));
    let traces_dir = eval_dir.join("traces");
    if !traces_dir.exists() {
        say!(
            "no traces in {}: evaluating the latest checkpoint ({episodes} episodes per tool)",
            traces_dir.display()
        );
        // The run's own start settings (ReachDrag-v0's unless it trained on a variant).
        let start = corvid_rl::run::load_config(&run_dir.join("config.toml"))?.start_settings();
        cmd_eval(
            Some(run_dir),
            false,
            episodes,
            "T,L,I",
            &[],
            "mean",
            0,
            None,
            None,
            None,
            None,
            None,
            None,
            false,
            &start,
            &eval_dir,
            false,
        )?;
    }
    let traces = load_traces(&traces_dir)?;
    if traces.is_empty() {
        bail!("{}: no trace files", traces_dir.display());
    }
    let eps: Vec<eval::Episode> = traces
        .iter()
        .enumerate()
        .map(|(k, (_, t))| eval::Episode {
            group: behaviour::tool_group(t),
            index: k,
            seed: t.seed.unwrap_or(0),
            trace: t.clone(),
            // The report evaluates from the reset.
            expert_steps: 0,
        })
        .collect();
    let table1 = eval::table1(&eps);
    let labelled: Vec<behaviour::EpisodeLabels> =
        traces.iter().map(|(n, t)| behaviour::label(t, n)).collect();
    let t = tables::tables(&labelled);
    let curves = pictures::read_metrics(run_dir).map_err(|e| anyhow::anyhow!(e))?;
    let figure = pictures::figure2(&[curves], 100).map_err(|e| anyhow::anyhow!(e))?;
    let gif_dir = run_dir.join("report_gifs");
    std::fs::create_dir_all(&gif_dir)?;
    let gallery: Vec<report::GalleryItem> = report::pick_gallery(&labelled, per_label)
        .into_par_iter()
        .map(|(e, l)| {
            let ep = &labelled[e];
            let lab = &ep.labels[l];
            let path = gif_dir.join(format!(
                "{}_{}.gif",
                lab.label,
                ep.trace.trim_end_matches(".json")
            ));
            let (frames, w, h) = pictures::frames(&traces[e].1, 2, 3);
            corvid_env::video::write_gif(&path, &frames, w, h, 3)?;
            Ok(report::GalleryItem {
                label: lab.label.to_string(),
                trace: ep.trace.clone(),
                evidence: lab.evidence.clone(),
                steps: lab.steps,
                success: ep.success,
                gif: std::fs::read(&path)?,
            })
        })
        .collect::<Result<_>>()?;
    let note = format!(
        "Run folder {}; {} evaluated episodes from {}.",
        run_dir.display(),
        eps.len(),
        traces_dir.display()
    );
    let page = report::html(
        "Corvid report",
        &note,
        &figure,
        &table1,
        &labelled,
        &t,
        &gallery,
    );
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("report.html"));
    std::fs::write(&out, page).with_context(|| format!("writing {}", out.display()))?;
    say!("{}", eval::table1_text(&table1));
    say!("{}", tables::tables_text(&t));
    say!("report with {} GIFs -> {}", gallery.len(), out.display());
    Ok(())
}
