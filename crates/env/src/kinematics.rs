//! Planar kinematics of the arm, from the link lengths in [`crate::params`]: forward kinematics
//! of the pinch point and inverse kinematics of a gripper pose. Used by the scripted expert and
//! the initial-state sampler; the physics never reads it.

use crate::params::*;

/// Pinch point p_G (m) and gripper angle (rad) for joint angles `q` (rad).
pub fn forward(q: [f32; 3]) -> ([f32; 2], f32) {
    let a1 = q[0];
    let a2 = a1 + q[1];
    let a3 = a2 + q[2];
    let x =
        BASE_X_M + LINK1_LENGTH_M * a1.cos() + LINK2_LENGTH_M * a2.cos() + J3_TO_PINCH_M * a3.cos();
    let y =
        BASE_Y_M + LINK1_LENGTH_M * a1.sin() + LINK2_LENGTH_M * a2.sin() + J3_TO_PINCH_M * a3.sin();
    ([x, y], a3)
}

fn wrap(x: f32) -> f32 {
    let t = std::f32::consts::TAU;
    x - t * ((x + std::f32::consts::PI) / t).floor()
}

/// Joint angles that put the pinch point at `pinch` (m) with the gripper pointing along `angle`
/// (rad), within the joint limits; of the two elbow solutions, the one nearest `near` (rad).
/// `None` if the pose is out of reach or outside the limits.
pub fn inverse(pinch: [f32; 2], angle: f32, near: [f32; 3]) -> Option<[f32; 3]> {
    inverse_with_margin(pinch, angle, near, 0.0)
}

/// As [`inverse`], with every joint kept `margin` (rad) inside its limits.
pub fn inverse_with_margin(
    pinch: [f32; 2],
    angle: f32,
    near: [f32; 3],
    margin: f32,
) -> Option<[f32; 3]> {
    inverse_solutions(pinch, angle, near, margin, &[1.0, -1.0])
}

/// As [`inverse`], with the elbow's side fixed: `elbow` > 0 takes the solution with j2 ≥ 0
/// (link 1 turned clockwise of the wrist's bearing), < 0 the one with j2 ≤ 0. `None` if that
/// solution is out of reach or outside the limits.
pub fn inverse_with_elbow(
    pinch: [f32; 2],
    angle: f32,
    near: [f32; 3],
    elbow: f32,
) -> Option<[f32; 3]> {
    inverse_solutions(pinch, angle, near, 0.0, &[elbow.signum()])
}

fn inverse_solutions(
    pinch: [f32; 2],
    angle: f32,
    near: [f32; 3],
    margin: f32,
    elbows: &[f32],
) -> Option<[f32; 3]> {
    let j1 = [J1_LIMITS_RAD[0] + margin, J1_LIMITS_RAD[1] - margin];
    let j23 = [J23_LIMITS_RAD[0] + margin, J23_LIMITS_RAD[1] - margin];
    let wx = pinch[0] - J3_TO_PINCH_M * angle.cos() - BASE_X_M;
    let wy = pinch[1] - J3_TO_PINCH_M * angle.sin() - BASE_Y_M;
    let (l1, l2) = (LINK1_LENGTH_M, LINK2_LENGTH_M);
    let d2 = wx * wx + wy * wy;
    let c2 = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    // Rounding can put a straight arm a hair past ±1.
    if !(-1.0 - 1e-5..=1.0 + 1e-5).contains(&c2) {
        return None;
    }
    let c2 = c2.clamp(-1.0, 1.0);
    let mut best: Option<([f32; 3], f32)> = None;
    for &elbow in elbows {
        let q2 = elbow * c2.acos();
        let q1_raw = wy.atan2(wx) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
        // j1 may take any equivalent angle inside its limits: pick the one nearest `near`.
        let mut q1 = near[0] + wrap(q1_raw - near[0]);
        if q1 < J1_LIMITS_RAD[0] {
            q1 += std::f32::consts::TAU;
        }
        if q1 > J1_LIMITS_RAD[1] {
            q1 -= std::f32::consts::TAU;
        }
        let q3 = wrap(angle - q1 - q2);
        let q = [q1, q2, q3];
        let ok =
            (j1[0]..=j1[1]).contains(&q1) && q[1..].iter().all(|a| (j23[0]..=j23[1]).contains(a));
        if !ok {
            continue;
        }
        let dist: f32 = (0..3).map(|i| (q[i] - near[i]).powi(2)).sum();
        if best.is_none_or(|(_, d)| dist < d) {
            best = Some((q, dist));
        }
    }
    best.map(|(q, _)| q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_inverts_forward() {
        let mut checked = 0;
        for i in 0..200 {
            let t = i as f32 * 0.37;
            let q = [
                0.3 + (t * 1.3).sin() * 1.5,
                (t * 0.7).sin() * 2.0,
                (t * 1.9).cos() * 1.5,
            ];
            let (pinch, angle) = forward(q);
            let sol = inverse(pinch, angle, q).expect("a forward pose is reachable");
            let (p2, a2) = forward(sol);
            assert!((p2[0] - pinch[0]).abs() < 1e-4 && (p2[1] - pinch[1]).abs() < 1e-4);
            assert!(wrap(a2 - angle).abs() < 1e-4);
            checked += 1;
        }
        assert_eq!(checked, 200);
        assert!(inverse([0.0, BASE_Y_M + ARM_REACH_M + 0.05], 1.57, [1.57, 0.0, 0.0]).is_none());
    }
}
