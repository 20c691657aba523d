//! Exploration datasets on disk, readable from Python with numpy alone.
//!
//! # Format (version [`FORMAT_VERSION`])
//!
//! ```text
//! <dir>/manifest.json                      format name and version, world seeds, resolution,
//!                                          dt, units, conventions, the trajectory list, and the
//!                                          explorer's mode mix when it is not the default
//! <dir>/trajectories/<id>/frames.npy       uint8   (T, H, W, 3)  RGB, row-major, top row first
//! <dir>/trajectories/<id>/poses.npy        float32 (T, 3)        x_m, y_m, yaw_rad (world frame)
//! <dir>/trajectories/<id>/actions.npy      float32 (T-1, 3)      dx_m, dy_m, dyaw_rad
//! ```
//!
//! With goal views (`goal_view_steps` K > 0, recorded in the manifest), each trajectory also has
//! ([`record::GoalViews`]: from pose `i`, an explorer of its own drives 1..=K steps):
//!
//! ```text
//! <dir>/trajectories/<id>/goal_frames.npy  uint8   (T, H, W, 3)  the view reached from pose i
//! <dir>/trajectories/<id>/goal_poses.npy   float32 (T, 3)        where it was taken
//! <dir>/trajectories/<id>/goal_steps.npy   uint32  (T,)          how many steps away
//! ```
//!
//! With near views as well (`near_view_radius_m` R > 0, recorded in the manifest; needs goal
//! views), ([`record::NearViews`]: a view drawn within R of each goal view's position):
//!
//! ```text
//! <dir>/trajectories/<id>/near_frames.npy  uint8   (T, H, W, 3)  the view near goal view i
//! <dir>/trajectories/<id>/near_poses.npy   float32 (T, 3)        where it was taken
//! ```
//!
//! `<id>` is `w<seed, 7 digits>_t<index, 3 digits>`, e.g. `w0000042_t001`. Frame `i` is the
//! camera image at pose `i`; action `i` is the command executed between pose `i` and pose
//! `i + 1` (0.25 s), in the robot frame at pose `i` (dx forward, dy left, dyaw counter-
//! clockwise), already clamped to the robot's bounds. When the robot was stopped by an obstacle
//! the pose moved less than the action says: the poses are the truth. The `.npy` files are
//! NumPy format with little-endian dtypes (`|u1`, `<f4`), C order. In Python:
//!
//! ```python
//! import json, numpy as np
//! m = json.load(open("manifest.json"))
//! t = m["trajectories"][0]
//! frames = np.load(f"{t['path']}/frames.npy")   # (T, H, W, 3) uint8
//! ```
//!
//! Everything is deterministic: the same configuration writes byte-identical files, whatever
//! the number of threads. The manifest contains no timestamps or host names.

pub mod manifest;
pub mod npy;
pub mod record;

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use manifest::manifest_for;
pub use manifest::{
    CameraInfo, Conventions, Manifest, Resolution, SeedRange, TrajectoryEntry, read_manifest,
};
pub use npy::{
    read_trajectory, read_trajectory_motion, write_goal_views, write_near_views, write_trajectory,
};
pub use record::{
    GoalViews, Motion, NEAR_VIEW_YAW_RAD, NearViews, Trajectory, record_goal_views, record_motion,
    record_motion_with, record_near_views, record_trajectory, record_trajectory_with,
};

use crate::error::{Result, SimError};
use crate::explore::ModeMix;
use crate::render::{CameraConfig, Renderer};
use crate::world::World;

/// Name in the manifest's `format` field.
pub const FORMAT_NAME: &str = "plan8-sim-dataset";
/// Version of the on-disk format; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 1;
/// File name of the manifest.
pub const MANIFEST_FILE: &str = "manifest.json";

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetConfig {
    /// World seeds, end exclusive.
    pub seeds: Range<u64>,
    /// Trajectories recorded in each world (each from its own random start).
    pub trajectories_per_world: u32,
    /// Frames per trajectory, `T >= 2` (so `T - 1` actions).
    pub frames_per_trajectory: u32,
    /// Camera used for the frames.
    pub camera: CameraConfig,
    /// Worker threads (worlds are distributed over them; output does not depend on it).
    pub threads: usize,
    /// How often the explorer picks each mode (the default records the shipped models' data).
    pub mode_mix: ModeMix,
    /// K > 0: also record each pose's goal view, 1..=K explorer steps away
    /// ([`record_goal_views`]); 0: none.
    pub goal_view_steps: u32,
    /// R > 0: also record a view near each goal view, within R metres of it
    /// ([`record_near_views`]; needs goal views); 0: none.
    pub near_view_radius_m: f32,
}

