//! `corvid train`: a run folder (`corvid_rl::run`) with a progress bar.

use super::*;

pub(crate) fn cmd_train(
    config: &Path,
    run_dir: &Path,
    overrides: corvid_rl::run::Overrides,
    resume: bool,
    checkpoint_every: u64,
) -> Result<()> {
    use corvid_rl::run::{load_config, Run};
    use corvid_rl::trainer::Metrics;
    let mut run = if resume {
        let run = Run::resume(run_dir, overrides, checkpoint_every)?;
        if let Some(k) = overrides.reward_shaping_scale_m {
            say!(
                "update {}: reward_shaping_scale_m -> {k} (logged in {})",
                run.updates_done(),
                run_dir.join("config_changes.txt").display()
            );
        }
        if let Some(lr) = overrides.kfac_lr {
            say!(
                "update {}: kfac_lr -> {lr} (logged in {})",
                run.updates_done(),
                run_dir.join("config_changes.txt").display()
            );
        }
        say!(
            "resuming {} at update {}",
            corvid_rl::checkpoint::latest(run_dir)?.display(),
            run.updates_done()
        );
        run
    } else {
        Run::create_with_progress(
            run_dir,
            load_config(config)?,
            overrides,
            checkpoint_every,
            |r| {
                let e = &r.held_out;
                say!(
                    "perception pretraining {}/{} Adam steps ({} frames, {:.0} s): held-out mse {:.5}, gap error {:.2} cm (pinch < 3 cm) {:.2} cm (3-10 cm) {:.2} cm (held)",
                    r.step,
                    r.steps,
                    r.train_frames,
                    r.seconds,
                    r.held_out.mse,
                    e.gap_cm[0],
                    e.gap_cm[1],
                    e.gap_cm[3]
                );
            },
        )?
    };
    let total = run.trainer.config.updates;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_position(run.updates_done().min(total));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} updates {elapsed_precise} eta {eta} {msg}",
        )
        .expect("the template is valid"), // a constant
    );
    let mut recent: std::collections::VecDeque<Metrics> = std::collections::VecDeque::new();
    while !run.is_done() {
        let m = run.step()?;
        recent.push_back(m);
        if recent.len() > 50 {
            recent.pop_front();
        }
        let avg = |f: &dyn Fn(&Metrics) -> f32| {
            let v: Vec<f32> = recent.iter().map(f).filter(|x| x.is_finite()).collect();
            if v.is_empty() {
                f32::NAN
            } else {
                v.iter().sum::<f32>() / v.len() as f32
            }
        };
        let mut msg = format!(
            "{:.0} steps/s reward {:.1} length {:.0} grasp {:.2} success T {:.2} L {:.2} I {:.2}",
            avg(&|m| m.env_steps_per_s),
            avg(&|m| m.mean_episode_reward),
            avg(&|m| m.mean_episode_length),
            avg(&|m| m.grasp_rate),
            avg(&|m| m.success_rate_t),
            avg(&|m| m.success_rate_l),
            avg(&|m| m.success_rate_i),
        );
        // The aids' own progress: the curriculum's frontier and the reset's success, SAC's α.
        let last = recent.back().expect("pushed above"); // non-empty
        if last.curriculum_k.is_finite() {
            msg += &format!(
                " | curriculum k {:.0} from reset {:.3}",
                last.curriculum_k,
                avg(&|m| m.success_rate_from_reset)
            );
        }
        if last.sac_alpha.is_finite() {
            msg += &format!(" | SAC α {:.4}", last.sac_alpha);
        }
        bar.set_message(msg);
        bar.inc(1);
    }
    bar.finish();
    run.flush()?;
    say!(
        "wrote {} ({} updates), TensorBoard events in {}, checkpoints in {}",
        run_dir.join("metrics.csv").display(),
        run.updates_done(),
        run_dir.join("tb").display(),
        run_dir.join("checkpoints").display()
    );
    Ok(())
}
