//! `corvid plot`: the paper's Figure 2 of one or more runs.

use super::*;

pub(crate) fn cmd_plot(run_dirs: &[PathBuf], out: &Path, window: usize) -> Result<()> {
    use corvid_analysis::pictures;
    let runs = run_dirs
        .iter()
        .map(|d| pictures::read_metrics(d).map_err(|e| anyhow::anyhow!(e)))
        .collect::<Result<Vec<_>>>()?;
    let png = pictures::figure2(&runs, window.max(1)).map_err(|e| anyhow::anyhow!(e))?;
    std::fs::write(out, png).with_context(|| format!("writing {}", out.display()))?;
    say!("{} run(s) -> {}", runs.len(), out.display());
    Ok(())
}
