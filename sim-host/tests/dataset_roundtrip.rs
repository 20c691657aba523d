//! A dataset written to disk reads back identically, its `.npy` headers are what numpy
//! expects, and its manifest describes it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_sim_host::dataset::{
    DatasetConfig, FORMAT_NAME, FORMAT_VERSION, NEAR_VIEW_YAW_RAD, read_manifest, read_trajectory,
    record_goal_views, record_near_views, record_trajectory, write_dataset,
};
use plan8_sim_host::eval::split::{EvalSplit, EvalSplitConfig, split_from_dataset};
use plan8_sim_host::{CameraConfig, Renderer, World};

/// Parses a `.npy` v1/v2 header by hand: (descr, fortran_order, shape, data offset).
fn npy_header(bytes: &[u8]) -> (String, bool, Vec<u64>, usize) {
    assert_eq!(&bytes[..6], b"\x93NUMPY", "magic");
    let major = bytes[6];
    let (len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => panic!("unexpected npy version {v}"),
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    assert!(header.ends_with('\n'));
    assert_eq!((start + len) % 64, 0, "data must be 64-byte aligned");
    let field = |key: &str| {
        let i = header.find(key).unwrap() + key.len();
        header[i..].trim_start_matches([':', ' ']).to_string()
    };
    let descr = field("'descr'");
    let descr = descr.split('\'').nth(1).unwrap().to_string();
    let fortran = field("'fortran_order'").starts_with("True");
    let shape_text = field("'shape'");
    let inner = &shape_text[1..shape_text.find(')').unwrap()];
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    (descr, fortran, shape, start + len)
}

/// `.npy` file `name` in `folder`: (descr, shape, data bytes).
fn npy_file(folder: &std::path::Path, name: &str) -> (String, Vec<u64>, Vec<u8>) {
    let b = std::fs::read(folder.join(name)).unwrap();
    let (descr, _, shape, offset) = npy_header(&b);
    (descr, shape, b[offset..].to_vec())
}

/// Each file of `names` is byte for byte the same in folders `a` and `b`.
fn same_files(a: &std::path::Path, b: &std::path::Path, names: &[&str]) {
    for name in names {
        assert_eq!(
            std::fs::read(a.join(name)).unwrap(),
            std::fs::read(b.join(name)).unwrap(),
            "{name}"
        );
    }
}

/// One 24-frame trajectory of world 11 at 16 x 12, with these goal and near views.
fn small_config(goal_view_steps: u32, near_view_radius_m: f32) -> DatasetConfig {
    DatasetConfig {
        seeds: 11..12,
        trajectories_per_world: 1,
        frames_per_trajectory: 24,
        camera: CameraConfig::with_resolution(16, 12),
        threads: 1,
        mode_mix: Default::default(),
        goal_view_steps,
        near_view_radius_m,
    }
}

/// Little-endian f32s.
fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn written_dataset_reads_back_identically_and_has_numpy_headers() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path().join("roundtrip");
    let config = DatasetConfig {
        seeds: 7..9,
        trajectories_per_world: 2,
        frames_per_trajectory: 20,
        camera: CameraConfig::with_resolution(32, 24),
        threads: 2,
        mode_mix: Default::default(),
        goal_view_steps: 0,
        near_view_radius_m: 0.0,
    };
    let mut calls = std::sync::atomic::AtomicU64::new(0);
    let manifest = write_dataset(&config, &dir, &|n| {
        calls.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(*calls.get_mut(), 80);
    assert_eq!(manifest, read_manifest(&dir).unwrap());
    assert_eq!(manifest.format, FORMAT_NAME);
    assert_eq!(manifest.format_version, FORMAT_VERSION);
    assert_eq!(manifest.total_frames, 80);
    assert_eq!(manifest.dt_s, 0.25);
    assert_eq!(manifest.conventions.action_units, ["m", "m", "rad"]);
    let ids: Vec<&str> = manifest
        .trajectories
        .iter()
        .map(|t| t.id.as_str())
        .collect();
    assert_eq!(
        ids,
        [
            "w0000007_t000",
            "w0000007_t001",
            "w0000008_t000",
            "w0000008_t001"
        ]
    );

    let mut renderer = Renderer::new(config.camera).unwrap();
    for entry in &manifest.trajectories {
        let expected = record_trajectory(
            &World::generate(entry.world_seed),
            &mut renderer,
            entry.index,
            20,
        )
        .unwrap();
        let back = read_trajectory(&dir, &manifest, entry).unwrap();
        assert_eq!(back, expected);

        let folder = dir.join(&entry.path);
        let frames = std::fs::read(folder.join("frames.npy")).unwrap();
        let (descr, fortran, shape, offset) = npy_header(&frames);
        assert_eq!((descr.as_str(), fortran), ("|u1", false));
        assert_eq!(shape, [20, 24, 32, 3]);
        assert_eq!(&frames[offset..], &expected.frames[..]);

        let poses = std::fs::read(folder.join("poses.npy")).unwrap();
        let (descr, _, shape, offset) = npy_header(&poses);
        assert_eq!((descr.as_str(), shape), ("<f4", vec![20, 3]));
        let first_x = f32::from_le_bytes(poses[offset..offset + 4].try_into().unwrap());
        assert_eq!(first_x, expected.poses[0].x_m);

        let actions = std::fs::read(folder.join("actions.npy")).unwrap();
        let (descr, _, shape, _) = npy_header(&actions);
        assert_eq!((descr.as_str(), shape), ("<f4", vec![19, 3]));
    }

    // The evaluation split can be drawn from the files and survives a JSON round trip.
    let split = split_from_dataset(&dir, &EvalSplitConfig::default()).unwrap();
    assert_eq!(split.samples.len(), 4 * 4);
    let path = dir.join("split.json");
    split.write_json(&path).unwrap();
    assert_eq!(EvalSplit::read_json(&path).unwrap(), split);
}

#[test]
fn reading_a_folder_without_a_manifest_names_the_missing_file() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path().join("missing");
    std::fs::create_dir_all(&dir).unwrap();
    let err = read_manifest(&dir).unwrap_err().to_string();
    assert!(err.contains("manifest.json"), "{err}");
}

#[test]
fn goal_views_are_the_renders_of_their_poses_and_leave_the_trajectory_as_it_was() {
    let config = |goal_view_steps| small_config(goal_view_steps, 0.0);
    let scratch = tempfile::tempdir().unwrap();
    let (plain, with) = (
        scratch.path().join("no-goal-views"),
        scratch.path().join("goal-views"),
    );
    let m0 = write_dataset(&config(0), &plain, &|_| {}).unwrap();
    let m6 = write_dataset(&config(6), &with, &|_| {}).unwrap();
    assert_eq!((m0.goal_view_steps, m6.goal_view_steps), (None, Some(6)));
    let entry = &m6.trajectories[0];
    let (f0, f6) = (plain.join(&entry.path), with.join(&entry.path));
    same_files(&f0, &f6, &["frames.npy", "poses.npy", "actions.npy"]);
    assert!(!f0.join("goal_frames.npy").exists());

    let bytes = |name: &str| npy_file(&f6, name);
    let (descr, shape, frames) = bytes("goal_frames.npy");
    assert_eq!((descr.as_str(), shape), ("|u1", vec![24, 12, 16, 3]));
    let (descr, shape, poses) = bytes("goal_poses.npy");
    assert_eq!((descr.as_str(), shape), ("<f4", vec![24, 3]));
    let (descr, shape, steps) = bytes("goal_steps.npy");
    assert_eq!((descr.as_str(), shape), ("<u4", vec![24]));
    let steps: Vec<u32> = steps
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert!(steps.iter().all(|s| (1..=6).contains(s)), "{steps:?}");
    assert!(steps.iter().any(|&s| s != steps[0]), "{steps:?}");

    // Each view is the camera image at its pose, and the views are record_goal_views'.
    let world = World::generate(11);
    let mut renderer = Renderer::new(config(6).camera).unwrap();
    let traj = record_trajectory(&world, &mut renderer, 0, 24).unwrap();
    let views = record_goal_views(&world, &mut renderer, &traj, 6).unwrap();
    assert_eq!(views.frames, frames);
    assert_eq!(views.steps, steps);
    let poses = f32s(&poses);
    let n = renderer.config().frame_bytes();
    let mut image = vec![0; n];
    let mut moved = 0;
    for (i, (pose, from)) in views.poses.iter().zip(&traj.poses).enumerate() {
        assert_eq!(pose.to_array()[..], poses[3 * i..3 * i + 3]);
        renderer.render_into(&world, *pose, &mut image).unwrap();
        assert_eq!(image, frames[i * n..(i + 1) * n], "view {i}");
        moved += usize::from(pose != from);
    }
    // The views' explorers drive away from where they start.
    assert!(moved > 12, "{moved} of 24 views left their pose");
    assert!(record_goal_views(&world, &mut renderer, &traj, 0).is_err());
}

#[test]
fn near_views_lie_within_their_radius_of_their_goal_views_and_are_the_renders_of_their_poses() {
    let config = |near_view_radius_m| small_config(6, near_view_radius_m);
    let scratch = tempfile::tempdir().unwrap();
    let (plain, with) = (
        scratch.path().join("goal-views"),
        scratch.path().join("near-views"),
    );
    let m0 = write_dataset(&config(0.0), &plain, &|_| {}).unwrap();
    let m1 = write_dataset(&config(1.25), &with, &|_| {}).unwrap();
    assert_eq!(
        (m0.near_view_radius_m, m1.near_view_radius_m),
        (None, Some(1.25))
    );
    let entry = &m1.trajectories[0];
    let (f0, f1) = (plain.join(&entry.path), with.join(&entry.path));
    // Near views change none of the other files.
    same_files(
        &f0,
        &f1,
        &[
            "frames.npy",
            "poses.npy",
            "actions.npy",
            "goal_frames.npy",
            "goal_poses.npy",
        ],
    );
    assert!(!f0.join("near_frames.npy").exists());
    let read = |name: &str| npy_file(&f1, name);
    let (descr, shape, frames) = read("near_frames.npy");
    assert_eq!((descr.as_str(), shape), ("|u1", vec![24, 12, 16, 3]));
    let (descr, shape, poses) = read("near_poses.npy");
    assert_eq!((descr.as_str(), shape), ("<f4", vec![24, 3]));
    let poses = f32s(&poses);

    let world = World::generate(11);
    let mut renderer = Renderer::new(config(1.25).camera).unwrap();
    let traj = record_trajectory(&world, &mut renderer, 0, 24).unwrap();
    let goals = record_goal_views(&world, &mut renderer, &traj, 6).unwrap();
    let near = record_near_views(&world, &mut renderer, 0, &goals, 1.25).unwrap();
    assert_eq!(near.frames, frames);
    let n = renderer.config().frame_bytes();
    let mut image = vec![0; n];
    let mut apart = 0;
    for (i, (pose, goal)) in near.poses.iter().zip(&goals.poses).enumerate() {
        assert_eq!(pose.to_array()[..], poses[3 * i..3 * i + 3]);
        renderer.render_into(&world, *pose, &mut image).unwrap();
        assert_eq!(image, frames[i * n..(i + 1) * n], "view {i}");
        let d = (pose.x_m - goal.x_m).hypot(pose.y_m - goal.y_m);
        let turn = (pose.yaw_rad - goal.yaw_rad)
            .sin()
            .atan2((pose.yaw_rad - goal.yaw_rad).cos());
        assert!(d <= 1.25 + 1e-4, "view {i} lies {d} m from its goal view");
        assert!(
            turn.abs() <= NEAR_VIEW_YAW_RAD + 1e-4,
            "view {i} turned {turn} rad"
        );
        apart += usize::from(d > 0.1);
    }
    assert!(apart > 18, "{apart} of 24 near views left their goal view");
    for bad in [-0.5, 5.5, f32::NAN] {
        assert!(record_near_views(&world, &mut renderer, 0, &goals, bad).is_err());
        assert!(config(bad).validate().is_err(), "{bad}");
    }
    // Near views need goal views.
    let mut c = config(1.0);
    c.goal_view_steps = 0;
    assert!(c.validate().is_err());
}
