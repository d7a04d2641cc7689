//! `corvid expert`: the scripted expert's success rates, and how smooth its torques are (what
//! a DAgger teacher's labels look like).

use super::*;

/// Which expert: the gains' scale and the arm-following tolerance (DAgger's teacher options),
/// and the exploration noise added to its torques.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ExpertVariant {
    pub gain_scale: f32,
    pub follows_arm_rad: f32,
    /// I.i.d. Gaussian noise of this standard deviation on each joint command (action units,
    /// before the env's clip to [−1, 1]); 0 = none. The gripper's command is left alone.
    pub torque_noise: f32,
    /// I.i.d. Gaussian noise of this standard deviation on the gripper's command (the claws
    /// close while it is > 0; the expert's is ±1, the extreme of the paper's tanh-bounded mean),
    /// from the same step as the joints' noise; 0 = none.
    pub claw_noise: f32,
    /// With noise: the expert plays noiselessly until this many steps before its own success
    /// in the same episode, then noisily (the reverse curriculum's start at k = this); an
    /// episode the noiseless expert fails is left out, as the curriculum leaves it out.
    pub noise_before_success: Option<u32>,
    /// The expert's command is taken every this many steps and held between (what a policy
    /// acting at 100 / N Hz, an action repeat of N, could do); 1 = every step.
    pub hold_steps: u32,
    /// The insertion, from near the pre-grasp point, as a function of the state
    /// (`Expert::with_stateless_insert`).
    pub stateless_insert: bool,
}

