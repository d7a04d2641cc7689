//! Pictures: episode GIFs and ghosted frame strips from traces, and the training-curve figure
//! (the paper's Figure 2) as a PNG. Text is DejaVu Sans, shipped with the crate and rasterised
//! anti-aliased by `ab_glyph`, so no system font is needed.

use std::path::{Path, PathBuf};

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use corvid_env::render::Renderer;
use corvid_env::trace::Trace;
use corvid_env::{video, EnvError};

/// A renderer that draws the trace's gripper (a variant's, if it recorded one).
fn trace_renderer(trace: &Trace, scale: u32) -> Renderer {
    let mut r = Renderer::new(scale);
    if let Some(start) = &trace.start {
        r.set_gripper(start.gripper());
        r.set_arena(start.arena());
    }
    r
}

/// Frames of a trace at `scale`: every `every`-th state (the reset's first).
pub fn frames(trace: &Trace, scale: u32, every: usize) -> (Vec<Vec<u8>>, u32, u32) {
    let states = trace.states();
    let mut r = trace_renderer(trace, scale);
    let f = states
        .iter()
        .step_by(every.max(1))
        .map(|s| r.render(&trace.tool_shape, s))
        .collect();
    (f, r.width(), r.height())
}

/// GIF bytes of a trace: every second step at 2/100 s per frame (real time).
pub fn gif(trace: &Trace, scale: u32, path: &Path) -> Result<(), EnvError> {
    let (f, w, h) = frames(trace, scale, 2);
    video::write_gif(path, &f, w, h, 2)
}

/// Ghosts behind each strip frame: this many preceding states…
pub const GHOSTS: usize = 3;
/// …this many steps apart.
pub const GHOST_SPACING: usize = 6;

/// Why a strip could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum StripError {
    /// No frames were asked for.
    #[error("no frames given")]
    NoFrames,
    /// A frame past the episode's end.
    #[error("step {step} is past the episode's end (it has {last} steps)")]
    PastEnd {
        /// The step asked for.
        step: usize,
        /// The episode's last step.
        last: usize,
    },
    /// Writing the image failed.
    #[error(transparent)]
    Write(#[from] EnvError),
}

/// A strip of the frames at `steps` (0 = the reset), each with semi-transparent ghosts of the
/// preceding states, as in the paper's figures. A step past the episode's end is an error.
pub fn strip(trace: &Trace, steps: &[usize], scale: u32, path: &Path) -> Result<(), StripError> {
    let states = trace.states();
    if steps.is_empty() {
        return Err(StripError::NoFrames);
    }
    if let Some(&step) = steps.iter().find(|&&s| s >= states.len()) {
        return Err(StripError::PastEnd {
            step,
            last: states.len() - 1,
        });
    }
    let mut r = trace_renderer(trace, scale);
    let panels: Vec<Vec<u8>> = steps
        .iter()
        .map(|&i| {
            let ghosts: Vec<_> = (1..=GHOSTS)
                .rev()
                .filter_map(|g| i.checked_sub(g * GHOST_SPACING))
                .map(|j| states[j])
                .collect();
            r.render_with_ghosts(&trace.tool_shape, &ghosts, &states[i])
        })
        .collect();
    let (img, w) = video::strip(&panels, r.width(), r.height(), 4);
    Ok(video::write_png(path, &img, w, r.height())?)
}

/// One training run's curves.
#[derive(Debug, Clone)]
pub struct RunCurves {
    /// A name for the column title.
    pub name: String,
    /// (update, mean episode reward) of the rows that finished episodes.
    pub reward: Vec<(f64, f64)>,
    /// (update, mean episode length).
    pub length: Vec<(f64, f64)>,
    /// (update, grasp rate).
    pub grasp: Vec<(f64, f64)>,
    /// (update, reach rate: req1 reached), for runs whose metrics have the column.
    pub reach: Vec<(f64, f64)>,
    /// Whether `reward` is the paper's reward of a run trained with another shaping scale.
    pub reward_is_paper: bool,
    /// (update, log10 of the step's real KL) for the updates that measured it (every row, not
    /// only those that finished episodes); empty for runs before the column existed.
    pub log10_kl: Vec<(f64, f64)>,
    /// (update, log10 of the KL K-FAC's factors predicted).
    pub log10_kl_predicted: Vec<(f64, f64)>,
    /// log10 of the clip's target, ½·kfac_kl_clip, when the run folder's config gives it.
    pub log10_kl_target: Option<f64>,
}

