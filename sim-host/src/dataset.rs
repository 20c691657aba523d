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

use std::io::{BufWriter, Read, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use npyz::{WriteOptions, WriterBuilder};
use plan8_core::{Action, ActionBounds};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::explore::{Explorer, ModeMix};
use crate::render::{CameraConfig, Renderer};
use crate::rng::{SplitMix64, mix64};
use crate::robot::{Pose, ROBOT_RADIUS_M, Robot, STEP_DT_S};
use crate::world::{WORLD_SIZE_M, World};

/// Name in the manifest's `format` field.
pub const FORMAT_NAME: &str = "plan8-sim-dataset";
/// Version of the on-disk format; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 1;
/// File name of the manifest.
pub const MANIFEST_FILE: &str = "manifest.json";

/// Sub-stream of a world seed for trajectory start poses and explorers.
const STREAM_TRAJECTORY: u64 = 0x7472_616a;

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
        Ok(())
    }

    /// Total number of frames the dataset will hold.
    pub fn total_frames(&self) -> u64 {
        (self.seeds.end.saturating_sub(self.seeds.start))
            .saturating_mul(u64::from(self.trajectories_per_world))
            .saturating_mul(u64::from(self.frames_per_trajectory))
    }
}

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
}

/// One recorded trajectory in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Seed of the world.
    pub world_seed: u64,
    /// Index among that world's trajectories.
    pub index: u32,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// `T` frames, HWC RGB, concatenated.
    pub frames: Vec<u8>,
    /// `T` poses.
    pub poses: Vec<Pose>,
    /// `T - 1` actions.
    pub actions: Vec<Action>,
    /// Steps in which an obstacle stopped the robot.
    pub collisions: u32,
}

impl Trajectory {
    /// The identifier and folder name of trajectory `index` of world `world_seed`.
    pub fn id_for(world_seed: u64, index: u32) -> String {
        format!("w{world_seed:07}_t{index:03}")
    }

    /// This trajectory's identifier.
    pub fn id(&self) -> String {
        Self::id_for(self.world_seed, self.index)
    }

    /// Number of frames `T`.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Frame `i` as HWC bytes, or `None` past the end.
    pub fn frame(&self, i: usize) -> Option<&[u8]> {
        let n = self.width as usize * self.height as usize * 3;
        self.frames.get(i * n..(i + 1) * n)
    }
}

/// The motion of one exploration trajectory, without frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// `T` poses.
    pub poses: Vec<Pose>,
    /// `T - 1` commanded actions.
    pub actions: Vec<Action>,
    /// Steps in which an obstacle stopped the robot.
    pub collisions: u32,
}

/// Simulates exploration trajectory `index` of `world` (whose seed names the random streams):
/// a random free start, then `frames - 1` exploration steps. Cheap: nothing is rendered.
pub fn record_motion(world: &World, index: u32, frames: u32) -> Result<Motion> {
    record_motion_with(world, index, frames, ModeMix::default())
}

/// [`record_motion`] with an explorer that picks its modes by `mix`.
pub fn record_motion_with(world: &World, index: u32, frames: u32, mix: ModeMix) -> Result<Motion> {
    if frames < 2 {
        return Err(SimError::InvalidConfig(format!(
            "frames per trajectory must be at least 2, got {frames}"
        )));
    }
    let stream = STREAM_TRAJECTORY ^ mix64(u64::from(index));
    let mut rng = SplitMix64::for_stream(world.seed(), stream);
    let start = world.sample_free_pose(&mut rng, ROBOT_RADIUS_M, 0.3)?;
    let mut robot = Robot::new(world, start)?;
    let mut explorer = Explorer::with_mix(rng.next_u64(), mix);
    let t = frames as usize;
    let mut motion = Motion {
        poses: Vec::with_capacity(t),
        actions: Vec::with_capacity(t - 1),
        collisions: 0,
    };
    motion.poses.push(robot.pose());
    for _ in 1..t {
        let a = explorer.next_action(world, robot.pose());
        let outcome = robot.step(world, a);
        motion.collisions += u32::from(outcome.collided);
        motion.actions.push(outcome.commanded);
        motion.poses.push(robot.pose());
    }
    Ok(motion)
}

/// Records trajectory `index` of `world`: [`record_motion`], then a frame rendered at every
/// pose.
pub fn record_trajectory(
    world: &World,
    renderer: &mut Renderer,
    index: u32,
    frames: u32,
) -> Result<Trajectory> {
    record_trajectory_with(world, renderer, index, frames, ModeMix::default())
}

/// [`record_trajectory`] with an explorer that picks its modes by `mix`.
pub fn record_trajectory_with(
    world: &World,
    renderer: &mut Renderer,
    index: u32,
    frames: u32,
    mix: ModeMix,
) -> Result<Trajectory> {
    let motion = record_motion_with(world, index, frames, mix)?;
    let cam = *renderer.config();
    let frame_bytes = cam.frame_bytes();
    let mut pixels = vec![0; frame_bytes * motion.poses.len()];
    for (pose, out) in motion
        .poses
        .iter()
        .zip(pixels.chunks_exact_mut(frame_bytes))
    {
        renderer.render_into(world, *pose, out)?;
    }
    Ok(Trajectory {
        world_seed: world.seed(),
        index,
        width: cam.width,
        height: cam.height,
        frames: pixels,
        poses: motion.poses,
        actions: motion.actions,
        collisions: motion.collisions,
    })
}

