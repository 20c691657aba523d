//! The goal locator: where the goal's camera pose lies in the robot frame of the newest
//! observation, read off the two token frames by a small ReLU MLP, and the candidate of a
//! one-vector parametrisation that ends closest to it.
//!
//! The closed-loop planner uses it as a prior, not as a cost: with
//! [`CemConfig::goal_prior`](crate::cem::CemConfig::goal_prior) set, a plan's first Gaussian is
//! centred on the arc towards where the locator says the goal is (its spread is the
//! configuration's), and the world model still ranks every candidate by the latent cost of
//! its predicted frame. A world model offers a locator through
//! [`WorldModel::locate_goal`](crate::world_model::WorldModel::locate_goal).
//!
//! The network: the features of the two frames (each token's FSQ digits as codes in
//! `[-1, 1]`, `digit · 2 / (L − 1) − 1`, token by token, first dimension first; the newest
//! frame's, then the goal's), then dense layers with a ReLU between them, the last of 4
//! outputs `(x, y, cos ψ, sin ψ)`: the goal's position in metres (x ahead, y left) and its
//! heading relative to the robot's. Weights are PyTorch's `Linear` layout, `[out][in]` row
//! major, then the `out` biases, layer after layer, in one slice the caller owns (flash on a
//! microcontroller, a `Vec` on a host).

use crate::action::{Action, ActionBounds};
use crate::fsq::{Fsq, FsqError};

/// Widest layer (inputs included) a locator may have.
pub const MAX_WIDTH: usize = 256;

/// Most dense layers a locator may have.
pub const MAX_LAYERS: usize = 8;

/// Outputs of the last layer: `(x, y, cos ψ, sin ψ)`.
pub const OUTPUTS: usize = 4;

/// Why a locator's shape was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LocatorError {
    /// No layers, more than [`MAX_LAYERS`], a width of 0 or above [`MAX_WIDTH`], or a last
    /// layer without [`OUTPUTS`] outputs.
    Widths,
    /// The first layer's inputs are not `2 · tokens · dimensions` of the FSQ.
    Inputs {
        /// What the tokens and FSQ need.
        expected: usize,
        /// What the first layer takes.
        found: usize,
    },
    /// The weight slice's length is not what the widths need.
    WeightCount {
        /// Values the widths need.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A weight is NaN or infinite.
    NotFinite,
}

