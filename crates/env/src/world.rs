//! The physics of ReachDrag: a rapier2d scene seen from above, and named accessors for the
//! points the task talks about (`gripper_pinch`, `claw_tips`, `tool_handle`, `tool_end`, …).
//! The task (reward, ends) lives in [`crate::task`]; this file knows nothing of rewards.
//!
//! The scene:
//! - a fixed base and three links on revolute multibody joints j1, j2, j3, driven by torques;
//! - a palm on link 3 and two claws on prismatic joints, coupled by a multibody DoF coupling so
//!   they always open and close symmetrically, each claw's motor limited to [`CLAW_FORCE_N`];
//! - the tool (a compound of rectangles) and the object (a disk), each held to the table by a
//!   "friction joint": zero-velocity motors capped at the Coulomb force μ·m·g and spin torque
//!   μ·m·g·r̄, which is true static friction and never reverses a motion;
//! - four walls.
//!
//! Settings that make the grasp hold are from DECISIONS.md §1: multibody joints, coupled claws,
//! force-limited claw motors, stiff contacts, no contact recycling, one PGS iteration, CCD on the
//! object only, and `forward_kinematics` after placing the arm.

use rapier2d::prelude::*;

use crate::params::*;
use crate::start::{Arena, Gripper};
use crate::tool::ToolShape;

/// A point or vector in the world frame (m).
pub type P2 = [f32; 2];

/// Collision groups: the gripper, the tool, the object and the walls.
mod groups {
    use rapier2d::prelude::Group;
    pub const GRIPPER: Group = Group::GROUP_1;
    pub const TOOL: Group = Group::GROUP_2;
    pub const OBJECT: Group = Group::GROUP_3;
    pub const WALL: Group = Group::GROUP_4;
}

/// What a collider is, stored in its `user_data` so contacts can be classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
enum Part {
    Wall = 0,
    Palm = 1,
    Claw = 2,
    Tool = 3,
    Object = 4,
}

impl Part {
    fn from_user_data(d: u128) -> Part {
        match d {
            1 => Part::Palm,
            2 => Part::Claw,
            3 => Part::Tool,
            4 => Part::Object,
            _ => Part::Wall,
        }
    }
}

/// Contacts between the parts, after a physics step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Contacts {
    /// The left claw touches the tool.
    pub left_claw_tool: bool,
    /// The right claw touches the tool.
    pub right_claw_tool: bool,
    /// The tool touches the object.
    pub tool_object: bool,
    /// The gripper (palm or claws) touches the object.
    pub arm_object: bool,
    /// The tool touches a wall.
    pub tool_wall: bool,
    /// The object touches a wall.
    pub object_wall: bool,
}

impl Contacts {
    /// Both claws touch the tool.
    pub fn claws_tool(&self) -> bool {
        self.left_claw_tool && self.right_claw_tool
    }
}

/// The initial placement of the movable bodies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Arm joint angles j1, j2, j3 (rad).
    pub joints: [f32; 3],
    /// Tool frame origin (m).
    pub tool_position: P2,
    /// Tool frame angle (rad).
    pub tool_angle: f32,
    /// Object centre (m).
    pub object_position: P2,
}

/// The full dynamic state of the movable bodies: enough to draw a frame or analyse an episode.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyState {
    /// Joint angles j1, j2, j3 (rad; j1 absolute, j2 and j3 relative to their parent link).
    pub joints: [f32; 3],
    /// Joint angular velocities (rad/s).
    pub joint_velocities: [f32; 3],
    /// Claw opening: distance of each claw's inner face from the gripper's centre line (m).
    pub claw_opening: f32,
    /// Rate of change of the claw opening (m/s).
    pub claw_opening_velocity: f32,
    /// Tool frame origin (m), angle (rad).
    pub tool_pose: [f32; 3],
    /// Tool linear (m/s) and angular (rad/s) velocity.
    pub tool_velocity: [f32; 3],
    /// Object centre (m).
    pub object_position: P2,
    /// Object velocity (m/s).
    pub object_velocity: P2,
}