/// Reads `metrics.csv` of a run folder (rows without finished episodes are skipped).
pub fn read_metrics(run_dir: &Path) -> Result<RunCurves, String> {
    let path: PathBuf = run_dir.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| format!("{}: no column {name}", path.display()))
    };
    // A run trained with its own shaping scale is plotted with the paper's reward, so that
    // runs compare; older runs have neither that column nor the reach rate.
    let paper = col("mean_episode_reward_paper").ok();
    let trained = col("mean_episode_reward")?;
    let shaped = paper.is_some_and(|p| {
        text.lines().skip(1).any(|l| {
            let v: Vec<&str> = l.split(',').collect();
            v.get(p) != v.get(trained)
        })
    });
    let (cu, cr, cl, cg) = (
        col("update")?,
        match paper {
            Some(p) if shaped => p,
            _ => trained,
        },
        col("mean_episode_length")?,
        col("grasp_rate")?,
    );
    let creach = col("reach_rate").ok();
    let mut c = RunCurves {
        name: run_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        reward: vec![],
        length: vec![],
        grasp: vec![],
        reach: vec![],
        reward_is_paper: shaped,
        log10_kl: vec![],
        log10_kl_predicted: vec![],
        log10_kl_target: kl_target(run_dir),
    };
    let (ckl, cklp) = (col("kl").ok(), col("kl_predicted").ok());
    for (k, line) in lines.enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        let get = |i: usize| -> Result<f64, String> {
            v.get(i)
                .ok_or_else(|| format!("{} line {}: too few columns", path.display(), k + 2))?
                .parse::<f64>()
                .map_err(|e| format!("{} line {}: {e}", path.display(), k + 2))
        };
        let u = get(cu)?;
        for (column, series) in [(ckl, &mut c.log10_kl), (cklp, &mut c.log10_kl_predicted)] {
            if let Some(i) = column {
                let v = get(i)?;
                if v.is_finite() && v > 0.0 {
                    series.push((u, v.log10()));
                }
            }
        }
        let r = get(cr)?;
        if r.is_finite() {
            c.reward.push((u, r));
            c.length.push((u, get(cl)?));
            c.grasp.push((u, get(cg)?));
            if let Some(cr) = creach {
                c.reach.push((u, get(cr)?));
            }
        }
    }
    Ok(c)
}

/// log10(½·kfac_kl_clip) from the run folder's `config.toml`, if it has one.
fn kl_target(run_dir: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(run_dir.join("config.toml")).ok()?;
    let clip = text.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == "kfac_kl_clip").then(|| v.trim().parse::<f64>().ok())?
    })?;
    (clip > 0.0).then(|| (0.5 * clip).log10())
}

/// Running average over the last `window` points.
pub fn running_average(xs: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(xs.len());
    let mut sum = 0.0;
    for (i, &(x, y)) in xs.iter().enumerate() {
        sum += y;
        if i >= window {
            sum -= xs[i - window].1;
        }
        out.push((x, sum / (i + 1).min(window) as f64));
    }
    out
}

fn colour(r: u8, g: u8, b: u8, a: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(r, g, b, a));
    p.anti_alias = true;
    p
}

/// The figures' typeface: DejaVu Sans, shipped with the crate (`fonts/`, licence beside it), so
/// no system font is needed at run time.
static FONT_TTF: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

fn font() -> &'static FontRef<'static> {
    static FONT: std::sync::OnceLock<FontRef<'static>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_TTF).expect("the shipped font parses"))
    // a constant file
}

/// Pixel height of text of `size` 1 (the figures' small labels).
const TEXT_PX: f32 = 11.0;

/// Width in pixels of `s` at `size` (see [`text`]).
pub fn text_width(s: &str, size: f32) -> f32 {
    let f = font().as_scaled(PxScale::from(TEXT_PX * size));
    let mut w = 0.0;
    let mut prev = None;
    for ch in s.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            w += f.kern(p, id);
        }
        w += f.h_advance(id);
        prev = Some(id);
    }
    w
}

