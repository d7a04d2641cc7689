//! Python bindings of the ReachDrag environment: a single env and a batch of envs that steps
//! in Rust threads with the GIL released. The Gymnasium classes live in `corvid/__init__.py`;
//! this module only moves arrays and values across.

use numpy::ndarray::{Array1, Array2, Array4};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use corvid_env::env::{Info, Observation, ResetOptions, Step, PIXELS_LEN};
use corvid_env::params::{OBS_HEIGHT, OBS_WIDTH};
use corvid_env::render::Renderer;
use corvid_env::{Env, EnvError, ObsMode, ToolChoice, ToolShape, STATE_DIM, STATE_NAMES};

fn err(e: EnvError) -> PyErr {
    match e {
        EnvError::BadAction(_)
        | EnvError::UnknownTool(_)
        | EnvError::BadToolShape(_)
        | EnvError::BadSetting(_) => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

fn tool_choice(tool: &str, shape_toml: Option<&str>) -> PyResult<ToolChoice> {
    match shape_toml {
        Some(text) => Ok(ToolChoice::Custom(ToolShape::from_toml(text).map_err(err)?)),
        None => ToolChoice::parse(tool).map_err(err),
    }
}

/// Info as a flat dict of plain Python values.
fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", info.step)?;
    d.set_item("tool", info.tool.map(|t| t.name()))?;
    d.set_item(
        "start_half",
        if info.start_half == corvid_env::env::Half::Upper {
            "upper"
        } else {
            "lower"
        },
    )?;
    d.set_item("req1_reach_tool", info.req.reach_tool)?;
    d.set_item("req2_grasp_tool", info.req.grasp_tool)?;
    d.set_item("req3_tool_reach_object", info.req.tool_reach_object)?;
    d.set_item("req4_object_reach_target", info.req.object_reach_target)?;
    d.set_item("r_c1", info.terms.r_c1)?;
    d.set_item("r_c2", info.terms.r_c2)?;
    d.set_item("r_c3", info.terms.r_c3)?;
    d.set_item("reward_stage", info.terms.stage)?;
    let p = &info.points;
    for (k, v) in [
        ("p_G", p.gripper),
        ("p_L", p.left_claw),
        ("p_R", p.right_claw),
        ("p_H", p.handle),
        ("p_E", p.tool_end),
        ("p_O", p.object),
        ("p_T", p.target),
    ] {
        d.set_item(k, (v[0], v[1]))?;
    }
    let c = &info.contacts;
    d.set_item("contact_claws_tool", c.claws_tool())?;
    d.set_item("contact_tool_object", c.tool_object)?;
    d.set_item("contact_arm_object", c.arm_object)?;
    d.set_item("grasping", info.grasping)?;
    d.set_item("success", info.success)?;
    Ok(d)
}

/// An observation as numpy arrays: pixels [55, 48, 3] (None in the state mode, which renders
/// nothing), proprio [8] and the state vector [STATE_DIM].
type ObsArrays<'py> = (
    Option<Bound<'py, PyArray3<u8>>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
);

fn obs_arrays<'py>(py: Python<'py>, obs: Observation) -> PyResult<ObsArrays<'py>> {
    let pixels = if obs.pixels.is_empty() {
        None
    } else {
        Some(
            numpy::ndarray::Array3::from_shape_vec((OBS_HEIGHT, OBS_WIDTH, 3), obs.pixels)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .into_pyarray(py),
        )
    };
    Ok((
        pixels,
        Array1::from(obs.proprio.to_vec()).into_pyarray(py),
        Array1::from(obs.state.to_vec()).into_pyarray(py),
    ))
}