/// The rapier scene and handles to its parts.
pub struct World {
    physics: PhysicsWorld,
    links: [RigidBodyHandle; 3],
    claws: [RigidBodyHandle; 2],
    claw_joints: [MultibodyJointHandle; 2],
    tool: RigidBodyHandle,
    object: RigidBodyHandle,
    tool_friction: ImpulseJointHandle,
    object_friction: ImpulseJointHandle,
    tool_shape: ToolShape,
    tool_spin_radius: f32,
    contacts: Contacts,
    gripper: Gripper,
    arena: Arena,
}

fn v(p: P2) -> Vector {
    Vector::new(p[0], p[1])
}

fn p(v: Vector) -> P2 {
    [v.x, v.y]
}

/// Mean distance from the centre of mass over a uniform body (m): the lever arm of the table's
/// spin friction, μ·m·g·r̄. Integrated on a fine grid over the rectangles.
fn mean_radius(shape: &ToolShape, com: P2) -> f32 {
    let n = 24;
    let (mut sum, mut area) = (0.0f64, 0.0f64);
    for r in &shape.rects {
        let da = (4.0 * r.hx * r.hy) as f64 / (n * n) as f64;
        for i in 0..n {
            for j in 0..n {
                let x = r.cx - r.hx + (i as f32 + 0.5) * 2.0 * r.hx / n as f32;
                let y = r.cy - r.hy + (j as f32 + 0.5) * 2.0 * r.hy / n as f32;
                sum += (((x - com[0]).powi(2) + (y - com[1]).powi(2)).sqrt() as f64) * da;
                area += da;
            }
        }
    }
    (sum / area) as f32
}

fn part_collider(builder: ColliderBuilder, part: Part, member: Group, filter: Group) -> Collider {
    builder
        .user_data(part as u128)
        .collision_groups(InteractionGroups::new(
            member,
            filter,
            InteractionTestMode::And,
        ))
        .friction(CONTACT_FRICTION)
        .restitution(CONTACT_RESTITUTION)
        .density(0.0)
        .build()
}

fn friction_joint(max_force: f32, max_torque: f32, anchor: Vector) -> GenericJoint {
    let mut joint = GenericJointBuilder::new(JointAxesMask::empty())
        .local_anchor1(anchor)
        .local_anchor2(Vector::ZERO)
        .build();
    for (axis, cap) in [
        (JointAxis::LinX, max_force),
        (JointAxis::LinY, max_force),
        (JointAxis::AngX, max_torque),
    ] {
        joint.set_motor_model(axis, MotorModel::ForceBased);
        joint.set_motor_velocity(axis, 0.0, FRICTION_MOTOR_GAIN);
        joint.set_motor_max_force(axis, cap);
    }
    joint
}

/// Gain of the friction joints' zero-velocity motors (N·s/m): high, so that below the Coulomb
/// cap the motor holds the body still (static friction) and above it the cap rules.
const FRICTION_MOTOR_GAIN: f32 = 1.0e4;

impl World {
    /// Builds the scene with the given tool and initial placement.
    pub fn new(tool_shape: &ToolShape, placement: &Placement) -> World {
        World::with_gripper(tool_shape, placement, Gripper::V0)
    }

    /// As [`World::new`], with a variant's gripper geometry.
    pub fn with_gripper(tool_shape: &ToolShape, placement: &Placement, gripper: Gripper) -> World {
        World::with_variant(tool_shape, placement, gripper, Arena::V0)
    }