/// Draws `s` at (x, y) (the top-left of its line), anti-aliased, `size` × the small labels'
/// height, in the paint's colour.
pub fn text(pm: &mut Pixmap, x: f32, y: f32, s: &str, size: f32, paint: &Paint) {
    let color = match &paint.shader {
        tiny_skia::Shader::SolidColor(c) => *c,
        _ => Color::BLACK,
    };
    let f = font().as_scaled(PxScale::from(TEXT_PX * size));
    let (w, h) = (pm.width() as i32, pm.height() as i32);
    let baseline = y + f.ascent();
    let mut pen = x;
    let mut prev = None;
    for ch in s.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            pen += f.kern(p, id);
        }
        let glyph = id.with_scale_and_position(f.scale(), ab_glyph::point(pen, baseline));
        pen += f.h_advance(id);
        prev = Some(id);
        let Some(outline) = font().outline_glyph(glyph) else {
            continue; // a space
        };
        let bounds = outline.px_bounds();
        let pixels = pm.pixels_mut();
        outline.draw(|gx, gy, coverage| {
            let (px, py) = (
                bounds.min.x as i32 + gx as i32,
                bounds.min.y as i32 + gy as i32,
            );
            if px < 0 || py < 0 || px >= w || py >= h {
                return;
            }
            let a = (coverage.clamp(0.0, 1.0) * color.alpha()).clamp(0.0, 1.0);
            let dst = &mut pixels[(py * w + px) as usize];
            // Source-over in premultiplied 8-bit.
            let blend = |src: f32, d: u8| -> u8 {
                (src * a * 255.0 + d as f32 * (1.0 - a))
                    .round()
                    .clamp(0.0, 255.0) as u8
            };
            let out = tiny_skia::PremultipliedColorU8::from_rgba(
                blend(color.red(), dst.red()),
                blend(color.green(), dst.green()),
                blend(color.blue(), dst.blue()),
                blend(1.0, dst.alpha()),
            );
            if let Some(c) = out {
                *dst = c;
            }
        });
    }
}

fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-9);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 {
        out.push(t);
        t += step;
    }
    out
}

