//! An oracle goal locator, for the decomposition: the planner node's search is centred on where
//! the goal truly lies (optionally with Gaussian noise) instead of where the goal locator reads
//! it from the tokens ([`plan8_core::locate`]), and everything else — the goal memory, the scan,
//! the world model's ranking — runs as deployed. `plan8-sim eval --locator oracle
//! [--locator-noise M]`.
//!
//! The camera publishes the pose it renders each observation at and the episode's goal pose
//! into a [`PoseTap`]; [`OracleLocated`] wraps the planner's world model and answers
//! [`WorldModel::locate_goal`] from the tap. Lockstep only: there the node plans in the
//! camera's thread while the camera waits for the reply, so the tap holds the pose of the very
//! observation being planned from.
//!
//! The camera also publishes the frames it rendered there, so that the oracle's readings can
//! come from a locator on pixels instead ([`OracleLocated::with_pixels`],
//! [`crate::eval::pixel_locator`]; `--locator-pixels FILE`).

use std::sync::{Arc, Mutex};

use plan8_core::WorldModel;
use plan8_core::action::Action;
use plan8_core::rng::{Rng, mix64};
use plan8_core::world_model::HeadKind;

use crate::eval::pixel_locator::PixelLocator;
use crate::world::Pose;

/// The poses an oracle locator reads: the newest observation's and the goal's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TappedPoses {
    /// Where the camera rendered its newest observation.
    pub robot: Option<Pose>,
    /// The current episode's goal pose.
    pub goal: Option<Pose>,
}

/// The camera's frames at those poses (RGB bytes; empty until recorded), for a pixel locator.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TappedViews {
    /// The newest observation's frame.
    pub robot: Vec<u8>,
    /// The current episode's goal frame.
    pub goal: Vec<u8>,
}

#[derive(Debug, Default)]
struct Tapped {
    poses: TappedPoses,
    views: TappedViews,
}

/// The camera's true poses (and the frames it rendered there), shared with an
/// [`OracleLocated`] world model.
#[derive(Clone, Debug, Default)]
pub struct PoseTap(Arc<Mutex<Tapped>>);

impl PoseTap {
    /// A tap that holds no pose yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records the pose of the observation about to be sent.
    pub fn set_robot(&self, pose: Pose) {
        if let Ok(mut p) = self.0.lock() {
            p.poses.robot = Some(pose);
        }
    }

    /// Records a new episode's goal pose.
    pub fn set_goal(&self, pose: Pose) {
        if let Ok(mut p) = self.0.lock() {
            p.poses.goal = Some(pose);
        }
    }

    /// Records the frame of the observation about to be sent (with [`PoseTap::set_robot`]).
    pub fn set_robot_view(&self, rgb: &[u8]) {
        if let Ok(mut p) = self.0.lock() {
            p.views.robot.clear();
            p.views.robot.extend_from_slice(rgb);
        }
    }

    /// Records a new episode's goal frame (with [`PoseTap::set_goal`]).
    pub fn set_goal_view(&self, rgb: &[u8]) {
        if let Ok(mut p) = self.0.lock() {
            p.views.goal.clear();
            p.views.goal.extend_from_slice(rgb);
        }
    }

    /// The poses recorded last (none where the lock was poisoned).
    pub fn poses(&self) -> TappedPoses {
        self.0.lock().map(|p| p.poses).unwrap_or_default()
    }

    /// The frames recorded last (empty where the lock was poisoned).
    pub fn views(&self) -> TappedViews {
        self.0.lock().map(|p| p.views.clone()).unwrap_or_default()
    }
}

/// Which of a goal's readings the oracle answers; `inner`'s own locator answers the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OracleReadings {
    /// Every reading.
    All,
    /// The readings of the goal's first view (the one the goal memory remembers, at the
    /// scan's first turn or the first plan): those at the robot's pose of the goal's first
    /// reading.
    FirstView,
    /// Every reading but those of the goal's first view.
    LaterViews,
}

/// A world model that predicts as `inner` does and locates the goal from the camera's true
/// poses: `(dx, dy)` of the goal's pose in the frame of the newest observation's, each plus a
/// Gaussian error of standard deviation `noise_m`, and the heading difference exactly. The
/// error of a reading is a function of the two poses alone, so a run repeats. With
/// [`OracleReadings::FirstView`] or [`OracleReadings::LaterViews`], `inner`'s locator
/// answers the other readings.
#[derive(Debug)]
pub struct OracleLocated<M> {
    inner: M,
    tap: PoseTap,
    noise_m: f32,
    readings: OracleReadings,
    /// The goal of the last reading and the robot's pose at that goal's first reading.
    first: Mutex<Option<(Pose, Pose)>>,
    /// Answers the oracle's readings from the tap's frames instead of its poses.
    pixels: Option<PixelLocator>,
}

