//! The auxiliary head's targets (`TrainConfig::aux_state_coef`): privileged state the trunk is
//! asked to encode, as a training aid. The policy never reads them.
//!
//! Two sets. [`AuxTargetSet::Scene`] is where things lie in the arena (the tool's pose, its
//! handle, the object). [`AuxTargetSet::SceneAndPinch`] adds the quantities the scripted
//! expert's correction depends on near the grasp: the pinch point, the handle *relative to* the
//! pinch (in dm, since the whole grasp happens within a few cm) and the tool's angle relative to
//! the gripper's heading. A student that encodes only absolute positions has to subtract two
//! of them to the centimetre to act on the gap; the relative set asks for the gap itself.

use corvid_env::{STATE_DIM, STATE_NAMES};
use serde::{Deserialize, Serialize};

/// The scene entries, by name in [`corvid_env::STATE_NAMES`]. All are of order 1 in their
/// units (m in a 1.15 m arena, cos/sin), so they are used unscaled.
pub const AUX_STATE_ENTRIES: [&str; 8] = [
    "tool_x_m",
    "tool_y_m",
    "tool_cos",
    "tool_sin",
    "handle_x_m",
    "handle_y_m",
    "object_x_m",
    "object_y_m",
];

/// The targets [`AuxTargetSet::SceneAndPinch`] adds after the scene's, in this order.
pub const AUX_PINCH_ENTRIES: [&str; 6] = [
    "pinch_x_m",
    "pinch_y_m",
    "handle_minus_pinch_x_dm",
    "handle_minus_pinch_y_dm",
    "cos_tool_minus_heading",
    "sin_tool_minus_heading",
];

/// The indices of the handle-minus-pinch targets (x, y) in [`AuxTargetSet::SceneAndPinch`]'s
/// outputs.
pub const GAP_TARGETS: [usize; 2] = [AUX_STATE_ENTRIES.len() + 2, AUX_STATE_ENTRIES.len() + 3];

/// The handle-to-pinch offset is given in dm (×10 on metres), so that a 2 cm gap is a target of
/// 0.2, the order of the scene's.
const RELATIVE_SCALE: f32 = 10.0;

/// Which targets the auxiliary head predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AuxTargetSet {
    /// [`AUX_STATE_ENTRIES`] (8).
    #[default]
    Scene,
    /// [`AUX_STATE_ENTRIES`] then [`AUX_PINCH_ENTRIES`] (14).
    SceneAndPinch,
}

impl AuxTargetSet {
    /// The names of its targets, in the head's output order.
    pub fn names(self) -> Vec<&'static str> {
        let mut names = AUX_STATE_ENTRIES.to_vec();
        if self == AuxTargetSet::SceneAndPinch {
            names.extend(AUX_PINCH_ENTRIES);
        }
        names
    }

    /// How many outputs the head has.
    pub fn outputs(self) -> usize {
        self.names().len()
    }
}

/// The indices of the pinch set's inputs in the state vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PinchIndices {
    pinch: [usize; 2],
    handle: [usize; 2],
    joints: [usize; 3],
    tool_cos_sin: [usize; 2],
}

/// A target set with its state indices looked up once: maps a state vector to the head's
/// targets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuxTargets {
    scene: Vec<usize>,
    pinch: Option<PinchIndices>,
}

fn index(name: &str) -> usize {
    STATE_NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("{name} is not in STATE_NAMES")) // constant names, tested
}

impl AuxTargets {
    /// The map for `set`.
    pub fn new(set: AuxTargetSet) -> AuxTargets {
        let pinch = (set == AuxTargetSet::SceneAndPinch).then(|| PinchIndices {
            pinch: [index("pinch_x_m"), index("pinch_y_m")],
            handle: [index("handle_x_m"), index("handle_y_m")],
            joints: [index("j1_rad"), index("j2_rad"), index("j3_rad")],
            tool_cos_sin: [index("tool_cos"), index("tool_sin")],
        });
        AuxTargets {
            scene: AUX_STATE_ENTRIES.iter().map(|n| index(n)).collect(),
            pinch,
        }
    }

