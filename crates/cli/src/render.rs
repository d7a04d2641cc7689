//! `corvid render`: a trace as a GIF or a ghosted strip.

use super::*;

pub(crate) fn cmd_render(
    trace: &Path,
    out: Option<&Path>,
    scale: u32,
    strip: Option<&Path>,
    frames: Option<&str>,
) -> Result<()> {
    use corvid_analysis::pictures;
    if !(1..=16).contains(&scale) {
        bail!("--scale must be between 1 and 16, got {scale}");
    }
    if out.is_none() && strip.is_none() {
        bail!("nothing to do: give --out X.gif and/or --strip X.png --frames …");
    }
    let t = corvid_env::trace::Trace::load(trace)?;
    if let Some(path) = out {
        pictures::gif(&t, scale, path)?;
        say!("{} steps -> {}", t.steps.len(), path.display());
    }
    if let Some(path) = strip {
        let steps: Vec<usize> = frames
            .unwrap_or_default()
            .split(',')
            .map(|f| {
                f.trim()
                    .parse::<usize>()
                    .map_err(|_| anyhow::anyhow!("--frames: {f:?} is not a step number"))
            })
            .collect::<Result<_>>()?;
        pictures::strip(&t, &steps, scale, path).map_err(|e| anyhow::anyhow!("--frames: {e}"))?;
        say!("strip of {} frames -> {}", steps.len(), path.display());
    }
    Ok(())
}