impl<M> OracleLocated<M> {
    /// `inner`, located from `tap` with an error of `noise_m` metres per component
    /// (non-negative and finite, else 0), for every reading.
    pub fn new(inner: M, tap: PoseTap, noise_m: f32) -> Self {
        Self::for_readings(inner, tap, noise_m, OracleReadings::All)
    }

    /// As [`OracleLocated::new`], answering only `readings`.
    pub fn for_readings(inner: M, tap: PoseTap, noise_m: f32, readings: OracleReadings) -> Self {
        let noise_m = if noise_m.is_finite() && noise_m > 0.0 {
            noise_m
        } else {
            0.0
        };
        Self {
            inner,
            tap,
            noise_m,
            readings,
            first: Mutex::new(None),
            pixels: None,
        }
    }

    /// The oracle's readings answered by `pixels`, when given, on the tap's frames (the newest
    /// observation's and the goal's) instead of the true poses; the noise is not added.
    pub fn with_pixels(mut self, pixels: Option<PixelLocator>) -> Self {
        self.pixels = pixels;
        self
    }

    /// Whether a reading at `robot` for `goal` is of the goal's first view (and records the
    /// first view of a new goal).
    fn at_first_view(&self, robot: Pose, goal: Pose) -> bool {
        let Ok(mut first) = self.first.lock() else {
            return false;
        };
        match *first {
            Some((g, r)) if g == goal => r == robot,
            _ => {
                *first = Some((goal, robot));
                true
            }
        }
    }

    /// The reading for these poses: the goal in the robot's frame, plus the error.
    pub fn reading(&self, robot: Pose, goal: Pose) -> Action {
        let rel = goal.relative_to(robot);
        let (mut dx, mut dy) = (rel.x_m, rel.y_m);
        if self.noise_m > 0.0 {
            let bits = [
                robot.x_m,
                robot.y_m,
                robot.yaw_rad,
                goal.x_m,
                goal.y_m,
                goal.yaw_rad,
            ]
            .iter()
            .fold(0x9e37_79b9_7f4a_7c15u64, |h, v| {
                mix64(h ^ u64::from(v.to_bits()))
            });
            let mut rng = Rng::new(bits);
            dx += self.noise_m * rng.gaussian();
            dy += self.noise_m * rng.gaussian();
        }
        Action::new(dx, dy, rel.yaw_rad)
    }
}

impl<M: WorldModel> WorldModel for OracleLocated<M> {
    type Error = M::Error;