impl core::fmt::Display for LocatorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LocatorError::Widths => write!(
                f,
                "the layer widths must be 1 to {MAX_WIDTH}, 1 to {MAX_LAYERS} layers, the last of {OUTPUTS} outputs"
            ),
            LocatorError::Inputs { expected, found } => write!(
                f,
                "the first layer takes {found} inputs; two frames of these tokens give {expected}"
            ),
            LocatorError::WeightCount { expected, found } => {
                write!(f, "{found} weights given; the widths need {expected}")
            }
            LocatorError::NotFinite => f.write_str("a weight is NaN or infinite"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LocatorError {}

/// A goal locator over weights `W` (see the module's documentation for the layout).
#[derive(Clone, Debug)]
pub struct GoalLocator<W: AsRef<[f32]>> {
    weights: W,
    widths: heapless::Vec<usize, { MAX_LAYERS + 1 }>,
    tokens: usize,
    fsq: Fsq,
}

impl<W: AsRef<[f32]>> GoalLocator<W> {
    /// A locator for frames of `tokens` tokens of `fsq`, with layer widths `widths` (inputs
    /// first, [`OUTPUTS`] last) and their `weights`; refuses a shape that does not fit.
    pub fn new(
        fsq: Fsq,
        tokens: usize,
        widths: &[usize],
        weights: W,
    ) -> Result<Self, LocatorError> {
        if widths.len() < 2
            || widths.len() > MAX_LAYERS + 1
            || widths.iter().any(|&w| w == 0 || w > MAX_WIDTH)
            || widths.last() != Some(&OUTPUTS)
        {
            return Err(LocatorError::Widths);
        }
        let expected = 2 * tokens * fsq.dims();
        if widths[0] != expected {
            return Err(LocatorError::Inputs {
                expected,
                found: widths[0],
            });
        }
        let need: usize = widths.windows(2).map(|p| p[1] * (p[0] + 1)).sum();
        let w = weights.as_ref();
        if w.len() != need {
            return Err(LocatorError::WeightCount {
                expected: need,
                found: w.len(),
            });
        }
        if w.iter().any(|x| !x.is_finite()) {
            return Err(LocatorError::NotFinite);
        }
        let mut v = heapless::Vec::new();
        for &x in widths {
            // At most MAX_LAYERS + 1 widths, checked above.
            let _ = v.push(x);
        }
        Ok(Self {
            weights,
            widths: v,
            tokens,
            fsq,
        })
    }

    /// Tokens per frame.
    pub fn tokens(&self) -> usize {
        self.tokens
    }

    /// Layer widths, inputs first.
    pub fn widths(&self) -> &[usize] {
        &self.widths
    }

    /// The network's 4 outputs `(x, y, cos ψ, sin ψ)` for frames `now` and `goal` (ids of
    /// `tokens` tokens each); refuses a frame of another length or a token outside the
    /// codebook.
    pub fn outputs(&self, now: &[u16], goal: &[u16]) -> Result<[f32; OUTPUTS], FsqError> {
        let mut a = [0.0f32; MAX_WIDTH];
        let mut b = [0.0f32; MAX_WIDTH];
        let d = self.fsq.dims();
        for frame in [now, goal] {
            if frame.len() != self.tokens {
                return Err(FsqError::LengthMismatch {
                    expected: self.tokens,
                    found: frame.len(),
                });
            }
        }
        for (f, frame) in [now, goal].into_iter().enumerate() {
            for (t, &id) in frame.iter().enumerate() {
                let digits = self.fsq.digits(id)?;
                for (k, (&digit, &level)) in digits.iter().zip(self.fsq.levels()).enumerate() {
                    let code = f32::from(digit) * 2.0 / f32::from(level - 1) - 1.0;
                    a[(f * self.tokens + t) * d + k] = code;
                }
            }
        }
        let w = self.weights.as_ref();
        let mut at = 0;
        let layers = self.widths.len() - 1;
        for l in 0..layers {
            let (n_in, n_out) = (self.widths[l], self.widths[l + 1]);
            let (mat, rest) = w[at..].split_at(n_out * n_in);
            let bias = &rest[..n_out];
            for o in 0..n_out {
                let row = &mat[o * n_in..(o + 1) * n_in];
                let mut s = bias[o];
                for (x, wi) in a[..n_in].iter().zip(row) {
                    s += x * wi;
                }
                b[o] = if l + 1 < layers { s.max(0.0) } else { s };
            }
            at += n_out * (n_in + 1);
            core::mem::swap(&mut a, &mut b);
        }
        Ok([a[0], a[1], a[2], a[3]])
    }

    /// Where the goal lies from `now`: `(dx_m, dy_m, dyaw_rad)` in the robot frame, the
    /// heading `atan2(sin ψ, cos ψ)` in `(−π, π]`.
    pub fn locate(&self, now: &[u16], goal: &[u16]) -> Result<Action, FsqError> {
        let [x, y, c, s] = self.outputs(now, goal)?;
        Ok(Action::new(x, y, libm::atan2f(s, c)))
    }
}

/// The pose cost of ending at `end` when the goal is at `goal` (both in one robot frame):
/// `‖Δposition‖ + 0.5 m/rad · |Δyaw|`, the yaw difference wrapped to `[−π, π]`.
pub fn pose_cost(end: Action, goal: Action) -> f32 {
    let dyaw = end.dyaw_rad - goal.dyaw_rad;
    let wrapped = libm::atan2f(libm::sinf(dyaw), libm::cosf(dyaw));
    libm::hypotf(end.dx_m - goal.dx_m, end.dy_m - goal.dy_m) + 0.5 * libm::fabsf(wrapped)
}

/// Grid points per parameter component of [`best_towards`]: 16 × 9 × 17.
pub const GRID: [usize; 3] = [16, 9, 17];

/// The parameter vector within `bounds` whose end pose (`end_of`) is cheapest against
/// `goal` by [`pose_cost`], searched on a grid of [`GRID`] points per component (both bounds
/// included; 2,448 end poses, no allocation).
pub fn best_towards(
    goal: Action,
    bounds: ActionBounds,
    end_of: impl Fn(Action) -> Action,
) -> Action {
    let lo = bounds.min.to_array();
    let hi = bounds.max.to_array();
    let at = |c: usize, i: usize| {
        if GRID[c] < 2 {
            0.5 * (lo[c] + hi[c])
        } else {
            lo[c] + (hi[c] - lo[c]) * i as f32 / (GRID[c] - 1) as f32
        }
    };
    let mut best = (f32::INFINITY, Action::STOP);
    for i in 0..GRID[0] {
        for j in 0..GRID[1] {
            for k in 0..GRID[2] {
                let p = Action::new(at(0, i), at(1, j), at(2, k));
                let c = pose_cost(end_of(p), goal);
                if c < best.0 {
                    best = (c, p);
                }
            }
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fsq() -> Fsq {
        Fsq::new(&[8, 8, 8, 5, 5, 5]).unwrap()
    }

    /// A 1-token locator whose one layer maps features straight to outputs.
    fn linear(weights: &[f32]) -> GoalLocator<&[f32]> {
        GoalLocator::new(fsq(), 1, &[12, 4], weights).unwrap()
    }

    #[test]
    fn a_linear_locator_reads_the_codes_of_both_frames() {
        // Output 0 copies the now frame's first code, output 1 the goal's first code, the
        // cosine is 1 and the sine the goal's second code, biases 0.
        let mut w = [0.0f32; 12 * 4 + 4];
        w[0] = 1.0; // output 0: the now frame's first code
        w[12 + 6] = 1.0; // output 1: the goal frame's first code
        w[3 * 12 + 7] = 1.0; // output 3: the goal frame's second code
        w[4 * 12 + 2] = 1.0; // output 2: a bias of 1
        let loc = linear(&w);
        let f = fsq();
        // Digit 0 of id 7 is 7 (code 1), of id 0 is 0 (code -1); digit 1 of id 8 * 4 is 4.
        let out = loc
            .outputs(&[7], &[f.index_from_digits(&[0, 4, 0, 0, 0, 0]).unwrap()])
            .unwrap();
        assert_eq!(out[0], 1.0);
        assert_eq!(out[1], -1.0);
        assert_eq!(out[2], 1.0);
        assert!((out[3] - (4.0 * 2.0 / 7.0 - 1.0)).abs() < 1e-6);
        let a = loc.locate(&[7], &[0]).unwrap();
        assert!((a.dyaw_rad - libm::atan2f(-1.0, 1.0)).abs() < 1e-6);
    }

    #[test]
    fn hidden_layers_apply_a_relu() {
        // 12 -> 1 -> 4: the hidden unit is -(first code of now), then copied to output 0.
        let mut w = [0.0f32; 12 + 1 + 4 + 4];
        w[0] = -1.0;
        w[13] = 1.0;
        let loc = GoalLocator::new(fsq(), 1, &[12, 1, 4], &w[..]).unwrap();
        assert_eq!(loc.outputs(&[0], &[0]).unwrap()[0], 1.0); // code -1 -> relu(1)
        assert_eq!(loc.outputs(&[7], &[0]).unwrap()[0], 0.0); // code 1 -> relu(-1)
    }

    #[test]
    fn bad_shapes_and_inputs_are_refused() {
        let w = [0.0f32; 52];
        let f = fsq();
        assert_eq!(
            GoalLocator::new(f, 1, &[12, 3], &w[..]).unwrap_err(),
            LocatorError::Widths
        );
        assert_eq!(
            GoalLocator::new(f, 2, &[12, 4], &w[..]).unwrap_err(),
            LocatorError::Inputs {
                expected: 24,
                found: 12
            }
        );
        assert_eq!(
            GoalLocator::new(f, 1, &[12, 4], &w[..51]).unwrap_err(),
            LocatorError::WeightCount {
                expected: 52,
                found: 51
            }
        );
        let mut nan = w;
        nan[3] = f32::NAN;
        assert_eq!(
            GoalLocator::new(f, 1, &[12, 4], &nan[..]).unwrap_err(),
            LocatorError::NotFinite
        );
        let loc = linear(&w);
        assert!(loc.outputs(&[64_000], &[0]).is_err());
        assert!(loc.outputs(&[0, 0], &[0]).is_err());
    }

    #[test]
    fn the_best_arc_turns_towards_a_goal_behind_and_drives_to_one_ahead() {
        let b = ActionBounds {
            min: Action::new(-0.5, -0.5, -1.0),
            max: Action::new(1.0, 0.5, 1.0),
        };
        let arc = |p: Action| {
            let s = Action::new(p.dx_m / 2.0, p.dy_m / 2.0, p.dyaw_rad / 2.0);
            s.then(s)
        };
        let ahead = best_towards(Action::new(2.0, 0.0, 0.0), b, arc);
        assert_eq!(ahead.dx_m, 1.0);
        assert!(ahead.dyaw_rad.abs() < 0.07);
        let left = best_towards(Action::new(0.0, 0.0, 2.5), b, arc);
        assert_eq!(left.dyaw_rad, 1.0);
        let right = best_towards(Action::new(0.0, 0.0, -2.5), b, arc);
        assert_eq!(right.dyaw_rad, -1.0);
    }

    #[test]
    fn the_pose_cost_wraps_the_heading() {
        let c = pose_cost(Action::new(0.0, 0.0, 3.1), Action::new(0.0, 0.0, -3.1));
        assert!(c < 0.05, "{c}");
    }
}
