//! The dataset's `manifest.json`: what was recorded, how, and where each trajectory lies.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{DatasetConfig, FORMAT_NAME, FORMAT_VERSION, MANIFEST_FILE};
use plan8_core::ActionBounds;

use crate::error::{Result, SimError};
use crate::robot::{ROBOT_RADIUS_M, STEP_DT_S};
use crate::world::WORLD_SIZE_M;

/// `[start, end)` of world seeds, as written in the manifest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedRange {
    /// First seed.
    pub start: u64,
    /// One past the last seed.
    pub end: u64,
}

/// Image size in the manifest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Resolution {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// Camera facts in the manifest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Horizontal field of view in radians.
    pub hfov_rad: f32,
    /// Height above the floor in metres.
    pub height_m: f32,
}

/// Units and frames of the arrays, in words and names.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Conventions {
    /// Column names of `poses.npy`.
    pub pose_fields: Vec<String>,
    /// Units of those columns.
    pub pose_units: Vec<String>,
    /// The pose frame, in words.
    pub pose_frame: String,
    /// Column names of `actions.npy`.
    pub action_fields: Vec<String>,
    /// Units of those columns.
    pub action_units: Vec<String>,
    /// The action frame, in words.
    pub action_frame: String,
    /// Smallest allowed action, `[dx_m, dy_m, dyaw_rad]`.
    pub action_min: [f32; 3],
    /// Largest allowed action.
    pub action_max: [f32; 3],
    /// Image layout, in words.
    pub frame_layout: String,
}

/// One trajectory in the manifest.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrajectoryEntry {
    /// Identifier, also the folder name.
    pub id: String,
    /// Seed of the world it was recorded in.
    pub world_seed: u64,
    /// Index among the trajectories of that world.
    pub index: u32,
    /// Number of frames (and poses) `T`.
    pub frames: u32,
    /// Steps in which an obstacle stopped the robot.
    pub collisions: u32,
    /// Folder of its `.npy` files, relative to the dataset folder.
    pub path: String,
}

/// The dataset's `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// The crate and version that wrote it.
    pub generator: String,
    /// World seeds covered.
    pub world_seeds: SeedRange,
    /// Trajectories per world.
    pub trajectories_per_world: u32,
    /// Side of the square arena in metres.
    pub world_size_m: f32,
    /// Image size.
    pub resolution: Resolution,
    /// Camera.
    pub camera: CameraInfo,
    /// Duration of one step (between consecutive frames) in seconds.
    pub dt_s: f32,
    /// Robot footprint radius in metres.
    pub robot_radius_m: f32,
    /// Units and frames.
    pub conventions: Conventions,
    /// Sum of the trajectories' frames.
    pub total_frames: u64,
    /// All trajectories, sorted by world seed then index.
    pub trajectories: Vec<TrajectoryEntry>,
    /// The explorer's mode mix (`cruise=..,turn=..,...`); absent in datasets of the default
    /// mix, including every one written before the mix could be chosen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explorer_mode_mix: Option<String>,
    /// K when every trajectory has goal views 1..=K explorer steps from each pose
    /// (`goal_frames.npy`, `goal_poses.npy`, `goal_steps.npy`); absent when none were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_view_steps: Option<u32>,
    /// R when every trajectory has a view within R metres of each goal view (`near_frames.npy`,
    /// `near_poses.npy`); absent when none were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub near_view_radius_m: Option<f32>,
}

/// Reads and checks `manifest.json` of a dataset folder.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| SimError::io(&path, e))?;
    let m: Manifest = serde_json::from_str(&text).map_err(|source| SimError::Json {
        path: path.clone(),
        source,
    })?;
    if m.format != FORMAT_NAME || m.format_version != FORMAT_VERSION {
        return Err(SimError::BadDataset {
            path,
            reason: format!(
                "expected format {FORMAT_NAME} version {FORMAT_VERSION}, found {} version {}",
                m.format, m.format_version
            ),
        });
    }
    Ok(m)
}

pub(super) fn conventions() -> Conventions {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect();
    let b = ActionBounds::ROBOT;
    Conventions {
        pose_fields: s(&["x_m", "y_m", "yaw_rad"]),
        pose_units: s(&["m", "m", "rad"]),
        pose_frame: "world: x east, y north, arena [0, world_size_m]^2; yaw counter-clockwise from east, in (-pi, pi]".to_string(),
        action_fields: s(&["dx_m", "dy_m", "dyaw_rad"]),
        action_units: s(&["m", "m", "rad"]),
        action_frame: "robot frame at the start of the step: dx forward, dy left, dyaw counter-clockwise; translation then rotation; clamped to action_min..action_max; an obstacle may stop the translation (poses are the truth)".to_string(),
        action_min: b.min.to_array(),
        action_max: b.max.to_array(),
        frame_layout: "uint8 RGB, (T, H, W, 3), row-major, top row first, left column first".to_string(),
    }
}

/// Builds the manifest for `config` and the (sorted) trajectory entries.
pub(super) fn manifest_for(config: &DatasetConfig, trajectories: Vec<TrajectoryEntry>) -> Manifest {
    Manifest {
        format: FORMAT_NAME.to_string(),
        format_version: FORMAT_VERSION,
        generator: format!("{} {}", env!("CARGO_PKG_NAME"), env!("CARGO_PKG_VERSION")),
        world_seeds: SeedRange {
            start: config.seeds.start,
            end: config.seeds.end,
        },
        trajectories_per_world: config.trajectories_per_world,
        world_size_m: WORLD_SIZE_M,
        resolution: Resolution {
            width: config.camera.width,
            height: config.camera.height,
        },
        camera: CameraInfo {
            hfov_rad: config.camera.hfov_rad,
            height_m: config.camera.height_m,
        },
        dt_s: STEP_DT_S,
        robot_radius_m: ROBOT_RADIUS_M,
        conventions: conventions(),
        total_frames: trajectories.iter().map(|t| u64::from(t.frames)).sum(),
        trajectories,
        explorer_mode_mix: (!config.mode_mix.is_default()).then(|| config.mode_mix.to_string()),
        goal_view_steps: (config.goal_view_steps > 0).then_some(config.goal_view_steps),
        near_view_radius_m: (config.near_view_radius_m > 0.0).then_some(config.near_view_radius_m),
    }
}
