//! Trajectory metrics of the NWM evaluation protocol.
//!
//! - **ATE** (absolute trajectory error): RMSE over the poses of `‖p̂_i − p_i‖`, translation
//!   only, no alignment.
//! - **RPE** (relative pose error): RMSE over consecutive pairs of `‖Δp̂_i − Δp_i‖` with
//!   `Δp_i = p_{i+1} − p_i` (delta = 1 step), translation only, in the world frame.
//!
//! Closed-loop success (the final pose within tolerance of the goal) is part of the task, in
//! [`crate::episode`].
//!
//! ATE and RPE are computed in `f64` and agree with the Python `evo` package
//! (`evo.main_ape.ape` / `evo.main_rpe.rpe`, `PoseRelation.translation_part`, no alignment,
//! delta 1 frame) to 1e-6 on positions with identity orientations (see
//! `scripts/evo/make_vectors.py` and `tests/metrics_evo.rs`). Note that evo expresses the
//! relative error in the frame of the reference pose; for translation-only inputs (or when the
//! estimate has the same headings as the reference) that is the same as the world-frame
//! definition used here.

use crate::error::{Result, SimError};
use crate::world::Pose;

/// A 2-D position in metres (`[x, y]`).
pub type Position = [f64; 2];

/// The positions of `poses`, widened to `f64`.
pub fn positions(poses: &[Pose]) -> Vec<Position> {
    poses
        .iter()
        .map(|p| [f64::from(p.x_m), f64::from(p.y_m)])
        .collect()
}

fn check(
    metric: &'static str,
    estimate: &[Position],
    truth: &[Position],
    needed: usize,
) -> Result<()> {
    if estimate.len() != truth.len() {
        return Err(SimError::ShapeMismatch {
            what: metric,
            expected: format!("{} estimated poses (as many as ground truth)", truth.len()),
            found: format!("{}", estimate.len()),
        });
    }
    if truth.len() < needed {
        return Err(SimError::TooFewPoses {
            metric,
            needed,
            found: truth.len(),
        });
    }
    for (index, (e, t)) in estimate.iter().zip(truth).enumerate() {
        if !(e.iter().chain(t).all(|v| v.is_finite())) {
            return Err(SimError::NonFiniteInput { metric, index });
        }
    }
    Ok(())
}

fn rmse(squared: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = squared.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// Absolute trajectory error in metres: RMSE of the position errors. Needs at least one pose
/// and equally long inputs.
pub fn ate_m(estimate: &[Position], truth: &[Position]) -> Result<f64> {
    check("ATE", estimate, truth, 1)?;
    Ok(rmse(estimate.iter().zip(truth).map(|(e, t)| {
        let (dx, dy) = (e[0] - t[0], e[1] - t[1]);
        dx * dx + dy * dy
    })))
}

/// Relative pose error in metres: RMSE over consecutive pairs of the difference between the
/// estimated and the true one-step displacement. Needs at least two poses and equally long
/// inputs.
pub fn rpe_m(estimate: &[Position], truth: &[Position]) -> Result<f64> {
    check("RPE", estimate, truth, 2)?;
    Ok(rmse(estimate.windows(2).zip(truth.windows(2)).map(
        |(e, t)| {
            let dx = (e[1][0] - e[0][0]) - (t[1][0] - t[0][0]);
            let dy = (e[1][1] - e[0][1]) - (t[1][1] - t[0][1]);
            dx * dx + dy * dy
        },
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_trajectories_have_zero_ate_and_rpe() {
        let t = [[0.0, 0.0], [1.0, 0.5], [2.0, 2.0], [-3.0, 1.0]];
        assert_eq!(ate_m(&t, &t).unwrap(), 0.0);
        assert_eq!(rpe_m(&t, &t).unwrap(), 0.0);
    }

    #[test]
    fn a_constant_offset_shows_in_ate_but_not_in_rpe() {
        let t = [[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]];
        let e: Vec<Position> = t.iter().map(|p| [p[0] + 3.0, p[1] - 4.0]).collect();
        assert!((ate_m(&e, &t).unwrap() - 5.0).abs() < 1e-12);
        assert!(rpe_m(&e, &t).unwrap().abs() < 1e-12);
    }

    #[test]
    fn ate_of_known_errors_is_their_rms() {
        let t = [[0.0, 0.0], [0.0, 0.0]];
        let e = [[3.0, 4.0], [0.0, 0.0]];
        assert!((ate_m(&e, &t).unwrap() - (12.5f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn mismatched_lengths_short_inputs_and_nan_are_errors() {
        let t = [[0.0, 0.0], [1.0, 0.0]];
        assert!(matches!(
            ate_m(&t[..1], &t),
            Err(SimError::ShapeMismatch { .. })
        ));
        assert!(matches!(ate_m(&[], &[]), Err(SimError::TooFewPoses { .. })));
        assert!(matches!(
            rpe_m(&t[..1], &t[..1]),
            Err(SimError::TooFewPoses { .. })
        ));
        let bad = [[0.0, f64::NAN], [1.0, 0.0]];
        assert!(matches!(
            rpe_m(&bad, &t),
            Err(SimError::NonFiniteInput { index: 0, .. })
        ));
    }
}
