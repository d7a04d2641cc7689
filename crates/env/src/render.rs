//! The top-down rasteriser: anti-aliased shapes of the scene (tiny-skia), drawn from a
//! [`BodyState`] alone so traces render without physics. The same code draws the 48×55
//! observation and high-resolution frames for videos (`scale` pixels per observation pixel).

use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect as SkRect, Transform};

use crate::kinematics;
use crate::params::*;
use crate::start::{Arena, Gripper};
use crate::tool::ToolShape;
use crate::world::{BodyState, P2};

/// The colours of the scene (RGB). Distinct in hue and brightness, so each part is told apart
/// in the 48×55 observation and in greyscale prints.
pub mod colours {
    /// The table.
    pub const FLOOR: [u8; 3] = [232, 232, 222];
    /// The target strip along the bottom.
    pub const TARGET: [u8; 3] = [70, 175, 80];
    /// The walls.
    pub const WALL: [u8; 3] = [45, 45, 50];
    /// Arm links and palm.
    pub const ARM: [u8; 3] = [40, 80, 215];
    /// The two claws.
    pub const CLAW: [u8; 3] = [250, 165, 0];
    /// The tool.
    pub const TOOL: [u8; 3] = [125, 65, 25];
    /// The object.
    pub const OBJECT: [u8; 3] = [220, 25, 45];
}

/// Draws scenes into an RGB image of `OBS_WIDTH·scale × OBS_HEIGHT·scale` pixels.
pub struct Renderer {
    width: u32,
    height: u32,
    scale: u32,
    px_per_m: f32,
    /// World x of the image's left edge, and y of its top edge (m).
    view_left_m: f32,
    view_top_m: f32,
    background: Pixmap,
    canvas: Pixmap,
    gripper: Gripper,
    arena: Arena,
}

fn paint(rgb: [u8; 3], alpha: f32) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(
        rgb[0],
        rgb[1],
        rgb[2],
        (alpha * 255.0).round() as u8,
    ));
    p.anti_alias = true;
    p
}

/// A rectangle placed in the world: centre (m), angle (rad), half extents (m).
pub(crate) struct Placed {
    pub(crate) centre: P2,
    pub(crate) angle: f32,
    pub(crate) hx: f32,
    pub(crate) hy: f32,
}

impl Renderer {
    /// A renderer whose pixels are `scale` times finer than the observation's (1 = 48×55).
    pub fn new(scale: u32) -> Renderer {
        let scale = scale.max(1);
        let (width, height) = (OBS_WIDTH as u32 * scale, OBS_HEIGHT as u32 * scale);
        let mut r = Renderer {
            width,
            height,
            scale,
            px_per_m: 0.0,
            view_left_m: 0.0,
            view_top_m: 0.0,
            background: Pixmap::new(width, height).expect("non-zero size"), // scale >= 1
            canvas: Pixmap::new(width, height).expect("non-zero size"),     // scale >= 1
            gripper: Gripper::V0,
            arena: Arena::V0,
        };
        r.set_arena(Arena::V0);
        r
    }

    /// Draws a variant's arena (v0's by default): its walls, at its scale.
    pub fn set_arena(&mut self, arena: Arena) {
        self.arena = arena;
        self.px_per_m = self.scale as f32 / arena.metres_per_pixel;
        self.view_left_m = -arena.width_m() / 2.0 - arena.wall_m();
        self.view_top_m = arena.height_m() + arena.wall_m();
        self.draw_background();
    }

    /// Draws the gripper of a variant (v0's by default).
    pub fn set_gripper(&mut self, gripper: Gripper) {
        self.gripper = gripper;
    }

    /// The arena drawn.
    pub fn arena(&self) -> Arena {
        self.arena
    }

