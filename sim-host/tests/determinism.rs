//! The same seed gives byte-identical worlds, frames and datasets; different seeds give
//! different worlds. (All seeds here are below 1,000,000: held-out seeds are never used in
//! tests.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;

use plan8_sim_host::dataset::{DatasetConfig, write_dataset};
use plan8_sim_host::{CameraConfig, Renderer, World};

/// All files under `dir` as (relative path, bytes), sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_generates_the_same_world() {
    for seed in [0, 1, 999, 123_456, 999_999] {
        assert_eq!(World::generate(seed), World::generate(seed));
    }
}

#[test]
fn different_seeds_generate_different_worlds() {
    let worlds: Vec<World> = (0..20).map(World::generate).collect();
    for (i, a) in worlds.iter().enumerate() {
        for b in &worlds[i + 1..] {
            assert_ne!(a.landmarks(), b.landmarks());
        }
    }
}

#[test]
fn same_seed_and_pose_render_byte_identical_frames() {
    let world = World::generate(17);
    let pose = world.spawn_pose(0.2).unwrap();
    for (w, h) in [(64, 64), (128, 128)] {
        let mut a = Renderer::new(CameraConfig::with_resolution(w, h)).unwrap();
        let mut b = Renderer::new(CameraConfig::with_resolution(w, h)).unwrap();
        let fa = a.render(&world, pose).unwrap();
        // A renderer reused on another world first must still give the same bytes.
        b.render(&World::generate(18), pose).unwrap();
        let fb = b.render(&World::generate(17), pose).unwrap();
        assert_eq!(fa.as_bytes(), fb.as_bytes());
        assert_eq!(fa.as_bytes().len(), (w * h * 3) as usize);
    }
}

#[test]
fn same_config_writes_byte_identical_datasets_with_any_thread_count() {
    let config = |threads| DatasetConfig {
        seeds: 40..43,
        trajectories_per_world: 2,
        frames_per_trajectory: 12,
        camera: CameraConfig::with_resolution(32, 32),
        threads,
        mode_mix: Default::default(),
        goal_view_steps: 0,
        near_view_radius_m: 0.0,
    };
    // A folder that removes itself, with the two datasets (not yet made) in it.
    let scratch = tempfile::tempdir().unwrap();
    let (d1, d2) = (scratch.path().join("det-a"), scratch.path().join("det-b"));
    write_dataset(&config(1), &d1, &|_| {}).unwrap();
    write_dataset(&config(2), &d2, &|_| {}).unwrap();
    let (f1, f2) = (files(&d1), files(&d2));
    assert_eq!(f1.len(), 1 + 3 * 2 * 3);
    assert!(f1 == f2, "datasets differ");
}
