//! Tool shapes as data: a list of rectangles in the tool's own frame, plus the handle point p_H
//! and the end-effector point p_E. A new tool is a new description (TOML or JSON), not new code.
//!
//! The tool frame: the handle bar (the stem) lies along +x starting at x = 0; p_H is on the stem
//! near x = 0, where the claws close; +y is the stem's left when looking from handle to end.

use serde::{Deserialize, Serialize};

use crate::params::{OBJECT_RADIUS_M, TOOL_BAR_WIDTH_M};
use crate::EnvError;

/// The built-in tool variants of the paper (the L comes with its tip to either side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum ToolKind {
    /// A stem with a crossbar at its end.
    T,
    /// A stem with a tip bent to the left (+y of the tool frame).
    #[serde(rename = "L_left")]
    LLeft,
    /// A stem with a tip bent to the right (−y of the tool frame).
    #[serde(rename = "L_right")]
    LRight,
    /// A straight bar.
    I,
}

impl ToolKind {
    /// All four variants, in the order the expert's report lists them.
    pub const ALL: [ToolKind; 4] = [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I];

    /// The name used on the command line and in files: `T`, `L_left`, `L_right`, `I`.
    pub fn name(self) -> &'static str {
        match self {
            ToolKind::T => "T",
            ToolKind::LLeft => "L_left",
            ToolKind::LRight => "L_right",
            ToolKind::I => "I",
        }
    }

    /// Parses a name as written by [`ToolKind::name`].
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        ToolKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| EnvError::UnknownTool(name.to_string()))
    }

    /// The built-in shape of this variant.
    pub fn shape(self) -> ToolShape {
        self.shape_with_bar_width(TOOL_BAR_WIDTH_M)
    }

    /// The built-in shape with bars (the stem, the handle with it, and the T's crossbar or the
    /// L's tip) `w` wide instead of v0's 2.5 cm (`StartSettings::handle_width_m`). The stem's
    /// length, the handle point and the tips' lengths are v0's.
    pub fn shape_with_bar_width(self, w: f32) -> ToolShape {
        let stem_len = 0.26;
        let stem = Rect {
            cx: stem_len / 2.0,
            cy: 0.0,
            hx: stem_len / 2.0,
            hy: w / 2.0,
        };
        let handle = [0.035, 0.0];
        let end_x = stem_len + w / 2.0;
        match self {
            ToolKind::T => {
                let bar_len = 0.12;
                ToolShape {
                    name: "T".into(),
                    rects: vec![
                        stem,
                        Rect {
                            cx: end_x,
                            cy: 0.0,
                            hx: w / 2.0,
                            hy: bar_len / 2.0,
                        },
                    ],
                    handle,
                    end_effector: [end_x, 0.0],
                    tip_length: bar_len,
                }
            }
            ToolKind::LLeft | ToolKind::LRight => {
                let tip_len = 0.10;
                let side = if self == ToolKind::LLeft { 1.0 } else { -1.0 };
                // The tip runs from the stem's far edge out to `tip_len` to one side.
                let cy = side * (tip_len - w / 2.0) / 2.0;
                let hy = (tip_len + w / 2.0) / 2.0;
                ToolShape {
                    name: self.name().into(),
                    rects: vec![
                        stem,
                        Rect {
                            cx: end_x,
                            cy,
                            hx: w / 2.0,
                            hy,
                        },
                    ],
                    handle,
                    end_effector: [end_x, side * tip_len / 2.0],
                    tip_length: tip_len,
                }
            }
            ToolKind::I => {
                let len = stem_len + w;
                let tip_len = 0.10;
                ToolShape {
                    name: "I".into(),
                    rects: vec![Rect {
                        cx: len / 2.0,
                        cy: 0.0,
                        hx: len / 2.0,
                        hy: w / 2.0,
                    }],
                    handle,
                    end_effector: [len - tip_len / 2.0, 0.0],
                    tip_length: tip_len,
                }
            }
        }
    }
}

/// An axis-aligned rectangle in the tool frame (m): centre and half extents.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Centre x (m).
    pub cx: f32,
    /// Centre y (m).
    pub cy: f32,
    /// Half extent along x (m).
    pub hx: f32,
    /// Half extent along y (m).
    pub hy: f32,
}

/// A tool's geometry, in its own frame. Load one with [`ToolShape::from_toml`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolShape {
    /// A name for reports and traces.
    pub name: String,
    /// The rectangles that make up the rigid tool (m). The first contains the handle.
    pub rects: Vec<Rect>,
    /// The handle point p_H (m): where the claws should close.
    pub handle: [f32; 2],
    /// The end-effector point p_E (m): the part meant to touch the object.
    pub end_effector: [f32; 2],
    /// Length of the tool tip (m); req3 holds when ‖p_E − p_O‖ < tip_length / 2.
    pub tip_length: f32,
}

impl ToolShape {
    /// Parses and validates a tool description in TOML: `name`, `handle = [x, y]`,
    /// `end_effector = [x, y]`, `tip_length`, and `[[rects]]` tables with `cx, cy, hx, hy`.
    pub fn from_toml(text: &str) -> Result<Self, EnvError> {
        let shape: ToolShape =
            toml::from_str(text).map_err(|e| EnvError::BadToolShape(e.to_string()))?;
        shape.validate()?;
        Ok(shape)
    }

