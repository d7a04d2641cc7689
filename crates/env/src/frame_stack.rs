//! The paper's observation: the last 4 snapshots of pixels and proprioception, oldest first.

use std::collections::VecDeque;

use crate::env::{Observation, PIXELS_LEN, PROPRIO_DIM};
use crate::state_obs::STATE_DIM;

/// Number of stacked snapshots in the paper.
pub const PAPER_STACK: usize = 4;

/// A stack of the last `k` observations. After a reset it holds `k` copies of the first one.
#[derive(Debug, Clone)]
pub struct FrameStack {
    k: usize,
    frames: VecDeque<Observation>,
}

/// Stacked observations.
#[derive(Debug, Clone, PartialEq)]
pub struct Stacked {
    /// `k` RGB images, oldest first, each [55, 48, 3]: shape [k, 55, 48, 3].
    pub pixels: Vec<u8>,
    /// `k` × 8 proprioceptive values, oldest first.
    pub proprio: Vec<f32>,
    /// The newest observation's state vector (not stacked: it carries its own velocities).
    pub state: [f32; STATE_DIM],
}

impl FrameStack {
    /// A stack of `k` snapshots (`k` ≥ 1).
    pub fn new(k: usize) -> FrameStack {
        FrameStack {
            k: k.max(1),
            frames: VecDeque::with_capacity(k.max(1)),
        }
    }

    /// Starts a new episode from `obs`.
    pub fn reset(&mut self, obs: &Observation) -> Stacked {
        self.frames.clear();
        for _ in 0..self.k {
            self.frames.push_back(obs.clone());
        }
        self.stacked()
    }

    /// Pushes the newest observation.
    pub fn push(&mut self, obs: &Observation) -> Stacked {
        if self.frames.len() == self.k {
            self.frames.pop_front();
        }
        self.frames.push_back(obs.clone());
        while self.frames.len() < self.k {
            self.frames.push_front(obs.clone());
        }
        self.stacked()
    }

    /// The current stack.
    pub fn stacked(&self) -> Stacked {
        let mut pixels = Vec::with_capacity(self.k * PIXELS_LEN);
        let mut proprio = Vec::with_capacity(self.k * PROPRIO_DIM);
        for f in &self.frames {
            pixels.extend_from_slice(&f.pixels);
            proprio.extend_from_slice(&f.proprio);
        }
        let state = self
            .frames
            .back()
            .map(|f| f.state)
            .unwrap_or([0.0; STATE_DIM]);
        Stacked {
            pixels,
            proprio,
            state,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(v: u8) -> Observation {
        Observation {
            pixels: vec![v; PIXELS_LEN],
            proprio: [v as f32; PROPRIO_DIM],
            state: [v as f32; STATE_DIM],
        }
    }

    #[test]
    fn keeps_the_last_k_oldest_first() {
        let mut s = FrameStack::new(4);
        let first = s.reset(&obs(1));
        assert_eq!(first.pixels.len(), 4 * PIXELS_LEN);
        assert!(first.pixels.iter().all(|&p| p == 1));
        for v in 2..=6 {
            s.push(&obs(v));
        }
        let st = s.stacked();
        let firsts: Vec<u8> = (0..4).map(|i| st.pixels[i * PIXELS_LEN]).collect();
        assert_eq!(firsts, vec![3, 4, 5, 6]);
        assert_eq!(st.proprio[0], 3.0);
        assert_eq!(st.proprio[3 * PROPRIO_DIM], 6.0);
        assert_eq!(st.state[0], 6.0, "the newest state");
    }
}