    /// How many targets one state gives.
    pub fn len(&self) -> usize {
        self.scene.len() + if self.pinch.is_some() { 6 } else { 0 }
    }

    /// Always false: every set has targets.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Appends the targets of one state vector to `out`.
    pub fn push(&self, state: &[f32; STATE_DIM], out: &mut Vec<f32>) {
        out.extend(self.scene.iter().map(|&i| state[i]));
        if let Some(p) = &self.pinch {
            let (px, py) = (state[p.pinch[0]], state[p.pinch[1]]);
            out.push(px);
            out.push(py);
            out.push(RELATIVE_SCALE * (state[p.handle[0]] - px));
            out.push(RELATIVE_SCALE * (state[p.handle[1]] - py));
            // The gripper's heading is the sum of the joint angles (up to a constant, which a
            // linear head absorbs as a fixed rotation of cos/sin).
            let heading: f32 = p.joints.iter().map(|&i| state[i]).sum();
            let (hs, hc) = heading.sin_cos();
            let (tc, ts) = (state[p.tool_cos_sin[0]], state[p.tool_cos_sin[1]]);
            out.push(tc * hc + ts * hs); // cos(tool − heading)
            out.push(ts * hc - tc * hs); // sin(tool − heading)
        }
    }

    /// The targets of one state vector.
    pub fn targets(&self, state: &[f32; STATE_DIM]) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len());
        self.push(state, &mut out);
        out
    }
}

/// Writes a head's predictions `aux` (of the targets of `set`) into the scene entries of
/// `state`, as a perception would report the scene: the tool's pose (its cos/sin rescaled to
/// a unit vector) and the object from the scene targets; the handle from the scene target,
/// or with [`AuxTargetSet::SceneAndPinch`] from the predicted handle-minus-pinch offset added
/// to the state's own pinch (the arm's pinch follows from its joints, and the offset is what
/// the head sees best near the grasp). The arm's entries and every speed stay as they are. A
/// diagnostic's inverse of [`AuxTargets::targets`] (`corvid eval --perceived-by`).
pub fn apply_predicted_scene(set: AuxTargetSet, aux: &[f32], state: &mut [f32; STATE_DIM]) {
    assert_eq!(aux.len(), set.outputs(), "one prediction per target"); // callers' contract
    for (name, v) in AUX_STATE_ENTRIES.iter().zip(aux) {
        state[index(name)] = *v;
    }
    let (c, s) = (index("tool_cos"), index("tool_sin"));
    let r = state[c].hypot(state[s]);
    if r > 1e-6 {
        state[c] /= r;
        state[s] /= r;
    } else {
        (state[c], state[s]) = (1.0, 0.0);
    }
    if set == AuxTargetSet::SceneAndPinch {
        let [x, y] = GAP_TARGETS;
        state[index("handle_x_m")] = state[index("pinch_x_m")] + aux[x] / RELATIVE_SCALE;
        state[index("handle_y_m")] = state[index("pinch_y_m")] + aux[y] / RELATIVE_SCALE;
    }
}

/// Which parts of the scene a perception reports ([`apply_predicted_parts`]); the others stay
/// true. A diagnostic's split: which of a perceiver's errors cost a teacher its success.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScenePart {
    /// The tool's centre and angle (`tool_x_m`, `tool_y_m`, `tool_cos`, `tool_sin`).
    pub tool: bool,
    /// The handle (`handle_x_m`, `handle_y_m`).
    pub handle: bool,
    /// The object (`object_x_m`, `object_y_m`).
    pub object: bool,
}

impl ScenePart {
    /// Every part perceived: [`apply_predicted_scene`].
    pub const ALL: ScenePart = ScenePart {
        tool: true,
        handle: true,
        object: true,
    };

