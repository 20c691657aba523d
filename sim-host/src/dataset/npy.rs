//! The `.npy` files of a trajectory: written and read with `npyz`, shapes checked on the way in.

use std::io::{BufWriter, Read, Write};
use std::path::Path;

use npyz::{WriteOptions, WriterBuilder};
use plan8_core::Action;

use super::{GoalViews, NearViews, Trajectory};
use super::{Manifest, TrajectoryEntry};
use crate::error::{Result, SimError};
use crate::world::Pose;

/// Writes one `.npy` file: the header through `npyz`, the data as raw little-endian bytes.
pub(crate) fn write_npy<T: npyz::AutoSerialize>(
    path: &Path,
    shape: &[u64],
    data: &[u8],
) -> Result<()> {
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

pub(crate) fn f32_le_bytes(values: impl Iterator<Item = f32>) -> Vec<u8> {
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

/// Writes a trajectory's goal views into `folder` (beside its other files): `goal_frames.npy`
/// (T, H, W, 3) uint8, `goal_poses.npy` (T, 3) float32 and `goal_steps.npy` (T,) uint32.
pub fn write_goal_views(folder: &Path, traj: &Trajectory, views: &GoalViews) -> Result<()> {
    std::fs::create_dir_all(folder).map_err(|e| SimError::io(folder, e))?;
    let t = views.poses.len() as u64;
    write_npy::<u8>(
        &folder.join("goal_frames.npy"),
        &[t, u64::from(traj.height), u64::from(traj.width), 3],
        &views.frames,
    )?;
    write_npy::<f32>(
        &folder.join("goal_poses.npy"),
        &[t, 3],
        &f32_le_bytes(views.poses.iter().flat_map(|p| p.to_array())),
    )?;
    let steps: Vec<u8> = views.steps.iter().flat_map(|s| s.to_le_bytes()).collect();
    write_npy::<u32>(&folder.join("goal_steps.npy"), &[t], &steps)
}

/// Writes a trajectory's near views into `folder` (beside its other files): `near_frames.npy`
/// (T, H, W, 3) uint8 and `near_poses.npy` (T, 3) float32.
pub fn write_near_views(folder: &Path, traj: &Trajectory, views: &NearViews) -> Result<()> {
    std::fs::create_dir_all(folder).map_err(|e| SimError::io(folder, e))?;
    let t = views.poses.len() as u64;
    write_npy::<u8>(
        &folder.join("near_frames.npy"),
        &[t, u64::from(traj.height), u64::from(traj.width), 3],
        &views.frames,
    )?;
    write_npy::<f32>(
        &folder.join("near_poses.npy"),
        &[t, 3],
        &f32_le_bytes(views.poses.iter().flat_map(|p| p.to_array())),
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