/// Writes one `.npy` file: the header through `npyz`, the data as raw little-endian bytes.
fn write_npy<T: npyz::AutoSerialize>(path: &Path, shape: &[u64], data: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    let mut writer = WriteOptions::<T>::new()
        .default_dtype()
        .shape(shape)
        .writer(BufWriter::new(file))
        .write_header_only()
        .map_err(|e| SimError::io(path, e))?;
    writer.write_all(data).map_err(|e| SimError::io(path, e))?;
    writer.flush().map_err(|e| SimError::io(path, e))
}

fn f32_le_bytes(values: impl Iterator<Item = f32>) -> Vec<u8> {
    values.flat_map(f32::to_le_bytes).collect()
}

/// Writes a trajectory's three `.npy` files into `folder` (created if needed).
pub fn write_trajectory(folder: &Path, traj: &Trajectory) -> Result<()> {
    std::fs::create_dir_all(folder).map_err(|e| SimError::io(folder, e))?;
    let t = traj.poses.len() as u64;
    write_npy::<u8>(
        &folder.join("frames.npy"),
        &[t, u64::from(traj.height), u64::from(traj.width), 3],
        &traj.frames,
    )?;
    write_npy::<f32>(
        &folder.join("poses.npy"),
        &[t, 3],
        &f32_le_bytes(traj.poses.iter().flat_map(|p| p.to_array())),
    )?;
    write_npy::<f32>(
        &folder.join("actions.npy"),
        &[traj.actions.len() as u64, 3],
        &f32_le_bytes(traj.actions.iter().flat_map(|a| a.to_array())),
    )
}

/// An array read back from a `.npy` file.
struct NpyArray<T> {
    shape: Vec<u64>,
    data: Vec<T>,
}

fn read_npy<T: npyz::Deserialize>(path: &Path) -> Result<NpyArray<T>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| SimError::io(path, e))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| SimError::io(path, e))?;
    if npy.order() != npyz::Order::C {
        return Err(SimError::BadDataset {
            path: path.to_path_buf(),
            reason: "expected C order, found Fortran order".to_string(),
        });
    }
    let shape = npy.shape().to_vec();
    let data = npy.into_vec::<T>().map_err(|e| SimError::io(path, e))?;
    Ok(NpyArray { shape, data })
}

fn expect_shape(path: &Path, found: &[u64], expected: &[u64]) -> Result<()> {
    if found != expected {
        return Err(SimError::BadDataset {
            path: path.to_path_buf(),
            reason: format!("expected shape {expected:?}, found {found:?}"),
        });
    }
    Ok(())
}

/// Reads one trajectory of a dataset back, checking every shape against the manifest.
pub fn read_trajectory(
    dir: &Path,
    manifest: &Manifest,
    entry: &TrajectoryEntry,
) -> Result<Trajectory> {
    let folder = dir.join(&entry.path);
    let t = u64::from(entry.frames);
    let (w, h) = (manifest.resolution.width, manifest.resolution.height);

    let p = folder.join("frames.npy");
    let frames = read_npy::<u8>(&p)?;
    expect_shape(&p, &frames.shape, &[t, u64::from(h), u64::from(w), 3])?;

    let (poses, actions) = read_trajectory_motion(dir, entry)?;
    Ok(Trajectory {
        world_seed: entry.world_seed,
        index: entry.index,
        width: w,
        height: h,
        frames: frames.data,
        poses,
        actions,
        collisions: entry.collisions,
    })
}

/// Reads only the poses and actions of one trajectory (not its frames).
pub fn read_trajectory_motion(
    dir: &Path,
    entry: &TrajectoryEntry,
) -> Result<(Vec<Pose>, Vec<Action>)> {
    let folder = dir.join(&entry.path);
    let t = u64::from(entry.frames);
    let p = folder.join("poses.npy");
    let poses = read_npy::<f32>(&p)?;
    expect_shape(&p, &poses.shape, &[t, 3])?;
    let p = folder.join("actions.npy");
    let actions = read_npy::<f32>(&p)?;
    expect_shape(&p, &actions.shape, &[t.saturating_sub(1), 3])?;
    Ok((
        poses
            .data
            .chunks_exact(3)
            .map(|c| Pose::new(c[0], c[1], c[2]))
            .collect(),
        actions
            .data
            .chunks_exact(3)
            .map(|c| Action::new(c[0], c[1], c[2]))
            .collect(),
    ))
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

fn conventions() -> Conventions {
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
fn manifest_for(config: &DatasetConfig, trajectories: Vec<TrajectoryEntry>) -> Manifest {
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