    /// Parses a comma-separated list of `tool`, `handle`, `object` (at least one).
    pub fn parse(list: &str) -> Result<ScenePart, String> {
        let mut parts = ScenePart {
            tool: false,
            handle: false,
            object: false,
        };
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            match name {
                "tool" => parts.tool = true,
                "handle" => parts.handle = true,
                "object" => parts.object = true,
                other => {
                    return Err(format!(
                        "unknown scene part {other:?}: the parts are tool, handle and object"
                    ))
                }
            }
        }
        if parts
            == (ScenePart {
                tool: false,
                handle: false,
                object: false,
            })
        {
            return Err("name at least one scene part (tool, handle, object)".into());
        }
        Ok(parts)
    }

    fn entries(self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.tool {
            names.extend(["tool_x_m", "tool_y_m", "tool_cos", "tool_sin"]);
        }
        if self.handle {
            names.extend(["handle_x_m", "handle_y_m"]);
        }
        if self.object {
            names.extend(["object_x_m", "object_y_m"]);
        }
        names
    }
}

/// Where a perceived handle comes from ([`apply_predicted_parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandleFrom {
    /// The arm's pinch plus the predicted handle-minus-pinch offset (with
    /// [`AuxTargetSet::SceneAndPinch`]; the handle's own target with `Scene`):
    /// [`apply_predicted_scene`]'s.
    #[default]
    Gap,
    /// The handle's own (absolute) target.
    Absolute,
    /// The predicted tool pose carrying the handle's true offset in the tool's frame (a
    /// constant of the tool's shape): the handle where the perceived tool puts it, so that the
    /// perceived tool and handle agree (when the tool is perceived too; see
    /// [`HandleFrom::check`]).
    ToolPose,
}

impl HandleFrom {
    /// Whether this source means anything with `parts` perceived: another source than the
    /// gap sets the perceived handle, so it needs the handle among them. (`ToolPose` without
    /// the tool is allowed: the handle is where the perceived tool would put it, the tool's own
    /// entries true — the handle's error as the tool's pose gives it, alone.)
    pub fn check(self, parts: ScenePart) -> Result<(), String> {
        match self {
            HandleFrom::Gap => Ok(()),
            _ if !parts.handle => Err(format!(
                "{self:?} sets the perceived handle, but the handle is not among the perceived parts"
            )),
            _ => Ok(()),
        }
    }

    /// Parses `gap`, `absolute` or `tool_pose`.
    pub fn parse(name: &str) -> Result<HandleFrom, String> {
        match name.trim() {
            "gap" => Ok(HandleFrom::Gap),
            "absolute" => Ok(HandleFrom::Absolute),
            "tool_pose" | "tool-pose" => Ok(HandleFrom::ToolPose),
            other => Err(format!(
                "unknown handle source {other:?}: gap, absolute or tool_pose"
            )),
        }
    }
}