    /// As [`World::new`], with a variant's gripper geometry and arena (its walls).
    pub fn with_variant(
        tool_shape: &ToolShape,
        placement: &Placement,
        gripper: Gripper,
        arena: Arena,
    ) -> World {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::ZERO;
        let ip = &mut physics.integration_parameters;
        ip.dt = STEP_DT_S;
        ip.num_solver_iterations = PHYSICS_SUBSTEPS;
        ip.num_internal_pgs_iterations = 1;
        ip.contact_recycling = false;
        // The stabilisation (position-correction) pass made the claws' grip creep: off.
        ip.num_internal_stabilization_iterations = 0;
        ip.contact_softness = SpringCoefficients::new(60.0, 10.0);

        let all = groups::GRIPPER | groups::TOOL | groups::OBJECT | groups::WALL;

        // Walls and the table: one fixed body at the origin.
        let table = physics.insert_body(RigidBodyBuilder::fixed());
        let (hw, hh, t) = (
            arena.width_m() / 2.0,
            arena.height_m() / 2.0,
            arena.wall_m(),
        );
        for (cx, cy, hx, hy) in [
            (0.0, -t / 2.0, hw + t, t / 2.0),
            (0.0, arena.height_m() + t / 2.0, hw + t, t / 2.0),
            (-hw - t / 2.0, hh, t / 2.0, hh + t),
            (hw + t / 2.0, hh, t / 2.0, hh + t),
        ] {
            let c = part_collider(
                ColliderBuilder::cuboid(hx, hy).translation(Vector::new(cx, cy)),
                Part::Wall,
                groups::WALL,
                all,
            );
            physics.insert_collider(c, Some(table));
        }

        // The arm: base, three links, palm and claws as one multibody.
        let base = physics
            .insert_body(RigidBodyBuilder::fixed().translation(Vector::new(BASE_X_M, BASE_Y_M)));
        let lengths = [
            LINK1_LENGTH_M,
            LINK2_LENGTH_M,
            LINK3_TO_PALM_M + PALM_DEPTH_M / 2.0,
        ];
        let masses = [LINK1_MASS_KG, LINK2_MASS_KG, LINK3_MASS_KG];
        let mut links = [base; 3];
        let mut parent = base;
        for i in 0..3 {
            let (len, m) = (lengths[i], masses[i]);
            // A slender bar along the link's +x, from the joint to the next one.
            let inertia = m * (len * len + LINK_WIDTH_M * LINK_WIDTH_M) / 12.0;
            let body = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(MassProperties::new(
                        Vector::new(len / 2.0, 0.0),
                        m,
                        inertia,
                    ))
                    .linear_damping(0.0)
                    .angular_damping(0.0),
            );
            let anchor1 = if i == 0 {
                Vector::ZERO
            } else {
                Vector::new(lengths[i - 1], 0.0)
            };
            let limits = if i == 0 {
                J1_LIMITS_RAD
            } else {
                J23_LIMITS_RAD
            };
            let joint = RevoluteJointBuilder::new()
                .local_anchor1(anchor1)
                .local_anchor2(Vector::ZERO)
                .limits(limits);
            physics
                .insert_multibody_joint(parent, body, joint)
                .expect("a chain from a fixed base is a valid multibody"); // cannot form a cycle
            links[i] = body;
            parent = body;
        }
        let palm = part_collider(
            ColliderBuilder::cuboid(PALM_DEPTH_M / 2.0, PALM_WIDTH_M / 2.0)
                .translation(Vector::new(gripper.palm_face_m() - PALM_DEPTH_M / 2.0, 0.0)),
            Part::Palm,
            groups::GRIPPER,
            groups::TOOL | groups::OBJECT | groups::WALL,
        );
        physics.insert_collider(palm, Some(links[2]));