fn obs_mode(name: &str) -> PyResult<ObsMode> {
    ObsMode::parse(name).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// One ReachDrag environment.
#[pyclass(module = "corvid._core")]
struct RustEnv {
    env: Env,
    renderer_scale: u32,
    /// How it was built and what it did since its last reset: enough to rebuild it exactly.
    replay: Replay,
}

/// An env's pickled form: its construction, the generator as it was at the current episode's
/// reset, and the actions since. Unpickling rebuilds the env and replays them (the determinism
/// contract makes that exact), the way checkpoints restore the trainer's envs.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Replay {
    tool: String,
    shape_toml: Option<String>,
    obs_mode: String,
    shaping_scale_m: Option<f32>,
    /// Start-state settings other than v0's.
    #[serde(default)]
    start: Option<corvid_env::start::StartSettings>,
    /// The generator before the current episode's reset (or now, before any reset).
    rng_at_reset: corvid_env::rng::Rng,
    /// The seed and tool of the current episode's reset (`None`: not reset yet).
    reset: Option<(Option<u64>, Option<String>)>,
    actions: Vec<Vec<f32>>,
}

#[pymethods]
impl RustEnv {
    #[new]
    #[pyo3(signature = (tool, shape_toml=None, render_scale=8, obs_mode="pixels"))]
    fn new(
        tool: &str,
        shape_toml: Option<&str>,
        render_scale: u32,
        obs_mode: &str,
    ) -> PyResult<Self> {
        let mode = self::obs_mode(obs_mode)?;
        if !(1..=16).contains(&render_scale) {
            return Err(PyValueError::new_err(format!(
                "render_scale must be 1..=16, got {render_scale}"
            )));
        }
        let mut env = Env::new(tool_choice(tool, shape_toml)?);
        env.set_obs_mode(mode);
        let replay = Replay {
            tool: tool.to_string(),
            shape_toml: shape_toml.map(str::to_string),
            obs_mode: obs_mode.to_string(),
            shaping_scale_m: None,
            start: None,
            rng_at_reset: env.rng().clone(),
            reset: None,
            actions: Vec::new(),
        };
        Ok(RustEnv {
            env,
            renderer_scale: render_scale,
            replay,
        })
    }

    /// Sets k_w of the reward's shaping terms (m); the paper's is the arena width.
    fn set_shaping_scale(&mut self, metres: f32) -> PyResult<()> {
        self.env.set_shaping_scale(metres).map_err(err)?;
        self.replay.shaping_scale_m = Some(metres);
        Ok(())
    }

    /// Sets how the tool lies at the next resets (`corvid_env::start::StartSettings`): the
    /// spread of the tool's angle around the radial direction (rad; π or more = v0's uniform
    /// angle), the handle's distance from the base [min, max] (m), and the distance behind the
    /// handle at which the open gripper starts aligned with it (m; `None` = v0's upright arm),
    /// the claws' length and largest opening and the built-in tools' bar width (m; `None` =
    /// v0's), the arena's scale (m per observation pixel; `None` = v0's 0.025), and how far
    /// the aligned start pose is blended towards the upright one (0–1; `None` = 0).
    #[pyo3(signature = (tool_angle_spread_rad, handle_radius_m, arm_behind_handle_m=None, claw_length_m=None, claw_max_opening_m=None, handle_width_m=None, arena_metres_per_pixel=None, arm_upright_blend=None))]
    // One argument per setting: they are Python keyword arguments, mirrored by `StartSettings`.
    #[allow(clippy::too_many_arguments)]
    fn set_start_settings(
        &mut self,
        tool_angle_spread_rad: f32,
        handle_radius_m: [f32; 2],
        arm_behind_handle_m: Option<f32>,
        claw_length_m: Option<f32>,
        claw_max_opening_m: Option<f32>,
        handle_width_m: Option<f32>,
        arena_metres_per_pixel: Option<f32>,
        arm_upright_blend: Option<f32>,
    ) -> PyResult<()> {
        let start = corvid_env::start::StartSettings {
            tool_angle_spread_rad,
            handle_radius_m,
            arm_behind_handle_m,
            claw_length_m,
            claw_max_opening_m,
            handle_width_m,
            arena_metres_per_pixel,
            arm_upright_blend,
        };
        self.env.set_start_settings(start).map_err(err)?;
        self.replay.start = (!start.is_v0()).then_some(start);
        Ok(())
    }