    /// Checks that the description is physically meaningful.
    pub fn validate(&self) -> Result<(), EnvError> {
        let bad = |m: &str| Err(EnvError::BadToolShape(format!("tool `{}`: {m}", self.name)));
        if self.rects.is_empty() {
            return bad("needs at least one rectangle");
        }
        for r in &self.rects {
            let vals = [r.cx, r.cy, r.hx, r.hy];
            if vals.iter().any(|v| !v.is_finite()) || r.hx <= 0.0 || r.hy <= 0.0 {
                return bad("rectangles need finite centres and positive half extents");
            }
            if r.hx > 0.5 || r.hy > 0.5 {
                return bad("rectangles must fit the arena (half extents at most 0.5 m)");
            }
        }
        if !(self.tip_length.is_finite() && self.tip_length > 0.0) {
            return bad("tip_length must be positive");
        }
        if !self.contains(self.handle) {
            return bad("the handle point must lie on the tool");
        }
        if self.handle[1].abs() > 1e-6 || self.handle[0] < 0.0 {
            return bad("the handle must lie on the tool frame's x axis (the stem), at x >= 0");
        }
        if self.end_effector.iter().any(|v| !v.is_finite()) {
            return bad("end_effector must be finite");
        }
        Ok(())
    }

    /// The handle's width across the stem (m): the first rectangle's, which holds the handle
    /// point (v0's built-in tools: 2.5 cm).
    pub fn handle_width_m(&self) -> f32 {
        2.0 * self.rects[0].hy
    }

    /// Whether a tool-frame point lies inside one of the rectangles.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        self.rects
            .iter()
            .any(|r| (p[0] - r.cx).abs() <= r.hx + 1e-6 && (p[1] - r.cy).abs() <= r.hy + 1e-6)
    }

    /// Total area (m²), used to spread the tool's mass.
    pub fn area(&self) -> f32 {
        self.rects.iter().map(|r| 4.0 * r.hx * r.hy).sum()
    }

    /// Farthest extent of the tool along its +x axis beyond the handle (m): how far past the
    /// pinch point the held tool reaches.
    pub fn reach_beyond_handle(&self) -> f32 {
        self.rects
            .iter()
            .map(|r| r.cx + r.hx)
            .fold(f32::MIN, f32::max)
            - self.handle[0]
    }

    /// Largest distance of any corner from the handle point (m).
    pub fn radius_about_handle(&self) -> f32 {
        self.corners()
            .map(|c| ((c[0] - self.handle[0]).powi(2) + (c[1] - self.handle[1]).powi(2)).sqrt())
            .fold(0.0, f32::max)
    }

    /// All rectangle corners in the tool frame.
    pub fn corners(&self) -> impl Iterator<Item = [f32; 2]> + '_ {
        self.rects.iter().flat_map(|r| {
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(sx, sy)| [r.cx + sx * r.hx, r.cy + sy * r.hy])
        })
    }

    /// Side (+1 left, −1 right, 0 none) to which the tip bends, judged from p_E's y.
    pub fn tip_side(&self) -> f32 {
        let y = self.end_effector[1];
        if y.abs() < OBJECT_RADIUS_M / 3.0 {
            0.0
        } else {
            y.signum()
        }
    }

    /// Half width of the tool across its axis at the far end (m): how far the tip sticks out
    /// sideways, to either side.
    pub fn lateral_extent(&self) -> (f32, f32) {
        let left = self
            .rects
            .iter()
            .map(|r| r.cy + r.hy)
            .fold(f32::MIN, f32::max);
        let right = self
            .rects
            .iter()
            .map(|r| -(r.cy - r.hy))
            .fold(f32::MIN, f32::max);
        (left, right)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_shapes_validate() {
        for k in ToolKind::ALL {
            let s = k.shape();
            s.validate().unwrap();
            assert!(s.contains(s.end_effector), "{k:?} p_E lies on the tool");
            assert_eq!(ToolKind::parse(k.name()).unwrap(), k);
        }
        assert_eq!(ToolKind::LLeft.shape().tip_side(), 1.0);
        assert_eq!(ToolKind::LRight.shape().tip_side(), -1.0);
        assert_eq!(ToolKind::T.shape().tip_side(), 0.0);
    }

    #[test]
    fn toml_round_trip_and_errors() {
        let text = toml::to_string(&ToolKind::T.shape()).unwrap();
        assert_eq!(ToolShape::from_toml(&text).unwrap(), ToolKind::T.shape());
        assert!(matches!(
            ToolShape::from_toml("name = 3"),
            Err(EnvError::BadToolShape(_))
        ));
        let mut s = ToolKind::I.shape();
        s.handle = [5.0, 0.0];
        assert!(s.validate().is_err());
        let mut s = ToolKind::I.shape();
        s.rects[0].hx = f32::NAN;
        assert!(s.validate().is_err());
        assert!(ToolKind::parse("Q").is_err());
    }
}