    /// Image width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    fn transform(&self, centre: P2, angle: f32) -> Transform {
        let k = self.px_per_m;
        let (c, s) = (angle.cos(), angle.sin());
        Transform::from_row(
            k * c,
            -k * s,
            -k * s,
            -k * c,
            k * (centre[0] - self.view_left_m),
            k * (self.view_top_m - centre[1]),
        )
    }

    fn fill_rect(pix: &mut Pixmap, t: Transform, r: &Placed, paint: &Paint) {
        if let Some(rect) = SkRect::from_xywh(-r.hx, -r.hy, 2.0 * r.hx, 2.0 * r.hy) {
            pix.fill_rect(rect, paint, t, None);
        }
    }

    fn draw_background(&mut self) {
        let mut pix = self.background.clone();
        pix.fill(Color::from_rgba8(
            colours::WALL[0],
            colours::WALL[1],
            colours::WALL[2],
            255,
        ));
        let (w, h) = (self.arena.width_m(), self.arena.height_m());
        let floor = Placed {
            centre: [0.0, h / 2.0],
            angle: 0.0,
            hx: w / 2.0,
            hy: h / 2.0,
        };
        let strip = Placed {
            centre: [0.0, TARGET_STRIP_THICKNESS_M / 2.0],
            angle: 0.0,
            hx: w / 2.0,
            hy: TARGET_STRIP_THICKNESS_M / 2.0,
        };
        for (r, col) in [(floor, colours::FLOOR), (strip, colours::TARGET)] {
            let t = self.transform(r.centre, 0.0);
            Self::fill_rect(&mut pix, t, &r, &paint(col, 1.0));
        }
        self.background = pix;
    }

    /// Draws the moving parts of `state` onto the canvas with opacity `alpha`.
    fn draw_bodies(&mut self, tool: &ToolShape, state: &BodyState, alpha: f32) {
        // Tool and object lie on the table; the arm passes above them.
        let [tx, ty, ta] = state.tool_pose;
        let tool_paint = paint(colours::TOOL, alpha);
        for r in &tool.rects {
            let t = self.transform([tx, ty], ta).pre_translate(r.cx, r.cy);
            let placed = Placed {
                centre: [0.0, 0.0],
                angle: 0.0,
                hx: r.hx,
                hy: r.hy,
            };
            Self::fill_rect(&mut self.canvas, t, &placed, &tool_paint);
        }
        let o = state.object_position;
        let mut pb = PathBuilder::new();
        pb.push_circle(
            self.px_per_m * (o[0] - self.view_left_m),
            self.px_per_m * (self.view_top_m - o[1]),
            self.px_per_m * OBJECT_RADIUS_M,
        );
        if let Some(path) = pb.finish() {
            self.canvas.fill_path(
                &path,
                &paint(colours::OBJECT, alpha),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
        for part in arm_parts(state, &self.gripper) {
            let col = if part.1 { colours::CLAW } else { colours::ARM };
            let t = self.transform(part.0.centre, part.0.angle);
            Self::fill_rect(&mut self.canvas, t, &part.0, &paint(col, alpha));
        }
    }

    /// Draws `state` and returns the image as RGB bytes, row-major from the top-left.
    pub fn render(&mut self, tool: &ToolShape, state: &BodyState) -> Vec<u8> {
        let mut out = vec![0; (self.width * self.height * 3) as usize];
        self.render_into(tool, state, &mut out);
        out
    }

    /// As [`Renderer::render`], into a caller's buffer of `width·height·3` bytes.
    pub fn render_into(&mut self, tool: &ToolShape, state: &BodyState, out: &mut [u8]) {
        self.canvas
            .data_mut()
            .copy_from_slice(self.background.data());
        self.draw_bodies(tool, state, 1.0);
        self.canvas_to_rgb(out);
    }

    /// Draws `ghosts` (earlier states, oldest first) semi-transparent under an opaque `state`:
    /// the look of the paper's figures.
    pub fn render_with_ghosts(
        &mut self,
        tool: &ToolShape,
        ghosts: &[BodyState],
        state: &BodyState,
    ) -> Vec<u8> {
        self.canvas
            .data_mut()
            .copy_from_slice(self.background.data());
        let n = ghosts.len();
        for (i, g) in ghosts.iter().enumerate() {
            // Older ghosts are fainter: from 0.15 up to 0.45.
            let alpha = 0.15 + 0.3 * (i + 1) as f32 / n.max(1) as f32;
            self.draw_bodies(tool, g, alpha);
        }
        self.draw_bodies(tool, state, 1.0);
        let mut out = vec![0; (self.width * self.height * 3) as usize];
        self.canvas_to_rgb(&mut out);
        out
    }

    fn canvas_to_rgb(&self, out: &mut [u8]) {
        // Every pixel is opaque (the background is), so premultiplied equals straight RGB.
        for (dst, src) in out
            .chunks_exact_mut(3)
            .zip(self.canvas.data().chunks_exact(4))
        {
            dst.copy_from_slice(&src[..3]);
        }
    }

    /// The pixel (column, row) that covers world point `p`.
    pub fn pixel_of(&self, p: P2) -> (u32, u32) {
        let x = (self.px_per_m * (p[0] - self.view_left_m)).floor().max(0.0) as u32;
        let y = (self.px_per_m * (self.view_top_m - p[1])).floor().max(0.0) as u32;
        (x.min(self.width - 1), y.min(self.height - 1))
    }
}

/// The arm's rectangles (links, palm, claws) for a state, with a flag for claws.
fn arm_parts(state: &BodyState, gripper: &Gripper) -> Vec<(Placed, bool)> {
    arm_parts_at(state.joints, state.claw_opening, gripper)
}

/// The arm's rectangles at joint angles `q` with the claws `claw_opening` apart from the centre
/// line (the sampler checks a start pose's gripper with them): links, palm, then the claws
/// (flagged).
pub(crate) fn arm_parts_at(
    q: [f32; 3],
    claw_opening: f32,
    gripper: &Gripper,
) -> Vec<(Placed, bool)> {
    let mut parts = Vec::with_capacity(6);
    let mut joint = [BASE_X_M, BASE_Y_M];
    let mut angle = 0.0;
    let lengths = [LINK1_LENGTH_M, LINK2_LENGTH_M, gripper.palm_face_m()];
    for i in 0..3 {
        angle += q[i];
        let (c, s) = (angle.cos(), angle.sin());
        let len = lengths[i];
        // Links are drawn from joint to joint, a little longer to round the elbows.
        parts.push((
            Placed {
                centre: [joint[0] + c * len / 2.0, joint[1] + s * len / 2.0],
                angle,
                hx: len / 2.0 + LINK_WIDTH_M / 2.0,
                hy: LINK_WIDTH_M / 2.0,
            },
            false,
        ));
        if i < 2 {
            joint = [joint[0] + c * len, joint[1] + s * len];
        }
    }
    let (c, s) = (angle.cos(), angle.sin());
    let at = |fwd: f32, side: f32| [joint[0] + c * fwd - s * side, joint[1] + s * fwd + c * side];
    parts.push((
        Placed {
            centre: at(gripper.palm_face_m() - PALM_DEPTH_M / 2.0, 0.0),
            angle,
            hx: PALM_DEPTH_M / 2.0,
            hy: PALM_WIDTH_M / 2.0,
        },
        false,
    ));
    let off = claw_opening + CLAW_THICKNESS_M / 2.0;
    for side in [1.0, -1.0] {
        parts.push((
            Placed {
                centre: at(gripper.claw_centre_m(), side * off),
                angle,
                hx: gripper.half_claw_length_m(),
                hy: CLAW_THICKNESS_M / 2.0,
            },
            true,
        ));
    }
    debug_assert!({
        let (pinch, a) = kinematics::forward(q);
        let p = at(J3_TO_PINCH_M, 0.0);
        (p[0] - pinch[0]).abs() < 1e-4 && (p[1] - pinch[1]).abs() < 1e-4 && (a - angle).abs() < 1e-4
    });
    parts
}