    /// Arguments that rebuild the env before `__setstate__` (pickle's protocol).
    fn __getnewargs__(&self) -> (String, Option<String>, u32, String) {
        (
            self.replay.tool.clone(),
            self.replay.shape_toml.clone(),
            self.renderer_scale,
            self.replay.obs_mode.clone(),
        )
    }

    /// The pickled state: the construction, the generator at the last reset and the actions
    /// since, as JSON.
    fn __getstate__(&self) -> PyResult<String> {
        serde_json::to_string(&self.replay).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Rebuilds the env from `__getstate__`'s state: the same settings, the episode reset from
    /// the same generator and its actions replayed, so the next steps equal the original's.
    fn __setstate__(&mut self, state: &str) -> PyResult<()> {
        let replay: Replay = serde_json::from_str(state)
            .map_err(|e| PyValueError::new_err(format!("bad pickled RustEnv state: {e}")))?;
        let mut env = Env::new(tool_choice(&replay.tool, replay.shape_toml.as_deref())?);
        env.set_obs_mode(obs_mode(&replay.obs_mode)?);
        if let Some(m) = replay.shaping_scale_m {
            env.set_shaping_scale(m).map_err(err)?;
        }
        if let Some(start) = replay.start {
            env.set_start_settings(start).map_err(err)?;
        }
        env.set_rng(replay.rng_at_reset.clone());
        if let Some((seed, tool)) = &replay.reset {
            let options = tool
                .as_deref()
                .map(|t| tool_choice(t, None))
                .transpose()?
                .map(|t| ResetOptions { tool: Some(t) });
            env.reset(*seed, options).map_err(err)?;
            for a in &replay.actions {
                env.step(a).map_err(err)?;
            }
        }
        self.env = env;
        self.replay = replay;
        Ok(())
    }

    /// Resets; returns (pixels or None, proprio, state, info).
    #[pyo3(signature = (seed=None, tool=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        tool: Option<&str>,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let options = match tool {
            Some(t) => Some(ResetOptions {
                tool: Some(tool_choice(t, None)?),
            }),
            None => None,
        };
        let rng_before = self.env.rng().clone();
        let (obs, info) = self.env.reset(seed, options).map_err(err)?;
        self.replay.rng_at_reset = rng_before;
        // A reset's tool option sticks for later episodes (see `Env::reset`): keep it as the
        // env's tool, so a replay without the option builds the same choice.
        if let Some(t) = tool {
            self.replay.tool = t.to_string();
            self.replay.shape_toml = None;
        }
        self.replay.reset = Some((seed, tool.map(str::to_string)));
        self.replay.actions.clear();
        let (pix, pro, st) = obs_arrays(py, obs)?;
        (pix, pro, st, info_dict(py, &info)?).into_pyobject(py)
    }

    /// Steps with a 4-float action; returns (pixels or None, proprio, state, reward, terminated,
    /// truncated, info).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f32>,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let Step {
            obs,
            reward,
            terminated,
            truncated,
            info,
        } = self.env.step(&action).map_err(err)?;
        self.replay.actions.push(action);
        let (pix, pro, st) = obs_arrays(py, obs)?;
        (
            pix,
            pro,
            st,
            reward,
            terminated,
            truncated,
            info_dict(py, &info)?,
        )
            .into_pyobject(py)
    }

    /// A high-resolution RGB frame of the current state, shape [55·s, 48·s, 3].
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let frame = self
            .env
            .render(self.renderer_scale)
            .ok_or_else(|| PyRuntimeError::new_err("render called before reset"))?;
        let s = self.renderer_scale as usize;
        let arr = numpy::ndarray::Array3::from_shape_vec((OBS_HEIGHT * s, OBS_WIDTH * s, 3), frame)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }
}

/// A batch of ReachDrag environments stepped on all cores, with Gymnasium's next-step autoreset:
/// the step after an episode ends resets that env (reward 0, not terminated, not truncated).
#[pyclass(module = "corvid._core")]
struct RustVecEnv {
    envs: Vec<Env>,
    needs_reset: Vec<bool>,
}

struct Outcome {
    obs: Observation,
    reward: f32,
    terminated: bool,
    truncated: bool,
    info: Info,
}