        let claw_x = gripper.claw_centre_m();
        let claw_len = gripper.claw_length_m;
        let claw_inertia =
            CLAW_MASS_KG * (claw_len * claw_len + CLAW_THICKNESS_M * CLAW_THICKNESS_M) / 12.0;
        let mut claws = [base; 2];
        let mut claw_joints = Vec::new();
        for (k, side) in [1.0f32, -1.0].into_iter().enumerate() {
            let body = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        CLAW_MASS_KG,
                        claw_inertia,
                    ))
                    .ccd_enabled(false),
            );
            let mut c = part_collider(
                ColliderBuilder::cuboid(claw_len / 2.0, CLAW_THICKNESS_M / 2.0),
                Part::Claw,
                groups::GRIPPER,
                groups::TOOL | groups::OBJECT | groups::WALL,
            );
            c.set_friction(CLAW_FRICTION);
            // Rubber pads: their friction governs a contact, whatever they touch.
            c.set_friction_combine_rule(CoefficientCombineRule::Max);
            physics.insert_collider(c, Some(body));
            // The joint coordinate is the claw centre's offset from the centre line.
            let half_t = CLAW_THICKNESS_M / 2.0;
            let joint = PrismaticJointBuilder::new(Vector::new(0.0, side))
                .local_anchor1(Vector::new(claw_x, 0.0))
                .local_anchor2(Vector::ZERO)
                .limits([
                    CLAW_MIN_OPENING_M + half_t,
                    gripper.claw_max_opening_m + half_t,
                ])
                .motor_model(MotorModel::ForceBased)
                .motor_max_force(CLAW_FORCE_N);
            let handle = physics
                .insert_multibody_joint(links[2], body, joint)
                .expect("claws hang off the arm's last link; no cycle"); // cannot form a cycle
            claws[k] = body;
            claw_joints.push(handle);
        }

        // Tool: one body with a collider per rectangle; mass spread by area.
        let density = TOOL_MASS_KG / tool_shape.area();
        let tool = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(v(placement.tool_position))
                .rotation(placement.tool_angle),
        );
        for r in &tool_shape.rects {
            let mut c = part_collider(
                ColliderBuilder::cuboid(r.hx, r.hy).translation(Vector::new(r.cx, r.cy)),
                Part::Tool,
                groups::TOOL,
                groups::GRIPPER | groups::OBJECT | groups::WALL,
            );
            c.set_density(density);
            physics.insert_collider(c, Some(tool));
        }

        // Object: a disk with CCD so a swung tool cannot tunnel through it.
        let object = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(v(placement.object_position))
                .ccd_enabled(true),
        );
        let mut c = part_collider(
            ColliderBuilder::ball(OBJECT_RADIUS_M),
            Part::Object,
            groups::OBJECT,
            all,
        );
        c.set_density(OBJECT_MASS_KG / (std::f32::consts::PI * OBJECT_RADIUS_M.powi(2)));
        physics.insert_collider(c, Some(object));

        // Table friction, at each body's centre of mass.
        let tool_com = physics.bodies[tool].local_center_of_mass();
        let tool_spin_radius = mean_radius(tool_shape, p(tool_com));
        let tool_force = TABLE_FRICTION_TOOL * TOOL_MASS_KG * GRAVITY_M_S2;
        let tool_friction = physics.insert_impulse_joint(
            table,
            tool,
            friction_joint(tool_force, tool_force * tool_spin_radius, Vector::ZERO)
                .set_local_anchor2(tool_com)
                .to_owned(),
        );
        let obj_force = TABLE_FRICTION_OBJECT * OBJECT_MASS_KG * GRAVITY_M_S2;
        let object_friction = physics.insert_impulse_joint(
            table,
            object,
            friction_joint(
                obj_force,
                obj_force * 2.0 / 3.0 * OBJECT_RADIUS_M,
                Vector::ZERO,
            ),
        );

        let mut world = World {
            physics,
            links,
            claws,
            claw_joints: [claw_joints[0], claw_joints[1]],
            tool,
            object,
            tool_friction,
            object_friction,
            tool_shape: tool_shape.clone(),
            tool_spin_radius,
            contacts: Contacts::default(),
            gripper,
            arena,
        };
        world.place_arm(placement.joints, gripper.claw_max_opening_m);
        world
    }

    /// Sets the arm's joint coordinates and the claw opening, then runs forward kinematics.
    fn place_arm(&mut self, joints: [f32; 3], opening: f32) {
        let claw_q = opening + CLAW_THICKNESS_M / 2.0;
        let link = *self
            .physics
            .multibody_joints
            .rigid_body_link(self.links[0])
            .expect("link 1 belongs to the arm multibody"); // inserted in `new`
        let dofs: Vec<usize> = self
            .links
            .iter()
            .chain(self.claws.iter())
            .map(|h| self.link_dof(*h))
            .collect();
        let mb = self
            .physics
            .multibody_joints
            .get_multibody_mut(link.multibody)
            .expect("the arm multibody exists"); // inserted in `new`
        let mut disp = vec![0.0; mb.ndofs()];
        // Each link's DoFs sit at its `assembly_id` (the fixed root has DoFs of its own).
        for (i, q) in joints.iter().enumerate() {
            disp[dofs[i]] = *q;
        }
        disp[dofs[3]] = claw_q;
        disp[dofs[4]] = claw_q;
        mb.apply_displacements(&disp);
        // Couple the claws: q_right = q_left, so they open and close together.
        let ids: Vec<usize> = self
            .claws
            .iter()
            .map(|c| {
                self.physics
                    .multibody_joints
                    .rigid_body_link(*c)
                    .expect("claws are links")
                    .id
            })
            .collect();
        let mb = self
            .physics
            .multibody_joints
            .get_multibody_mut(link.multibody)
            .expect("the arm multibody exists");
        mb.add_dof_coupling(MultibodyDofCoupling {
            link1: ids[0],
            dof1: 0,
            axis1: 0,
            link2: ids[1],
            dof2: 0,
            axis2: 0,
            coeff: 1.0,
            offset: 0.0,
        });
        for (i, d) in JOINT_DAMPING_NMS.iter().enumerate() {
            mb.damping_mut()[dofs[i]] = *d;
        }
        mb.forward_kinematics(&self.physics.bodies, true);
        mb.update_rigid_bodies(&mut self.physics.bodies, true);
    }

    fn link_id(&self, body: RigidBodyHandle) -> MultibodyLinkId {
        *self
            .physics
            .multibody_joints
            .rigid_body_link(body)
            .expect("arm bodies are links") // all arm bodies were inserted as multibody links
    }

    fn arm(&self) -> &Multibody {
        let id = self.link_id(self.links[0]);
        self.physics
            .multibody_joints
            .get_multibody(id.multibody)
            .expect("the arm multibody exists") // inserted in `new`
    }

    /// Offset of a link's (single) DoF in the arm's generalized coordinates.
    fn link_dof(&self, body: RigidBodyHandle) -> usize {
        let id = self.link_id(body);
        self.arm()
            .link(id.id)
            .expect("link ids come from the joint set")
            .assembly_id() // same multibody
    }

    /// Generalized coordinate of a one-DoF link (rad for revolute, m for prismatic joints).
    fn link_coordinate(&self, body: RigidBodyHandle, angular: bool) -> f32 {
        let id = self.link_id(body);
        let c = self
            .arm()
            .link(id.id)
            .expect("link ids come from the joint set")
            .joint()
            .coords(); // same multibody
        if angular {
            c[2]
        } else {
            c[0]
        }
    }

    /// Applies joint torques (N·m) and the gripper command for one step, then advances the
    /// physics by [`STEP_DT_S`]. `close` drives the claws shut with at most [`CLAW_FORCE_N`]
    /// each; otherwise they open.
    pub fn step(&mut self, torques: [f32; 3], close: bool) {
        // A joint torque is a pair: +τ on the link, −τ on its parent.
        for i in 0..3 {
            let rb = &mut self.physics.bodies[self.links[i]];
            rb.reset_torques(true);
            rb.reset_forces(true);
        }
        let pushed = self.physics.bodies[self.tool].user_force().length() > 0.0;
        for (i, tau) in torques.iter().enumerate() {
            self.physics.bodies[self.links[i]].add_torque(*tau, true);
            if i > 0 {
                self.physics.bodies[self.links[i - 1]].add_torque(-*tau, true);
            }
        }
        let target = if close {
            CLAW_MIN_OPENING_M
        } else {
            self.gripper.claw_max_opening_m
        } + CLAW_THICKNESS_M / 2.0;
        for h in self.claw_joints {
            if let Some((mb, id)) = self.physics.multibody_joints.get_mut(h) {
                if let Some(link) = mb.link_mut(id) {
                    link.joint.data.set_motor_position(
                        JointAxis::LinX,
                        target,
                        CLAW_MOTOR_STIFFNESS,
                        CLAW_MOTOR_DAMPING,
                    );
                }
            }
        }
        self.update_friction_caps();
        self.physics.step();
        if pushed {
            self.physics.bodies[self.tool].reset_forces(true);
        }
        self.contacts = self.read_contacts();
    }

    /// Splits the Coulomb cap between the x and y motors along the current sliding direction, so
    /// the friction force of a sliding body has magnitude μ·m·g (a square cap would allow √2 of
    /// it diagonally). At rest each axis gets the full cap: static friction holds up to μ·m·g.
    fn update_friction_caps(&mut self) {
        let tool_force = TABLE_FRICTION_TOOL * TOOL_MASS_KG * GRAVITY_M_S2;
        let obj_force = TABLE_FRICTION_OBJECT * OBJECT_MASS_KG * GRAVITY_M_S2;
        for (body, joint, cap) in [
            (self.tool, self.tool_friction, tool_force),
            (self.object, self.object_friction, obj_force),
        ] {
            let vel = self.physics.bodies[body].linvel();
            let speed = vel.length();
            let (cx, cy) = if speed > 1e-4 {
                (cap * vel.x.abs() / speed, cap * vel.y.abs() / speed)
            } else {
                (cap, cap)
            };
            if let Some(j) = self.physics.impulse_joints.get_mut(joint, false) {
                j.data.set_motor_max_force(JointAxis::LinX, cx);
                j.data.set_motor_max_force(JointAxis::LinY, cy);
            }
        }
    }

    fn read_contacts(&self) -> Contacts {
        let mut c = Contacts::default();
        let colliders = &self.physics.colliders;
        for pair in self.physics.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let (Some(a), Some(b)) = (colliders.get(pair.collider1), colliders.get(pair.collider2))
            else {
                continue;
            };
            let (pa, pb) = (
                Part::from_user_data(a.user_data),
                Part::from_user_data(b.user_data),
            );
            let claw_side = |col: &Collider| {
                col.parent()
                    .map(|h| if h == self.claws[0] { 0 } else { 1 })
                    .unwrap_or(0)
            };
            match (pa, pb) {
                (Part::Claw, Part::Tool) | (Part::Tool, Part::Claw) => {
                    let claw = if pa == Part::Claw { a } else { b };
                    if claw_side(claw) == 0 {
                        c.left_claw_tool = true;
                    } else {
                        c.right_claw_tool = true;
                    }
                }
                (Part::Tool, Part::Object) | (Part::Object, Part::Tool) => c.tool_object = true,
                (Part::Palm | Part::Claw, Part::Object)
                | (Part::Object, Part::Palm | Part::Claw) => c.arm_object = true,
                (Part::Tool, Part::Wall) | (Part::Wall, Part::Tool) => c.tool_wall = true,
                (Part::Object, Part::Wall) | (Part::Wall, Part::Object) => c.object_wall = true,
                _ => {}
            }
        }
        c
    }

    // ─────────────────────────── named accessors ───────────────────────────

    /// Contacts after the last step.
    pub fn contacts(&self) -> Contacts {
        self.contacts
    }

    /// The tool's shape.
    pub fn tool_shape(&self) -> &ToolShape {
        &self.tool_shape
    }

    /// The gripper's geometry.
    pub fn gripper(&self) -> Gripper {
        self.gripper
    }

    /// The arena (its walls).
    pub fn arena(&self) -> Arena {
        self.arena
    }

    /// Mean lever arm of the tool's spin friction (m).
    pub fn tool_spin_radius(&self) -> f32 {
        self.tool_spin_radius
    }

    fn body(&self, h: RigidBodyHandle) -> &RigidBody {
        &self.physics.bodies[h]
    }

    /// Pose of link `i` (0-based): its joint position (m) and absolute angle (rad).
    pub fn link_pose(&self, i: usize) -> (P2, f32) {
        let b = self.body(self.links[i]);
        (p(b.translation()), b.rotation().angle())
    }

    /// Gripper frame: j3 position (m) and the gripper's forward angle (rad).
    fn gripper_frame(&self) -> (Vector, Vector, Vector) {
        let b = self.body(self.links[2]);
        let rot = b.rotation();
        (b.translation(), *rot * Vector::X, *rot * Vector::Y)
    }

    /// p_G: the pinch point, midway between the claws (m).
    pub fn gripper_pinch(&self) -> P2 {
        let (o, fwd, _) = self.gripper_frame();
        p(o + fwd * J3_TO_PINCH_M)
    }

    /// The gripper's forward angle (rad): the direction from palm to claw tips.
    pub fn gripper_angle(&self) -> f32 {
        self.body(self.links[2]).rotation().angle()
    }

    /// p_L and p_R: the tips of the left and right claws (m), at the claws' centre lines.
    pub fn claw_tips(&self) -> (P2, P2) {
        let (_, fwd, _) = self.gripper_frame();
        let tip = |h| p(self.body(h).translation() + fwd * self.gripper.half_claw_length_m());
        (tip(self.claws[0]), tip(self.claws[1]))
    }

    /// Pose of claw `k` (0 left, 1 right): centre (m) and angle (rad).
    pub fn claw_pose(&self, k: usize) -> (P2, f32) {
        let b = self.body(self.claws[k]);
        (p(b.translation()), b.rotation().angle())
    }

    /// Claw opening: distance from the centre line to the claws' inner faces (m), and its rate.
    pub fn claw_opening(&self) -> (f32, f32) {
        let (o, _, side) = self.gripper_frame();
        let l = self.body(self.claws[0]);
        let r = self.body(self.claws[1]);
        let gap = (l.translation() - r.translation()).dot(side) / 2.0 - CLAW_THICKNESS_M / 2.0;
        let rate = (l.linvel() - r.linvel()).dot(side) / 2.0;
        let _ = o;
        (gap, rate)
    }

    /// Tool frame pose: origin (m) and angle (rad).
    pub fn tool_pose(&self) -> (P2, f32) {
        let b = self.body(self.tool);
        (p(b.translation()), b.rotation().angle())
    }

    fn tool_point(&self, local: P2) -> P2 {
        p(self.body(self.tool).position().transform_point(v(local)))
    }

    /// p_H: the tool's handle point (m).
    pub fn tool_handle(&self) -> P2 {
        self.tool_point(self.tool_shape.handle)
    }

    /// p_E: the tool's end-effector point (m).
    pub fn tool_end(&self) -> P2 {
        self.tool_point(self.tool_shape.end_effector)
    }

    /// p_O: the object's centre (m).
    pub fn object_position(&self) -> P2 {
        p(self.body(self.object).translation())
    }

    /// The object's velocity (m/s).
    pub fn object_velocity(&self) -> P2 {
        p(self.body(self.object).linvel())
    }

    /// Joint angles j1, j2, j3 (rad): j1 absolute, j2 and j3 relative to the parent link, read
    /// from the multibody's coordinates (continuous: they do not wrap at ±π).
    pub fn joint_angles(&self) -> [f32; 3] {
        [0, 1, 2].map(|i| self.link_coordinate(self.links[i], true))
    }

    /// Joint angular velocities (rad/s).
    pub fn joint_velocities(&self) -> [f32; 3] {
        let w = [0, 1, 2].map(|i| self.body(self.links[i]).angvel());
        [w[0], w[1] - w[0], w[2] - w[1]]
    }

    /// All movable bodies' state.
    pub fn body_state(&self) -> BodyState {
        let (tp, ta) = self.tool_pose();
        let tb = self.body(self.tool);
        let (gap, rate) = self.claw_opening();
        BodyState {
            joints: self.joint_angles(),
            joint_velocities: self.joint_velocities(),
            claw_opening: gap,
            claw_opening_velocity: rate,
            tool_pose: [tp[0], tp[1], ta],
            tool_velocity: [tb.linvel().x, tb.linvel().y, tb.angvel()],
            object_position: self.object_position(),
            object_velocity: self.object_velocity(),
        }
    }

    /// Adds a force (N) at the tool's centre of mass for the next step; for tests of the grasp.
    pub fn push_tool(&mut self, force: P2) {
        self.physics.bodies[self.tool].add_force(v(force), true);
    }

    /// Gives the tool and the object a velocity (m/s, rad/s); for tests of the friction model.
    pub fn set_free_body_velocities(&mut self, tool: [f32; 3], object: P2) {
        let b = &mut self.physics.bodies[self.tool];
        b.set_linvel(Vector::new(tool[0], tool[1]), true);
        b.set_angvel(tool[2], true);
        self.physics.bodies[self.object].set_linvel(v(object), true);
    }
}
