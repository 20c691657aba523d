//! # plan8-sim-host
//!
//! The simulated world of plan8. Real robot data and the paper's checkpoints cannot be had
//! here, so this crate owns a deterministic first-person navigation world that plays three
//! roles: it makes the **training data** for the tokenizer and the world model, it is the
//! **camera** of the demo and of closed-loop tests, and it is the **ground truth** of
//! evaluation.
//!
//! - [`world`]: a walled 20 m × 20 m arena with landmarks, generated from a `u64` seed
//!   ([`World::generate`]); walls that tell the four directions apart, look-alike landmarks.
//! - [`render`]: the camera, a raycaster producing RGB u8 HWC frames ([`Renderer::render`]).
//! - [`robot`]: the holonomic robot, [`plan8_core::Action`]s per 0.25 s step, collisions
//!   ([`Robot::step`]).
//! - [`explore`]: smooth random exploration (cruise, turns, stops), as in RECON.
//! - [`dataset`]: trajectories written as `.npy` files plus a versioned `manifest.json`,
//!   readable from Python with numpy alone ([`dataset::write_dataset`]).
//! - [`eval_split`], [`metrics`] and [`nwm_eval`]: the NWM evaluation protocol (history 4, horizon 8), ATE,
//!   RPE and closed-loop success.
//! - [`eval`], [`lockstep`] and [`oracle`]: closed-loop evaluation of camera and planner,
//!   in lockstep or real time, and on oracle dynamics for the decomposition.
//! - [`view`]: top-down maps with trajectories and a strip of camera frames, as PNG.
//!
//! The `plan8-sim` binary is a thin command line over these modules.
//!
//! What this crate is not: it knows nothing about tokens, models or planners (those live in
//! `plan8-core` and `plan8-onnx`), it is not a physics engine (the robot is a kinematic disk
//! that stops at obstacles), and it is not photorealistic — the world is made to make planning
//! from 64 × 64 images a real problem (landmarks, views that change with position and heading,
//! occlusion, places that look alike), and to be reproducible to the byte.
//!
//! Determinism: everything random comes from the crate's own [`rng::SplitMix64`] and all
//! transcendental functions from `libm`, so the same seed gives byte-identical worlds, frames
//! and datasets, independent of dependency versions and thread scheduling.
//!
//! Seeds: world seeds below [`HELD_OUT_SEED_START`] are for training and development (with
//! [`DEV_SEEDS`] kept out of training to measure generalisation to unseen worlds); seeds at and
//! above it are reserved for the final held-out evaluation. No code path treats them
//! differently.
#![deny(missing_docs)]

pub mod bench;
pub mod camera;
pub mod dataset;
pub mod episode;
pub mod error;
pub mod eval;
pub mod eval_split;
pub mod explore;
mod font;
pub mod frame;
pub mod link;
pub mod lockstep;
pub mod metrics;
pub mod nwm_eval;
pub mod oracle;
pub mod render;
pub mod rng;
pub mod robot;
pub mod view;
pub mod world;

pub use error::{Result, SimError};
pub use frame::Frame;
pub use render::{CameraConfig, Renderer};
pub use robot::{Pose, Robot, StepOutcome};
pub use world::World;

/// Seeds at and above this value are reserved for the final held-out evaluation: never train,
/// tune, select models or write tests on them.
pub const HELD_OUT_SEED_START: u64 = 1_000_000;

/// World seeds meant for training.
pub const TRAIN_SEEDS: std::ops::Range<u64> = 0..900_000;

/// World seeds kept out of training for development evaluation (unseen worlds).
pub const DEV_SEEDS: std::ops::Range<u64> = 900_000..HELD_OUT_SEED_START;