#[pymethods]
impl RustVecEnv {
    #[new]
    #[pyo3(signature = (tools, obs_mode="pixels"))]
    fn new(tools: Vec<String>, obs_mode: &str) -> PyResult<Self> {
        if tools.is_empty() {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let mode = self::obs_mode(obs_mode)?;
        let envs = tools
            .iter()
            .map(|t| {
                tool_choice(t, None).map(|c| {
                    let mut e = Env::new(c);
                    e.set_obs_mode(mode);
                    e
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let n = envs.len();
        Ok(RustVecEnv {
            envs,
            needs_reset: vec![false; n],
        })
    }

    /// Resets every env; `seeds[i]` (or None) seeds env i. Returns (pixels or None, proprio,
    /// states, infos).
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        if seeds.len() != self.envs.len() {
            return Err(PyValueError::new_err(format!(
                "expected {} seeds, got {}",
                self.envs.len(),
                seeds.len()
            )));
        }
        let envs = &mut self.envs;
        let results: Vec<Result<(Observation, Info), EnvError>> = py.detach(|| {
            envs.par_iter_mut()
                .zip(seeds.par_iter())
                .map(|(e, s)| e.reset(*s, None))
                .collect()
        });
        self.needs_reset.iter_mut().for_each(|r| *r = false);
        let mut outs = Vec::with_capacity(results.len());
        for r in results {
            let (obs, info) = r.map_err(err)?;
            outs.push(Outcome {
                obs,
                reward: 0.0,
                terminated: false,
                truncated: false,
                info,
            });
        }
        let (pix, pro, st, _, _, _, infos) = batch(py, outs)?;
        (pix, pro, st, infos).into_pyobject(py)
    }

    /// Steps env i with `actions[i]` (shape [num_envs, 4], float32), or resets it if its episode
    /// ended on the previous step. Returns (pixels or None, proprio, states, rewards, terminated,
    /// truncated, infos).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let a = actions.as_array();
        if a.shape() != [self.envs.len(), 4] {
            return Err(PyValueError::new_err(format!(
                "actions must have shape ({}, 4), got {:?}",
                self.envs.len(),
                a.shape()
            )));
        }
        let actions: Vec<[f32; 4]> = a.outer_iter().map(|r| [r[0], r[1], r[2], r[3]]).collect();
        let envs = &mut self.envs;
        let resets = &self.needs_reset;
        let results: Vec<Result<Outcome, EnvError>> = py.detach(|| {
            envs.par_iter_mut()
                .zip(actions.par_iter())
                .zip(resets.par_iter())
                .map(|((env, act), reset)| {
                    if *reset {
                        let (obs, info) = env.reset(None, None)?;
                        Ok(Outcome {
                            obs,
                            reward: 0.0,
                            terminated: false,
                            truncated: false,
                            info,
                        })
                    } else {
                        let s = env.step(act)?;
                        Ok(Outcome {
                            obs: s.obs,
                            reward: s.reward,
                            terminated: s.terminated,
                            truncated: s.truncated,
                            info: s.info,
                        })
                    }
                })
                .collect()
        });
        let mut outs = Vec::with_capacity(results.len());
        for (i, r) in results.into_iter().enumerate() {
            let o = r.map_err(err)?;
            self.needs_reset[i] = o.terminated || o.truncated;
            outs.push(o);
        }
        batch(py, outs)?.into_pyobject(py)
    }

    /// Number of environments.
    fn __len__(&self) -> usize {
        self.envs.len()
    }
}

/// Reads one of the task's points from an info.
type PointOf = fn(&Info) -> [f32; 2];

/// Infos of a batch in Gymnasium's vector form: each key maps to an array over the envs, with a
/// `_key` mask (all true: every env reports every key). Points are [num_envs, 2] arrays.
fn vector_infos<'py>(py: Python<'py>, infos: &[Info]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = infos.len();
    let mask = || Array1::from_elem(n, true).into_pyarray(py);
    let put = |k: &str, v: Bound<'py, PyAny>| -> PyResult<()> {
        d.set_item(k, v)?;
        d.set_item(format!("_{k}"), mask())
    };
    let bools = |f: &dyn Fn(&Info) -> bool| {
        infos
            .iter()
            .map(f)
            .collect::<Array1<bool>>()
            .into_pyarray(py)
            .into_any()
    };
    let floats = |f: &dyn Fn(&Info) -> f32| {
        infos
            .iter()
            .map(f)
            .collect::<Array1<f32>>()
            .into_pyarray(py)
            .into_any()
    };
    put(
        "step",
        infos
            .iter()
            .map(|i| i.step as i64)
            .collect::<Array1<i64>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    put(
        "tool",
        pyo3::types::PyList::new(py, infos.iter().map(|i| i.tool.map(|t| t.name())))?.into_any(),
    )?;
    put(
        "start_half",
        pyo3::types::PyList::new(
            py,
            infos.iter().map(|i| {
                if i.start_half == corvid_env::env::Half::Upper {
                    "upper"
                } else {
                    "lower"
                }
            }),
        )?
        .into_any(),
    )?;
    put("req1_reach_tool", bools(&|i| i.req.reach_tool))?;
    put("req2_grasp_tool", bools(&|i| i.req.grasp_tool))?;
    put(
        "req3_tool_reach_object",
        bools(&|i| i.req.tool_reach_object),
    )?;
    put(
        "req4_object_reach_target",
        bools(&|i| i.req.object_reach_target),
    )?;
    put("r_c1", floats(&|i| i.terms.r_c1))?;
    put("r_c2", floats(&|i| i.terms.r_c2))?;
    put("r_c3", floats(&|i| i.terms.r_c3))?;
    put(
        "reward_stage",
        infos
            .iter()
            .map(|i| i.terms.stage)
            .collect::<Array1<u8>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    let points: [(&str, PointOf); 7] = [
        ("p_G", |i| i.points.gripper),
        ("p_L", |i| i.points.left_claw),
        ("p_R", |i| i.points.right_claw),
        ("p_H", |i| i.points.handle),
        ("p_E", |i| i.points.tool_end),
        ("p_O", |i| i.points.object),
        ("p_T", |i| i.points.target),
    ];
    for (k, f) in points {
        let flat: Vec<f32> = infos.iter().flat_map(f).collect();
        let arr = Array2::from_shape_vec((n, 2), flat)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        put(k, arr.into_pyarray(py).into_any())?;
    }
    put("contact_claws_tool", bools(&|i| i.contacts.claws_tool()))?;
    put("contact_tool_object", bools(&|i| i.contacts.tool_object))?;
    put("contact_arm_object", bools(&|i| i.contacts.arm_object))?;
    put("grasping", bools(&|i| i.grasping))?;
    put("success", bools(&|i| i.success))?;
    Ok(d)
}

type Batch<'py> = (
    Option<Bound<'py, numpy::PyArray4<u8>>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

fn batch(py: Python<'_>, outs: Vec<Outcome>) -> PyResult<Batch<'_>> {
    let n = outs.len();
    let mut pixels = Vec::with_capacity(n * PIXELS_LEN);
    let mut proprio = Vec::with_capacity(n * 8);
    let mut states = Vec::with_capacity(n * STATE_DIM);
    for o in &outs {
        pixels.extend_from_slice(&o.obs.pixels);
        proprio.extend_from_slice(&o.obs.proprio);
        states.extend_from_slice(&o.obs.state);
    }
    let infos = vector_infos(py, &outs.iter().map(|o| o.info).collect::<Vec<_>>())?;
    let shape_err = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
    let pixels = if pixels.is_empty() {
        None
    } else {
        Some(
            Array4::from_shape_vec((n, OBS_HEIGHT, OBS_WIDTH, 3), pixels)
                .map_err(shape_err)?
                .into_pyarray(py),
        )
    };
    let proprio = Array2::from_shape_vec((n, 8), proprio).map_err(shape_err)?;
    let states = Array2::from_shape_vec((n, STATE_DIM), states).map_err(shape_err)?;
    let rewards: Array1<f32> = outs.iter().map(|o| o.reward).collect();
    let term: Array1<bool> = outs.iter().map(|o| o.terminated).collect();
    let trunc: Array1<bool> = outs.iter().map(|o| o.truncated).collect();
    Ok((
        pixels,
        proprio.into_pyarray(py),
        states.into_pyarray(py),
        rewards.into_pyarray(py),
        term.into_pyarray(py),
        trunc.into_pyarray(py),
        infos,
    ))
}

/// One training run through the run-folder library (`corvid_rl::run`), the same code as
/// `corvid train`. `config` is a TOML file's path or its text (the Python side turns a dict into
/// TOML). The GIL is released while each update runs; `on_update(row)` gets every update's
/// metrics row as a dict of the `metrics.csv` columns. Returns the number of updates done.
#[pyfunction]
#[pyo3(signature = (config, run_dir, updates=None, resume=false, on_update=None, checkpoint_every=100, config_is_text=false))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    config: &str,
    run_dir: &str,
    updates: Option<u64>,
    resume: bool,
    on_update: Option<Bound<'_, PyAny>>,
    checkpoint_every: u64,
    config_is_text: bool,
) -> PyResult<u64> {
    use corvid_rl::checkpoint::CheckpointError;
    use corvid_rl::run::{load_config, metric_values, parse_config, Overrides, Run, RunError};
    let run_err = |e: RunError| match e {
        RunError::Config { .. }
        | RunError::Folder(_)
        | RunError::Checkpoint(CheckpointError::Corrupt { .. }) => {
            PyValueError::new_err(e.to_string())
        }
        RunError::Checkpoint(CheckpointError::Missing(_) | CheckpointError::NotACheckpoint(_)) => {
            pyo3::exceptions::PyFileNotFoundError::new_err(e.to_string())
        }
        RunError::Io { .. } | RunError::Checkpoint(CheckpointError::Io { .. }) => {
            pyo3::exceptions::PyOSError::new_err(e.to_string())
        }
        RunError::Env(_) => PyRuntimeError::new_err(e.to_string()),
    };
    let dir = std::path::Path::new(run_dir);
    let overrides = Overrides {
        updates,
        ..Overrides::default()
    };
    let mut run = if resume {
        py.detach(|| Run::resume(dir, overrides, checkpoint_every))
            .map_err(run_err)?
    } else {
        let cfg = if config_is_text {
            parse_config(config, "<config>")
        } else {
            load_config(std::path::Path::new(config))
        }
        .map_err(run_err)?;
        py.detach(|| Run::create(dir, cfg, overrides, checkpoint_every))
            .map_err(run_err)?
    };
    while !run.is_done() {
        let m = py.detach(|| run.step()).map_err(run_err)?;
        if let Some(cb) = &on_update {
            let row = PyDict::new(py);
            for (k, v) in corvid_rl::run::METRIC_COLUMNS.iter().zip(metric_values(&m)) {
                row.set_item(*k, v)?;
            }
            cb.call1((row,))?;
        }
    }
    run.flush().map_err(run_err)?;
    Ok(run.updates_done())
}

/// Width and height of a render at `scale`.
#[pyfunction]
fn render_size(scale: u32) -> (u32, u32) {
    let r = Renderer::new(scale);
    (r.width(), r.height())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RustEnv>()?;
    m.add_class::<RustVecEnv>()?;
    m.add_function(wrap_pyfunction!(render_size, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add("ENV_ID", corvid_env::env::ENV_ID)?;
    m.add("PROPRIO_LOW", corvid_env::env::PROPRIO_LOW.to_vec())?;
    m.add("PROPRIO_HIGH", corvid_env::env::PROPRIO_HIGH.to_vec())?;
    m.add("STATE_NAMES", STATE_NAMES.to_vec())?;
    m.add(
        "V0_HANDLE_RADIUS_M",
        corvid_env::start::StartSettings::V0
            .handle_radius_m
            .to_vec(),
    )?;
    m.add("STATE_LOW", corvid_env::state_obs::STATE_LOW.to_vec())?;
    m.add("STATE_HIGH", corvid_env::state_obs::STATE_HIGH.to_vec())?;
    Ok(())
}