/// What a policy whose mean is the expert's would achieve with a Gaussian policy's i.i.d.
/// exploration noise, σ = `noise` on the joints, from step `from_step` on: one episode from
/// `seed`, the noise seeded by the episode's seed (the same seed gives the same episode).
fn noisy_expert_episode(
    env: &mut Env,
    seed: u64,
    expert: expert::Expert,
    noise: f32,
    claw_noise: f32,
    from_step: u32,
    hold_steps: u32,
) -> std::result::Result<(expert::EpisodeResult, Vec<[f32; 4]>), corvid_env::EnvError> {
    if noise == 0.0 && claw_noise == 0.0 && hold_steps <= 1 {
        return expert::run_controller(env, seed, expert);
    }
    let mut expert = expert;
    let mut rng = corvid_env::rng::Rng::new(seed ^ 0x6e6f_6973_795f_6578); // "noisy_ex"
    let (_, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset makes an episode").clone(); // reset succeeded
    let (mut reward, mut actions) = (0.0, Vec::new());
    let mut held = [0.0f32; 4];
    loop {
        // The expert runs every step (its plan keeps time); its command is taken every
        // `hold_steps` steps from the start of the noisy part on.
        let mut action = expert.act(&info, &shape);
        if info.step >= from_step {
            if (info.step - from_step) % hold_steps.max(1) == 0 {
                for a in &mut action[..3] {
                    *a += noise * corvid_rl::policy::standard_normal(&mut rng);
                }
                if claw_noise > 0.0 {
                    // Drawn after the joints' so that --torque-noise alone draws as before.
                    action[3] += claw_noise * corvid_rl::policy::standard_normal(&mut rng);
                }
                held = action;
            }
            action = held;
        }
        actions.push(action.map(|v| v.clamp(-1.0, 1.0)));
        let step = env.step(&action)?;
        reward += step.reward;
        info = step.info;
        if step.terminated || step.truncated {
            let result = expert::EpisodeResult {
                success: step.terminated,
                steps: info.step,
                reward,
            };
            return Ok((result, actions));
        }
    }
}

impl ExpertVariant {
    fn expert(&self) -> expert::Expert {
        let e = if self.follows_arm_rad > 0.0 {
            expert::Expert::following_the_arm(self.follows_arm_rad)
        } else {
            expert::Expert::new()
        };
        let e = e.with_gain_scale(self.gain_scale);
        if self.stateless_insert {
            e.with_stateless_insert()
        } else {
            e
        }
    }
}

/// The torques' smoothness over a set of episodes (the three joints; the gripper's command is
/// left out): mean squared step-to-step change, variance about their mean, share saturated.
fn torque_stats(episodes: &[Vec<[f32; 4]>]) -> (f64, f64, f64) {
    let (mut change, mut changes) = (0.0f64, 0usize);
    let mut sum = [0.0f64; 3];
    let mut n = 0usize;
    let mut saturated = 0usize;
    for actions in episodes {
        for w in actions.windows(2) {
            change += (0..3)
                .map(|i| ((w[1][i] - w[0][i]) as f64).powi(2))
                .sum::<f64>();
            changes += 3;
        }
        for a in actions {
            for i in 0..3 {
                sum[i] += a[i] as f64;
                saturated += usize::from(a[i].abs() >= 0.999);
            }
            n += 1;
        }
    }
    let mean = sum.map(|s| s / n.max(1) as f64);
    let var = episodes
        .iter()
        .flatten()
        .map(|a| (0..3).map(|i| (a[i] as f64 - mean[i]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (3 * n).max(1) as f64;
    (
        change / changes.max(1) as f64,
        var,
        saturated as f64 / (3 * n).max(1) as f64,
    )
}

pub(crate) fn cmd_expert(
    episodes: u64,
    start: &corvid_env::start::StartSettings,
    tool: &str,
    seed: u64,
    variant: ExpertVariant,
    as_json: bool,
) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if !(variant.gain_scale.is_finite() && variant.gain_scale > 0.0) {
        bail!(
            "--gain-scale must be a number > 0 (1 = the expert's gains), got {}",
            variant.gain_scale
        );
    }
    if !(variant.follows_arm_rad.is_finite() && variant.follows_arm_rad >= 0.0) {
        bail!(
            "--follows-arm-rad must be a number ≥ 0 (0 = off), got {}",
            variant.follows_arm_rad
        );
    }
    if !(variant.claw_noise.is_finite() && variant.claw_noise >= 0.0) {
        bail!(
            "--claw-noise must be a number ≥ 0 (0 = none), got {}",
            variant.claw_noise
        );
    }
    if !(variant.torque_noise.is_finite() && variant.torque_noise >= 0.0) {
        bail!(
            "--torque-noise must be a number ≥ 0 (0 = none), got {}",
            variant.torque_noise
        );
    }
    if variant.hold_steps == 0 {
        bail!("--hold-steps must be at least 1 (1 = a command every step)");
    }
    let tools = parse_tools(tool)?;
    let mut report = serde_json::Map::new();
    for kind in tools {
        let runs: Vec<Option<(expert::EpisodeResult, Vec<[f32; 4]>)>> = (0..episodes)
            .into_par_iter()
            .map(|k| {
                let mut env = Env::new(ToolChoice::Fixed(kind));
                env.set_start_settings(*start)?;
                let from_step = match variant.noise_before_success {
                    None => 0,
                    Some(before) => {
                        let (clean, _) =
                            expert::run_controller(&mut env, seed + k, variant.expert())?;
                        if !clean.success {
                            return Ok(None);
                        }
                        clean.steps.saturating_sub(before)
                    }
                };
                noisy_expert_episode(
                    &mut env,
                    seed + k,
                    variant.expert(),
                    variant.torque_noise,
                    variant.claw_noise,
                    from_step,
                    variant.hold_steps,
                )
                .map(Some)
            })
            .collect::<Result<_, _>>()?;
        let left_out = runs.iter().filter(|r| r.is_none()).count();
        let (results, actions): (Vec<_>, Vec<_>) = runs.into_iter().flatten().unzip();
        if results.is_empty() {
            bail!(
                "{}: the noiseless expert failed all {episodes} episodes, so none starts before its success",
                kind.name()
            );
        }
        let (change, variance, saturated) = torque_stats(&actions);
        let n = results.len() as f64;
        let successes = results.iter().filter(|r| r.success).count() as f64;
        let steps: Vec<f64> = results.iter().map(|r| r.steps as f64).collect();
        let stats = json!({
            "success_rate": successes / n,
            "mean_steps": steps.iter().sum::<f64>() / n,
            "median_steps": median(steps.clone()),
            "mean_reward": results.iter().map(|r| r.reward as f64).sum::<f64>() / n,
            "torque_step_change_ms": change,
            "torque_variance": variance,
            "torque_saturated_share": saturated,
            "episodes_left_out": left_out,
        });
        if !as_json {
            say!(
                "{:8} success {:5.1} %  mean steps {:6.1}  median steps {:5.1}  mean reward {:7.1}  torques: step change² {:.3}, variance {:.3}, saturated {:.0} %",
                kind.name(),
                100.0 * stats["success_rate"].as_f64().unwrap_or(0.0),
                stats["mean_steps"].as_f64().unwrap_or(0.0),
                stats["median_steps"].as_f64().unwrap_or(0.0),
                stats["mean_reward"].as_f64().unwrap_or(0.0),
                change,
                variance,
                100.0 * saturated,
            );
            if left_out > 0 {
                say!("         ({left_out} episodes the noiseless expert fails are left out)");
            }
        }
        report.insert(kind.name().to_string(), stats);
    }
    if as_json {
        say!(
            "{}",
            json!({
                "episodes_per_tool": episodes,
                "gain_scale": variant.gain_scale,
                "follows_arm_rad": variant.follows_arm_rad,
                "torque_noise": variant.torque_noise,
                "claw_noise": variant.claw_noise,
                "noise_before_success": variant.noise_before_success,
                "hold_steps": variant.hold_steps,
                "stateless_insert": variant.stateless_insert,
                "tools": report,
            })
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noisy_expert_is_the_expert_without_noise_and_holds_its_commands() {
        let run = |noise: f32, from_step: u32, hold: u32| {
            let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
            noisy_expert_episode(
                &mut env,
                4,
                expert::Expert::new(),
                noise,
                0.0,
                from_step,
                hold,
            )
            .unwrap()
        };
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
        let (clean, clean_actions) =
            expert::run_controller(&mut env, 4, expert::Expert::new()).unwrap();
        let (r, a) = run(0.0, 0, 1);
        assert_eq!(
            (r.steps, r.success, &a),
            (clean.steps, clean.success, &clean_actions)
        );
        // Noise from step 50 on: the same first 50 commands, different ones after, and the
        // same episode again from the same seed.
        let (_, noisy) = run(0.3, 50, 1);
        assert_eq!(noisy[..50], clean_actions[..50]);
        assert_ne!(noisy[50..60], clean_actions[50..60]);
        assert_eq!(run(0.3, 50, 1).1, noisy);
        // Held for 3 steps from step 10: the joints' commands change only every third step.
        let (_, held) = run(0.0, 10, 3);
        for (k, pair) in held[10..40].windows(2).enumerate() {
            if (k + 1) % 3 != 0 {
                assert_eq!(pair[0], pair[1], "step {}", 10 + k + 1);
            }
        }
    }

    #[test]
    fn claw_noise_touches_only_the_gripper_and_leaves_the_joints_noise_as_it_was() {
        let run = |noise: f32, claw: f32| {
            let mut env = Env::new(ToolChoice::Fixed(ToolKind::I));
            noisy_expert_episode(&mut env, 2, expert::Expert::new(), noise, claw, 0, 1).unwrap()
        };
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::I));
        let (clean, clean_actions) =
            expert::run_controller(&mut env, 2, expert::Expert::new()).unwrap();
        assert!(clean.success);
        // The gripper's noisy command: the joints' commands agree with the expert's until the
        // episodes part (the first step whose gripper command flips sign), and some flip.
        let (_, claw_only) = run(0.0, 1.0);
        let parted = claw_only
            .iter()
            .zip(&clean_actions)
            .position(|(a, c)| a[3].signum() != c[3].signum())
            .expect("σ = 1 on a ±1 command flips some step's sign");
        assert_eq!(
            claw_only[..parted]
                .iter()
                .map(|a| &a[..3])
                .collect::<Vec<_>>(),
            clean_actions[..parted]
                .iter()
                .map(|a| &a[..3])
                .collect::<Vec<_>>()
        );
        assert_eq!(
            run(0.0, 1.0).1,
            claw_only,
            "the same seed, the same episode"
        );
        // The joints' noise draws first: with the gripper's noise beside it, the joints' first
        // command is the one the joints' noise alone gives.
        let (_, joints) = run(0.3, 0.0);
        let (_, both) = run(0.3, 1.0);
        assert_eq!(joints[0][..3], both[0][..3]);
        assert!(joints[..50].iter().zip(&both).any(|(a, b)| a[3] != b[3]));
    }

    #[test]
    fn torque_stats_measure_change_spread_and_saturation() {
        // Joint 0 flips between ±1 (chatter), joints 1 and 2 hold still.
        let chatter = vec![
            [1.0, 0.5, 0.0, 1.0],
            [-1.0, 0.5, 0.0, 1.0],
            [1.0, 0.5, 0.0, -1.0],
        ];
        let (change, variance, saturated) = torque_stats(&[chatter]);
        assert!((change - 4.0 / 3.0).abs() < 1e-9, "{change}"); // (4 + 0 + 0) / 3 per step
        assert!((variance - (8.0 / 9.0) / 3.0).abs() < 1e-9, "{variance}");
        assert!((saturated - 1.0 / 3.0).abs() < 1e-9, "{saturated}");
        // The gripper's command (±1 here) is not counted, nor changes across episodes.
        let still = vec![[0.2, 0.2, 0.2, 1.0]];
        let (change, variance, _) = torque_stats(&[still.clone(), still]);
        assert_eq!((change, variance), (0.0, 0.0));
    }
}