/// [`apply_predicted_scene`] for the `parts` named only, the handle from `handle`: the entries
/// of the other parts keep the values `state` had.
pub fn apply_predicted_parts(
    set: AuxTargetSet,
    aux: &[f32],
    parts: ScenePart,
    handle: HandleFrom,
    state: &mut [f32; STATE_DIM],
) {
    let truth = *state;
    apply_predicted_scene(set, aux, state);
    let (hx, hy) = (index("handle_x_m"), index("handle_y_m"));
    match handle {
        HandleFrom::Gap => {}
        HandleFrom::Absolute => {
            // The scene targets are AUX_STATE_ENTRIES' order: the handle's are 4 and 5.
            (state[hx], state[hy]) = (aux[4], aux[5]);
        }
        HandleFrom::ToolPose => {
            let (tx, ty, c, s) = (
                index("tool_x_m"),
                index("tool_y_m"),
                index("tool_cos"),
                index("tool_sin"),
            );
            // The handle's offset in the true tool's frame, turned and carried by the
            // perceived tool (whose cos/sin apply_predicted_scene made a unit vector).
            let (dx, dy) = (truth[hx] - truth[tx], truth[hy] - truth[ty]);
            let (u, v) = (
                truth[c] * dx + truth[s] * dy,
                -truth[s] * dx + truth[c] * dy,
            );
            state[hx] = state[tx] + state[c] * u - state[s] * v;
            state[hy] = state[ty] + state[s] * u + state[c] * v;
        }
    }
    let perceived = parts.entries();
    for name in AUX_STATE_ENTRIES {
        if !perceived.contains(&name) {
            state[index(name)] = truth[index(name)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predicted_targets_written_back_give_the_scene_they_came_from() {
        let mut truth = [0.0; STATE_DIM];
        for (i, v) in truth.iter_mut().enumerate() {
            *v = 0.01 * i as f32 + 0.05;
        }
        let (c, s) = (index("tool_cos"), index("tool_sin"));
        (truth[c], truth[s]) = (0.6, 0.8);
        for set in [AuxTargetSet::Scene, AuxTargetSet::SceneAndPinch] {
            let aux = AuxTargets::new(set).targets(&truth);
            let mut seen = truth;
            for name in AUX_STATE_ENTRIES {
                seen[index(name)] = -7.0; // what the perception must replace
            }
            apply_predicted_scene(set, &aux, &mut seen);
            for (a, b) in seen.iter().zip(&truth) {
                assert!((a - b).abs() < 1e-6, "{set:?}: {a} vs {b}");
            }
        }
        // A prediction off the unit circle is rescaled onto it.
        let mut aux = AuxTargets::new(AuxTargetSet::Scene).targets(&truth);
        (aux[2], aux[3]) = (1.2, 1.6);
        let mut seen = truth;
        apply_predicted_scene(AuxTargetSet::Scene, &aux, &mut seen);
        assert!((seen[c] - 0.6).abs() < 1e-6 && (seen[s] - 0.8).abs() < 1e-6);
    }

    #[test]
    fn only_the_named_parts_take_the_perceived_values() {
        let mut truth = [0.0; STATE_DIM];
        for (i, v) in truth.iter_mut().enumerate() {
            *v = 0.01 * i as f32 + 0.05;
        }
        let (c, s) = (index("tool_cos"), index("tool_sin"));
        (truth[c], truth[s]) = (0.6, 0.8);
        let set = AuxTargetSet::SceneAndPinch;
        // A perception that is wrong everywhere: every target off by 0.1.
        let aux: Vec<f32> = AuxTargets::new(set)
            .targets(&truth)
            .iter()
            .map(|v| v + 0.1)
            .collect();
        let mut all = truth;
        apply_predicted_scene(set, &aux, &mut all);
        for parts in [
            "tool",
            "handle",
            "object",
            "tool,object",
            "handle, tool,object",
        ] {
            let p = ScenePart::parse(parts).unwrap();
            let mut seen = truth;
            apply_predicted_parts(set, &aux, p, HandleFrom::Gap, &mut seen);
            for name in AUX_STATE_ENTRIES {
                let i = index(name);
                let part_on = p.entries().contains(&name);
                let want = if part_on { all[i] } else { truth[i] };
                assert_eq!(seen[i], want, "{parts}: {name}");
                if part_on {
                    assert!(
                        (seen[i] - truth[i]).abs() > 1e-3,
                        "{parts}: {name} perceived"
                    );
                }
            }
            // The arm and the speeds are never touched.
            for (i, (a, b)) in seen.iter().zip(&truth).enumerate() {
                if !AUX_STATE_ENTRIES.iter().any(|n| index(n) == i) {
                    assert_eq!(a, b);
                }
            }
        }
        assert_eq!(
            ScenePart::parse("tool,handle,object").unwrap(),
            ScenePart::ALL
        );
        // The handle's other sources: its own target, and where the perceived tool puts it.
        let mut absolute = truth;
        apply_predicted_parts(
            set,
            &aux,
            ScenePart::ALL,
            HandleFrom::Absolute,
            &mut absolute,
        );
        let (hx, hy) = (index("handle_x_m"), index("handle_y_m"));
        assert!((absolute[hx] - (truth[hx] + 0.1)).abs() < 1e-6);
        assert!((absolute[hy] - (truth[hy] + 0.1)).abs() < 1e-6);
        // A perceived tool moved by (0.1, 0.1) and turned by a quarter turn carries the
        // handle with it.
        let mut turned = AuxTargets::new(set).targets(&truth);
        turned[0] += 0.1;
        turned[1] += 0.1;
        (turned[2], turned[3]) = (-0.8, 0.6); // (0.6, 0.8) turned by +90°
        let mut posed = truth;
        apply_predicted_parts(
            set,
            &turned,
            ScenePart::ALL,
            HandleFrom::ToolPose,
            &mut posed,
        );
        let (tx, ty) = (index("tool_x_m"), index("tool_y_m"));
        let (dx, dy) = (truth[hx] - truth[tx], truth[hy] - truth[ty]);
        assert!(
            (posed[hx] - (truth[tx] + 0.1 - dy)).abs() < 1e-5,
            "x: {}",
            posed[hx]
        );
        assert!(
            (posed[hy] - (truth[ty] + 0.1 + dx)).abs() < 1e-5,
            "y: {}",
            posed[hy]
        );
        assert_eq!(
            HandleFrom::parse("tool_pose").unwrap(),
            HandleFrom::ToolPose
        );
        assert!(HandleFrom::parse("pinch").is_err());
        let handle_only = ScenePart::parse("handle").unwrap();
        let tool_only = ScenePart::parse("tool").unwrap();
        assert!(HandleFrom::Absolute.check(handle_only).is_ok());
        assert!(HandleFrom::Absolute.check(tool_only).is_err());
        assert!(HandleFrom::ToolPose.check(handle_only).is_ok());
        assert!(HandleFrom::ToolPose.check(ScenePart::ALL).is_ok());
        assert!(HandleFrom::Gap.check(tool_only).is_ok());
        assert!(ScenePart::parse("gripper").unwrap_err().contains("gripper"));
        assert!(ScenePart::parse(" , ").is_err());
    }

    fn numbered_state() -> [f32; STATE_DIM] {
        let mut state = [0.0; STATE_DIM];
        for (i, v) in state.iter_mut().enumerate() {
            *v = i as f32;
        }
        state
    }

    #[test]
    fn the_scene_targets_are_named_entries_of_the_state() {
        let t = AuxTargets::new(AuxTargetSet::Scene).targets(&numbered_state());
        assert_eq!(t.len(), AuxTargetSet::Scene.outputs());
        for (name, v) in AUX_STATE_ENTRIES.iter().zip(&t) {
            assert_eq!(STATE_NAMES[*v as usize], *name);
        }
    }

    #[test]
    fn the_pinch_targets_are_the_gap_and_the_relative_angle() {
        let mut state = [0.0; STATE_DIM];
        let set = |s: &mut [f32; STATE_DIM], name: &str, v: f32| s[index(name)] = v;
        set(&mut state, "pinch_x_m", 0.30);
        set(&mut state, "pinch_y_m", 0.50);
        set(&mut state, "handle_x_m", 0.32);
        set(&mut state, "handle_y_m", 0.47);
        // Joints summing to 0.5 rad, the tool turned to 1.2 rad: 0.7 rad between them.
        set(&mut state, "j1_rad", 0.2);
        set(&mut state, "j2_rad", -0.1);
        set(&mut state, "j3_rad", 0.4);
        set(&mut state, "tool_cos", 1.2f32.cos());
        set(&mut state, "tool_sin", 1.2f32.sin());
        let m = AuxTargets::new(AuxTargetSet::SceneAndPinch);
        let t = m.targets(&state);
        assert_eq!(t.len(), 14);
        assert_eq!(t.len(), m.len());
        assert_eq!(AuxTargetSet::SceneAndPinch.names().len(), 14);
        let rel = &t[8..];
        let want = [0.30, 0.50, 0.2, -0.3, 0.7f32.cos(), 0.7f32.sin()];
        for (name, (got, want)) in AUX_PINCH_ENTRIES.iter().zip(rel.iter().zip(want)) {
            assert!((got - want).abs() < 1e-5, "{name}: {got} against {want}");
        }
        // The scene part is the scene set's.
        assert_eq!(
            &t[..8],
            &AuxTargets::new(AuxTargetSet::Scene).targets(&state)[..]
        );
    }
}
