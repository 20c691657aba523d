//! A dataset written to disk reads back identically, its `.npy` headers are what numpy
//! expects, and its manifest describes it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_sim_host::dataset::{
    DatasetConfig, FORMAT_NAME, FORMAT_VERSION, read_manifest, read_trajectory, record_goal_views,
    record_trajectory, write_dataset,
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
    let config = |goal_view_steps| DatasetConfig {
        seeds: 11..12,
        trajectories_per_world: 1,
        frames_per_trajectory: 24,
        camera: CameraConfig::with_resolution(16, 12),
        threads: 1,
        mode_mix: Default::default(),
        goal_view_steps,
    };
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
    for name in ["frames.npy", "poses.npy", "actions.npy"] {
        assert_eq!(
            std::fs::read(f0.join(name)).unwrap(),
            std::fs::read(f6.join(name)).unwrap(),
            "{name}"
        );
    }
    assert!(!f0.join("goal_frames.npy").exists());

    let bytes = |name: &str| {
        let b = std::fs::read(f6.join(name)).unwrap();
        let (descr, _, shape, offset) = npy_header(&b);
        (descr, shape, b[offset..].to_vec())
    };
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
    let poses: Vec<f32> = poses
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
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