fn fmt_tick(v: f64) -> String {
    let v = if v.abs() < 1e-9 { 0.0 } else { v }; // no "-0"
    if v.abs() >= 1000.0 {
        format!("{:.0}k", v / 1000.0)
    } else if v.fract().abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// A panel's axis ranges (x from 0, y padded) for a non-empty series.
fn axes(data: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let (xlo, xhi) = (
        data[0].0.min(0.0),
        data.last().map(|d| d.0).unwrap_or(1.0).max(1.0),
    );
    let ylo = data.iter().map(|d| d.1).fold(f64::INFINITY, f64::min);
    let yhi = data.iter().map(|d| d.1).fold(f64::NEG_INFINITY, f64::max);
    // A flat series gets a visible band around it.
    let pad = if yhi - ylo < 1e-6 {
        yhi.abs().max(1.0) * 0.1
    } else {
        (yhi - ylo) * 0.05
    };
    (xlo, xhi, ylo - pad, yhi + pad)
}

/// One panel: raw series (light) and its running average (dark).
#[allow(clippy::too_many_arguments)]
fn panel(
    pm: &mut Pixmap,
    x0: f32,
    y0: f32,
    w: f32,
    h: f32,
    title: &str,
    data: &[(f64, f64)],
    window: usize,
    empty_note: &str,
) {
    let ink = colour(30, 30, 30, 255);
    let (px, py, pw, ph) = (x0 + 56.0, y0 + 22.0, w - 70.0, h - 50.0);
    text(pm, x0 + 56.0, y0 + 4.0, title, 1.5, &ink);
    let frame = Rect::from_xywh(px, py, pw, ph).expect("positive size"); // sizes are constants
    let mut pb = PathBuilder::new();
    pb.push_rect(frame);
    let border = pb.finish().expect("a rectangle");
    pm.stroke_path(
        &border,
        &ink,
        &Stroke::default(),
        Transform::identity(),
        None,
    );
    if data.is_empty() {
        text(pm, px + 10.0, py + ph / 2.0, empty_note, 1.0, &ink);
        return;
    }
    let (xlo, xhi, ylo, yhi) = axes(data);
    let sx = |x: f64| px + ((x - xlo) / (xhi - xlo)) as f32 * pw;
    let sy = |y: f64| py + ph - ((y - ylo) / (yhi - ylo)) as f32 * ph;
    for t in nice_ticks(ylo, yhi, 5) {
        text(pm, x0 + 2.0, sy(t) - 4.0, &fmt_tick(t), 1.0, &ink);
        if let Some(r) = Rect::from_xywh(px - 4.0, sy(t), 4.0, 1.0) {
            pm.fill_rect(r, &ink, Transform::identity(), None);
        }
    }
    for t in nice_ticks(xlo, xhi, 5) {
        let s = fmt_tick(t);
        text(
            pm,
            sx(t) - text_width(&s, 1.0) / 2.0,
            py + ph + 6.0,
            &s,
            1.0,
            &ink,
        );
    }
    text(pm, px + pw - 56.0, py + ph + 18.0, "updates", 1.0, &ink);
    for (series, paint, width) in [
        (data.to_vec(), colour(120, 160, 220, 140), 1.0),
        (running_average(data, window), colour(20, 60, 160, 255), 2.0),
    ] {
        let mut pb = PathBuilder::new();
        for (k, &(x, y)) in series.iter().enumerate() {
            if k == 0 {
                pb.move_to(sx(x), sy(y));
            } else {
                pb.line_to(sx(x), sy(y));
            }
        }
        if series.len() == 1 {
            pb.line_to(sx(series[0].0) + 1.0, sy(series[0].1));
        }
        if let Some(p) = pb.finish() {
            let stroke = Stroke {
                width,
                ..Stroke::default()
            };
            pm.stroke_path(&p, &paint, &stroke, Transform::identity(), None);
        }
    }
}

/// The paper's Figure 2 for `runs`: reward, episode length and grasp rate against updates (and
/// the reach rate, req1, below them), raw
/// and running average over `window` rows, one column per run. Returns PNG bytes.
pub fn figure2(runs: &[RunCurves], window: usize) -> Result<Vec<u8>, String> {
    let (cw, ch) = (420.0f32, 230.0f32);
    let w = (cw * runs.len().max(1) as f32) as u32;
    let h = (ch * 5.0 + 30.0) as u32;
    let mut pm = Pixmap::new(w, h).ok_or("empty figure")?;
    pm.fill(Color::WHITE);
    let ink = colour(30, 30, 30, 255);
    for (k, run) in runs.iter().enumerate() {
        let x0 = k as f32 * cw;
        text(&mut pm, x0 + 56.0, 6.0, &run.name, 2.0, &ink);
        panel(
            &mut pm,
            x0,
            30.0,
            cw,
            ch,
            if run.reward_is_paper {
                "mean episode reward (paper's)"
            } else {
                "mean episode reward"
            },
            &run.reward,
            window,
            "no finished episodes",
        );
        panel(
            &mut pm,
            x0,
            30.0 + ch,
            cw,
            ch,
            "mean episode length",
            &run.length,
            window,
            "no finished episodes",
        );
        panel(
            &mut pm,
            x0,
            30.0 + 2.0 * ch,
            cw,
            ch,
            "grasp rate",
            &run.grasp,
            window,
            "no finished episodes",
        );
        panel(
            &mut pm,
            x0,
            30.0 + 3.0 * ch,
            cw,
            ch,
            "reach rate (req1)",
            &run.reach,
            window,
            if run.reward.is_empty() {
                "no finished episodes"
            } else {
                "not recorded by this run"
            },
        );
        let y0 = 30.0 + 4.0 * ch;
        panel(
            &mut pm,
            x0,
            y0,
            cw,
            ch,
            "log10 KL per update: real (blue), predicted (grey)",
            &run.log10_kl,
            window,
            "not recorded by this run",
        );
        kl_overlay(&mut pm, x0, y0, cw, ch, run);
    }
    encode_png(&pm)
}

/// Over the KL panel (same axes as `panel` draws for `run.log10_kl`): the predicted KL's
/// running average in grey and the clip's target as a red line, so a run whose steps overshoot
/// the clip shows at a glance.
fn kl_overlay(pm: &mut Pixmap, x0: f32, y0: f32, w: f32, h: f32, run: &RunCurves) {
    let data = &run.log10_kl;
    if data.is_empty() {
        return;
    }
    let (px, py, pw, ph) = (x0 + 56.0, y0 + 22.0, w - 70.0, h - 50.0);
    // The axes `panel` chose.
    let (xlo, xhi, ylo, yhi) = axes(data);
    let sx = |x: f64| px + ((x - xlo) / (xhi - xlo)) as f32 * pw;
    let sy = |y: f64| py + ph - ((y.clamp(ylo, yhi) - ylo) / (yhi - ylo)) as f32 * ph;
    let line = |pm: &mut Pixmap, pts: &[(f64, f64)], paint: Paint, width: f32| {
        let mut pb = PathBuilder::new();
        for (k, &(x, y)) in pts.iter().enumerate() {
            if k == 0 {
                pb.move_to(sx(x), sy(y));
            } else {
                pb.line_to(sx(x), sy(y));
            }
        }
        if let Some(p) = pb.finish() {
            let stroke = Stroke {
                width,
                ..Stroke::default()
            };
            pm.stroke_path(&p, &paint, &stroke, Transform::identity(), None);
        }
    };
    let window = (data.len() / 50).max(1);
    line(
        pm,
        &running_average(&run.log10_kl_predicted, window),
        colour(110, 110, 110, 255),
        1.5,
    );
    if let Some(t) = run.log10_kl_target {
        line(pm, &[(xlo, t), (xhi, t)], colour(200, 30, 30, 255), 1.5);
        text(
            pm,
            px + 4.0,
            sy(t) - 12.0,
            "clip target",
            1.0,
            &colour(200, 30, 30, 255),
        );
    }
}

/// PNG bytes (RGB) of an opaque pixmap.
fn encode_png(pm: &Pixmap) -> Result<Vec<u8>, String> {
    let rgb: Vec<u8> = pm
        .data()
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, pm.width(), pm.height());
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(&rgb).map_err(|e| e.to_string())?;
    w.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_a_proportional_anti_aliased_font() {
        // Proportional: "iiii" is far narrower than "MMMM" (a bitmap font gives them one width).
        assert!(text_width("iiii", 1.0) * 2.5 < text_width("MMMM", 1.0));
        assert!((text_width("ab", 2.0) - 2.0 * text_width("ab", 1.0)).abs() < 0.5);
        let mut pm = Pixmap::new(120, 40).unwrap();
        pm.fill(Color::WHITE);
        text(&mut pm, 4.0, 4.0, "Reward 58", 1.5, &colour(0, 0, 0, 255));
        let lum: Vec<u8> = pm.pixels().iter().map(|p| p.green()).collect();
        let ink = lum.iter().filter(|&&v| v < 64).count();
        let edge = lum.iter().filter(|&&v| (64..224).contains(&v)).count();
        assert!(ink > 40, "glyphs are drawn ({ink} dark pixels)");
        assert!(edge > 20, "edges are anti-aliased ({edge} grey pixels)");
        // Clipped at the border without a panic.
        text(&mut pm, 110.0, 35.0, "overflow", 2.0, &colour(0, 0, 0, 255));
    }

    #[test]
    fn running_average_and_ticks() {
        let xs: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, i as f64)).collect();
        let r = running_average(&xs, 2);
        assert_eq!(
            r.iter().map(|p| p.1).collect::<Vec<_>>(),
            [0.0, 0.5, 1.5, 2.5, 3.5]
        );
        assert_eq!(nice_ticks(0.0, 10.0, 5), [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    }

    #[test]
    fn the_figure_draws_text_and_curves() {
        let run = RunCurves {
            name: "test".into(),
            reward: (0..50).map(|i| (i as f64, 50.0 + i as f64)).collect(),
            length: (0..50).map(|i| (i as f64, 500.0 - i as f64)).collect(),
            grasp: vec![],
            reach: (0..50).map(|i| (i as f64, i as f64 / 50.0)).collect(),
            reward_is_paper: false,
            log10_kl: (0..50)
                .map(|i| (i as f64, -3.0 + (i % 7) as f64 * 0.1))
                .collect(),
            log10_kl_predicted: (0..50).map(|i| (i as f64, -3.5)).collect(),
            log10_kl_target: Some(-3.3),
        };
        let png = figure2(&[run.clone(), run], 10).unwrap();
        let mut dec = png::Decoder::new(std::io::Cursor::new(png))
            .read_info()
            .unwrap();
        let mut buf = vec![0; dec.output_buffer_size().unwrap()];
        let info = dec.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (840, 1180));
        // The dark running-average blue appears, and so does the text's ink.
        let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks_exact(3).collect();
        assert!(px.iter().any(|p| p[2] > 120 && p[0] < 60));
        // The KL panel's clip-target line (red).
        assert!(px.iter().any(|p| p[0] == 200 && p[1] == 30 && p[2] == 30));
        assert!(px.iter().any(|p| p[0] == 30 && p[1] == 30));
    }
}
