//! A goal locator that reads the camera's pixels instead of the tokens, for the decomposition:
//! how many of the goal locator's lost episodes the 8-token code loses, and how many the image
//! itself. `plan8-sim eval --locator oracle --locator-pixels FILE` answers the oracle's
//! readings with FILE, a CNN on the newest rendered frame and the goal's
//! (`docs/experiments/locator-probes/pixel_locator.py` trains and exports one), instead of the
//! true poses. A deployed planner never sees those frames: this is an attribution row, not a
//! planner.
//!
//! The file's contract: inputs `now` and `goal`, u8 `[1, H, W, 3]` (the camera's RGB frames,
//! rows top first), output `pose` f32 `[1, 4]` = (x m ahead, y m left, cos ψ, sin ψ) of the
//! goal's camera pose in the robot frame of `now`, as the token locator's.

use std::path::{Path, PathBuf};

use plan8_core::action::Action;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::format_err;

use crate::error::{Result, SimError};

/// A pixel goal locator's ONNX file, planned by tract for one pair of `H × W` frames.
#[derive(Debug)]
pub struct PixelLocator {
    plan: std::sync::Arc<TypedSimplePlan>,
    width: usize,
    height: usize,
    path: PathBuf,
}

impl PixelLocator {
    /// Loads `path` for frames of `width × height` pixels; refuses a file that does not parse,
    /// does not take two such frames or does not give four outputs.
    pub fn load(path: &Path, width: usize, height: usize) -> Result<Self> {
        let bad = |why: String| {
            SimError::Model(format!(
                "pixel locator {}: {why} (expected now, goal u8 [1,{height},{width},3] -> pose f32 [1,4])",
                path.display()
            ))
        };
        let fact = || InferenceFact::dt_shape(u8::datum_type(), tvec!(1, height, width, 3));
        let plan = tract_onnx::onnx()
            .model_for_path(path)
            .and_then(|m| m.with_input_fact(0, fact()))
            .and_then(|m| m.with_input_fact(1, fact()))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| bad(format!("{e:#}")))?;
        let me = Self {
            plan,
            width,
            height,
            path: path.to_path_buf(),
        };
        let blank = vec![0u8; width * height * 3];
        let out = me
            .outputs(&blank, &blank)
            .map_err(|e| bad(format!("{e:#}")))?;
        if out.len() != 4 {
            return Err(bad(format!("it gives {} outputs", out.len())));
        }
        Ok(me)
    }

    /// The file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn outputs(&self, now: &[u8], goal: &[u8]) -> TractResult<Vec<f32>> {
        let shape = [1, self.height, self.width, 3];
        let now = Tensor::from_shape(&shape, now)?;
        let goal = Tensor::from_shape(&shape, goal)?;
        let out = self.plan.run(tvec!(now.into(), goal.into()))?;
        let pose = out
            .first()
            .ok_or_else(|| format_err!("no output"))?
            .to_plain_array_view::<f32>()?;
        Ok(pose.iter().copied().collect())
    }

    /// Where the goal lies from the frame `now`, given the goal's frame `goal` (both RGB,
    /// `H × W × 3` bytes): `(dx_m, dy_m, dyaw_rad)`; `None` for frames of another size or a
    /// reading that is not finite.
    pub fn locate(&self, now: &[u8], goal: &[u8]) -> Option<Action> {
        let n = self.width * self.height * 3;
        if now.len() != n || goal.len() != n {
            return None;
        }
        let o = self.outputs(now, goal).ok()?;
        let a = Action::new(o[0], o[1], libm::atan2f(o[3], o[2]));
        a.is_finite().then_some(a)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A pixel locator made for tests: pose = (2 · mean(now) / 255, −mean(goal) / 255,
    /// cos 0.5, sin 0.5), the means over all bytes.
    pub(crate) fn mean_fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pixel_locator_mean.onnx")
    }

    #[test]
    fn reads_the_files_pose_and_refuses_frames_of_another_size() {
        let px = PixelLocator::load(&mean_fixture(), 64, 64).unwrap();
        let (white, black) = (vec![255u8; 64 * 64 * 3], vec![0u8; 64 * 64 * 3]);
        let a = px.locate(&black, &white).unwrap();
        assert!(a.dx_m.abs() < 1e-5 && (a.dy_m + 1.0).abs() < 1e-5, "{a:?}");
        assert!((a.dyaw_rad - 0.5).abs() < 1e-5, "{a:?}");
        let a = px.locate(&white, &black).unwrap();
        assert!((a.dx_m - 2.0).abs() < 1e-5 && a.dy_m.abs() < 1e-5, "{a:?}");
        assert_eq!(px.locate(&white[..100], &black), None);
        assert_eq!(px.locate(&white, &[]), None);
    }

    #[test]
    fn a_file_that_is_no_pixel_locator_is_refused_with_its_name() {
        let not_onnx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/evo_vectors.json");
        let e = PixelLocator::load(&not_onnx, 64, 64)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("pixel locator") && e.contains("evo_vectors.json"),
            "{e}"
        );
        let missing = Path::new("no/such/locator.onnx");
        assert!(PixelLocator::load(missing, 64, 64).is_err());
    }
}
