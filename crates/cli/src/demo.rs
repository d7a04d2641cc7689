//! `corvid demo`: an expert episode as a GIF and a strip of frames.

use super::*;

pub(crate) fn cmd_demo(
    tool: &str,
    seed: u64,
    out: &Path,
    scale: u32,
    strip: Option<&Path>,
) -> Result<()> {
    if !(1..=16).contains(&scale) {
        bail!("--scale must be between 1 and 16, got {scale}");
    }
    let kind = ToolKind::parse(tool)?;
    let mut env = Env::new(ToolChoice::Fixed(kind));
    let result = expert::run_episode(&mut env, seed, true)?;
    let trace = env.trace().context("the episode was recorded")?.clone();
    let states = trace.states();
    let mut renderer = Renderer::new(scale);
    let (w, h) = (renderer.width(), renderer.height());
    // Every second step at 2/100 s per frame: real time.
    let frames: Vec<Vec<u8>> = states
        .iter()
        .step_by(2)
        .map(|s| renderer.render(&trace.tool_shape, s))
        .collect();
    video::write_gif(out, &frames, w, h, 2)?;
    say!(
        "{}: {} steps, {}, reward {:.1} -> {}",
        kind.name(),
        result.steps,
        if result.success { "success" } else { "failure" },
        result.reward,
        out.display()
    );
    if let Some(path) = strip {
        let n = 6;
        let last = states.len() - 1;
        let panels: Vec<Vec<u8>> = (0..n)
            .map(|k| {
                let i = k * last / (n - 1);
                let ghosts: Vec<_> = (1..=3)
                    .rev()
                    .filter_map(|g| i.checked_sub(g * 6))
                    .map(|j| states[j])
                    .collect();
                renderer.render_with_ghosts(&trace.tool_shape, &ghosts, &states[i])
            })
            .collect();
        let (img, total_w) = video::strip(&panels, w, h, 4);
        video::write_png(path, &img, total_w, h)?;
        say!("strip of {n} frames -> {}", path.display());
    }
    Ok(())
}