impl DatasetConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<()> {
        self.camera.validate()?;
        let bad = |m: String| Err(SimError::InvalidConfig(m));
        if self.seeds.is_empty() {
            return bad(format!(
                "seed range must not be empty, got {}..{}",
                self.seeds.start, self.seeds.end
            ));
        }
        if self.trajectories_per_world == 0 || self.trajectories_per_world > 1000 {
            return bad(format!(
                "trajectories per world must be in 1..=1000, got {}",
                self.trajectories_per_world
            ));
        }
        if self.frames_per_trajectory < 2 {
            return bad(format!(
                "frames per trajectory must be at least 2, got {}",
                self.frames_per_trajectory
            ));
        }
        if self.threads == 0 {
            return bad("threads must be at least 1, got 0".to_string());
        }
        if self.goal_view_steps > 1000 {
            return bad(format!(
                "goal view steps must be in 0..=1000, got {}",
                self.goal_view_steps
            ));
        }
        record::check_near_view_radius(self.near_view_radius_m)?;
        if self.near_view_radius_m > 0.0 && self.goal_view_steps == 0 {
            return bad("near views need goal views (goal view steps > 0)".to_string());
        }
        Ok(())
    }

    /// Total number of frames the dataset will hold.
    pub fn total_frames(&self) -> u64 {
        (self.seeds.end.saturating_sub(self.seeds.start))
            .saturating_mul(u64::from(self.trajectories_per_world))
            .saturating_mul(u64::from(self.frames_per_trajectory))
    }
}

/// Generates the dataset of `config` into `dir` (created if needed; existing files of the same
/// names are overwritten) and returns its manifest. `progress` is called with the number of
/// frames finished since its last call, from any worker thread.
pub fn write_dataset(
    config: &DatasetConfig,
    dir: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Manifest> {
    config.validate()?;
    std::fs::create_dir_all(dir.join("trajectories")).map_err(|e| SimError::io(dir, e))?;
    let seeds: Vec<u64> = config.seeds.clone().collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let entries: Mutex<Vec<TrajectoryEntry>> = Mutex::new(Vec::new());
    let first_error: Mutex<Option<SimError>> = Mutex::new(None);

    let worker = || -> Result<()> {
        let mut renderer = Renderer::new(config.camera)?;
        loop {
            if failed.load(Ordering::Relaxed) {
                return Ok(());
            }
            let Some(&seed) = seeds.get(next.fetch_add(1, Ordering::Relaxed)) else {
                return Ok(());
            };
            let world = World::generate(seed);
            for index in 0..config.trajectories_per_world {
                let traj = record_trajectory_with(
                    &world,
                    &mut renderer,
                    index,
                    config.frames_per_trajectory,
                    config.mode_mix,
                )?;
                let id = traj.id();
                let path = format!("trajectories/{id}");
                write_trajectory(&dir.join(&path), &traj)?;
                if config.goal_view_steps > 0 {
                    let views =
                        record_goal_views(&world, &mut renderer, &traj, config.goal_view_steps)?;
                    write_goal_views(&dir.join(&path), &traj, &views)?;
                    if config.near_view_radius_m > 0.0 {
                        let near = record_near_views(
                            &world,
                            &mut renderer,
                            index,
                            &views,
                            config.near_view_radius_m,
                        )?;
                        write_near_views(&dir.join(&path), &traj, &near)?;
                    }
                }
                let entry = TrajectoryEntry {
                    id,
                    world_seed: seed,
                    index,
                    frames: traj.len() as u32,
                    collisions: traj.collisions,
                    path,
                };
                entries
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .push(entry);
                progress(u64::from(config.frames_per_trajectory));
            }
        }
    };
    let run = || {
        if let Err(e) = worker() {
            failed.store(true, Ordering::Relaxed);
            first_error
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .get_or_insert(e);
        }
    };
    std::thread::scope(|s| {
        for _ in 0..config.threads.min(seeds.len()) {
            s.spawn(run);
        }
    });
    if let Some(e) = first_error
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
    {
        return Err(e);
    }
    let mut entries = entries
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    entries.sort_by_key(|a| (a.world_seed, a.index));
    let manifest = manifest_for(config, entries);
    let path = dir.join(MANIFEST_FILE);
    let mut text = serde_json::to_string_pretty(&manifest).map_err(|source| SimError::Json {
        path: path.clone(),
        source,
    })?;
    text.push('\n');
    std::fs::write(&path, text).map_err(|e| SimError::io(&path, e))?;
    Ok(manifest)
}

/// The folder of trajectory `entry` inside dataset `dir`.
pub fn trajectory_folder(dir: &Path, entry: &TrajectoryEntry) -> PathBuf {
    dir.join(&entry.path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_seed_range_and_one_frame_trajectories_are_rejected() {
        let mut c = DatasetConfig {
            seeds: 5..5,
            trajectories_per_world: 1,
            frames_per_trajectory: 10,
            camera: CameraConfig::default(),
            threads: 1,
            mode_mix: ModeMix::default(),
            goal_view_steps: 0,
            near_view_radius_m: 0.0,
        };
        assert!(matches!(c.validate(), Err(SimError::InvalidConfig(_))));
        c.seeds = 5..6;
        c.frames_per_trajectory = 1;
        assert!(matches!(c.validate(), Err(SimError::InvalidConfig(_))));
    }

    #[test]
    fn recorded_trajectory_has_t_frames_t_poses_and_t_minus_1_actions() {
        let w = World::generate(2);
        let mut r = Renderer::new(CameraConfig::with_resolution(16, 16)).unwrap();
        let t = record_trajectory(&w, &mut r, 0, 12).unwrap();
        assert_eq!(t.len(), 12);
        assert_eq!(t.actions.len(), 11);
        assert_eq!(t.frames.len(), 12 * 16 * 16 * 3);
        assert!(t.frame(11).is_some() && t.frame(12).is_none());
        assert_eq!(t.id(), "w0000002_t000");
    }
}