    fn tokens(&self) -> usize {
        self.inner.tokens()
    }
    fn history_len(&self) -> usize {
        self.inner.history_len()
    }
    fn head(&self) -> HeadKind {
        self.inner.head()
    }
    fn goal_in_history(&self) -> bool {
        self.inner.goal_in_history()
    }
    /// The true goal from the tap's poses (with the configured error) for the readings the
    /// oracle answers, `inner`'s for the others; `None` before the camera has recorded both
    /// poses.
    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        let p = self.tap.poses();
        let (robot, goal_pose) = (p.robot?, p.goal?);
        let first = self.at_first_view(robot, goal_pose);
        let oracle = match self.readings {
            OracleReadings::All => true,
            OracleReadings::FirstView => first,
            OracleReadings::LaterViews => !first,
        };
        if let (true, Some(px)) = (oracle, &self.pixels) {
            let v = self.tap.views();
            px.locate(&v.robot, &v.goal)
        } else if oracle {
            Some(self.reading(robot, goal_pose))
        } else {
            self.inner.locate_goal(now, goal)
        }
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error> {
        self.inner.set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.inner.predict(targets, logits)
    }
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.inner.predict_masked(targets, logits)
    }
    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        self.inner.for_each_chunk(rows, work)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world model that predicts nothing and whose own locator says `self.0`.
    struct Fake(Option<Action>);

    impl WorldModel for Fake {
        type Error = ();
        fn tokens(&self) -> usize {
            8
        }
        fn history_len(&self) -> usize {
            4
        }
        fn head(&self) -> HeadKind {
            HeadKind::Factorized
        }
        fn locate_goal(&self, _: &[u16], _: &[u16]) -> Option<Action> {
            self.0
        }
        fn set_context(&mut self, _: &[u16], _: &[Action]) -> Result<(), ()> {
            Ok(())
        }
        fn predict(&mut self, _: &[u16], _: &mut [f32]) -> Result<(), ()> {
            Ok(())
        }
    }

    /// No locator of its own.
    const BLIND: Fake = Fake(None);

    fn pose(x_m: f32, y_m: f32, yaw_rad: f32) -> Pose {
        Pose { x_m, y_m, yaw_rad }
    }

    #[test]
    fn reads_the_goal_in_the_frame_of_the_newest_observation_once_both_poses_are_tapped() {
        let tap = PoseTap::new();
        let m = OracleLocated::new(BLIND, tap.clone(), 0.0);
        assert_eq!(m.locate_goal(&[0; 8], &[0; 8]), None);
        tap.set_goal(pose(1.0, 2.0, 0.5));
        assert_eq!(m.locate_goal(&[0; 8], &[0; 8]), None);
        // Facing +y from (1, 0): the goal is 2 m ahead, turned 0.5 − π/2.
        tap.set_robot(pose(1.0, 0.0, core::f32::consts::FRAC_PI_2));
        let a = m.locate_goal(&[0; 8], &[0; 8]).unwrap();
        assert!((a.dx_m - 2.0).abs() < 1e-5 && a.dy_m.abs() < 1e-5, "{a:?}");
        assert!((a.dyaw_rad - (0.5 - core::f32::consts::FRAC_PI_2)).abs() < 1e-5);
    }

    #[test]
    fn with_a_pixel_locator_the_oracles_readings_come_from_the_tapped_frames() {
        let px =
            PixelLocator::load(&crate::eval::pixel_locator::tests::mean_fixture(), 64, 64).unwrap();
        let tap = PoseTap::new();
        let m = OracleLocated::new(BLIND, tap.clone(), 0.0).with_pixels(Some(px));
        tap.set_goal(pose(5.0, 0.0, 0.0));
        tap.set_robot(pose(0.0, 0.0, 0.0));
        // No frames yet: the pixel locator refuses frames of the wrong size.
        assert_eq!(m.locate_goal(&[0; 8], &[0; 8]), None);
        tap.set_robot_view(&[255; 64 * 64 * 3]);
        tap.set_goal_view(&[0; 64 * 64 * 3]);
        // The fixture says (2 · mean(now) / 255, −mean(goal) / 255, 0.5 rad), not the true
        // (5, 0, 0).
        let a = m.locate_goal(&[0; 8], &[0; 8]).unwrap();
        assert!((a.dx_m - 2.0).abs() < 1e-5 && a.dy_m.abs() < 1e-5, "{a:?}");
        assert!((a.dyaw_rad - 0.5).abs() < 1e-5, "{a:?}");
    }

    #[test]
    fn the_first_views_readings_and_the_later_ones_go_to_the_oracle_or_the_model_as_asked() {
        let ids = [0u16; 8];
        // Which readings of (goal A: views 0, 0, 1; goal B: views 1, 2) are the oracle's.
        let oracle_answered = |readings| {
            let tap = PoseTap::new();
            let m = OracleLocated::for_readings(
                Fake(Some(Action::new(9.0, 9.0, 0.0))),
                tap.clone(),
                0.0,
                readings,
            );
            let mut said = Vec::new();
            for (goal, robot) in [(5.0, 0.0), (5.0, 0.0), (5.0, 1.0), (7.0, 1.0), (7.0, 2.0)] {
                tap.set_goal(pose(goal, 0.0, 0.0));
                tap.set_robot(pose(robot, 0.0, 0.0));
                said.push(m.locate_goal(&ids, &ids).unwrap().dx_m != 9.0);
            }
            said
        };
        assert_eq!(oracle_answered(OracleReadings::All), [true; 5]);
        assert_eq!(
            oracle_answered(OracleReadings::FirstView),
            [true, true, false, true, false]
        );
        assert_eq!(
            oracle_answered(OracleReadings::LaterViews),
            [false, false, true, false, true]
        );
    }

    #[test]
    fn noise_moves_the_position_by_about_its_deviation_the_same_for_the_same_poses() {
        let tap = PoseTap::new();
        let exact = OracleLocated::new(BLIND, tap.clone(), 0.0);
        let noisy = OracleLocated::new(BLIND, tap.clone(), 0.3);
        let goal = pose(2.0, -1.0, 0.2);
        let mut sq = 0.0f64;
        let n: u16 = 2000;
        for i in 0..n {
            let robot = pose(f32::from(i) * 0.01, 0.5, 0.1);
            let (a, b) = (exact.reading(robot, goal), noisy.reading(robot, goal));
            assert_eq!(b, noisy.reading(robot, goal), "a reading repeats");
            assert_eq!(a.dyaw_rad, b.dyaw_rad, "the heading is exact");
            sq += f64::from((b.dx_m - a.dx_m).powi(2) + (b.dy_m - a.dy_m).powi(2));
        }
        let per_component = (sq / (2.0 * f64::from(n))).sqrt();
        assert!((per_component - 0.3).abs() < 0.03, "{per_component}");
        assert_eq!(OracleLocated::new(BLIND, tap, f32::NAN).noise_m, 0.0);
    }
}
