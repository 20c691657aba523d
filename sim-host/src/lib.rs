//! # plan8-sim-host
//!
//! The simulated world of plan8. Real robot data and the paper's checkpoints cannot be had
//! here, so this crate owns a deterministic first-person navigation world that plays three
//! roles: it makes the **training data** for the tokenizer and the world model, it is the
//! **camera** of the demo and of closed-loop tests, and it is the **ground truth** of
//! evaluation.
//!
//! The modules follow the data path, camera → tokens → link → planner → action:
//!
//! - [`world`]: a walled 20 m × 20 m arena with landmarks, generated from a `u64` seed
//!   ([`World::generate`]): its [`world::geometry`] (poses, footprints, free space),
//!   [`world::appearance`] (walls that tell the four directions apart, look-alike landmarks)
//!   and [`world::generate`].
//! - [`render`]: the camera, a raycaster producing RGB u8 HWC frames ([`Renderer::render`]).
//! - [`robot`]: the holonomic robot, [`plan8_core::Action`]s per 0.25 s step, collisions
//!   ([`Robot::step`]).
//! - [`explore`]: smooth random exploration (cruise, turns, stops), as in RECON.
//! - [`episode`]: the closed-loop task, a start and a goal `K` steps away, and when it counts
//!   as reached.
//! - [`dataset`]: trajectories [recorded](dataset::record), written as
//!   [`.npy`](dataset::npy) files plus a versioned [`manifest.json`](dataset::manifest),
//!   readable from Python with numpy alone ([`dataset::write_dataset`]).
//! - [`camera`]: the camera shell — renders, tokenizes with the encoder, and drives
//!   `plan8_core::camera::CameraSession` over a link; [`link`]: the fault-injecting link.
//! - [`eval`]: closed-loop evaluation of camera and planner (lockstep, real time, or oracle
//!   dynamics for the decomposition, or an audit of how the world model ranks each plan's
//!   candidates against their true outcomes), paired comparison of evaluations, the paper's
//!   open-loop NWM protocol, ATE / RPE / success, the per-plan benchmark, and how each prints.
//! - [`raster`] and [`view`]: a small raster library, and the top-down maps drawn with it.
//! - [`demo`]: the demo's two processes on a pty pair.
//!
//! The `plan8-sim` binary is a thin command line over these modules.
//!
//! What this crate is not: it trains no models and implements no planner (it drives those of
//! `plan8-core`, `plan8-onnx` and `plan8-firmware-host` in its evaluations), it is not a
//! physics engine (the robot is a kinematic disk that stops at obstacles), and it is not
//! photorealistic — the world is made to make planning from 64 × 64 images a real problem
//! (landmarks, views that change with position and heading, occlusion, places that look
//! alike), and to be reproducible to the byte.
//!
//! Determinism: everything random comes from [`plan8_core::rng::SplitMix64`] and all
//! transcendental functions from `libm`, so the same seed gives byte-identical worlds, frames
//! and datasets, independent of dependency versions and thread scheduling.
//!
//! Seeds: world seeds below [`HELD_OUT_SEED_START`] are for training and development (with
//! [`DEV_SEEDS`] kept out of training to measure generalisation to unseen worlds); seeds at and
//! above it are reserved for the final held-out evaluation. The ranges are defined once, in
//! `sim-host/seeds.json`, which the Python package reads too. World generation treats all
//! seeds alike; the commands that evaluate or benchmark refuse or flag held-out seeds.
#![deny(missing_docs)]

pub mod camera;
pub mod dataset;
pub mod demo;
pub mod episode;
pub mod error;
pub mod eval;
pub mod explore;
pub mod frame;
pub mod link;
pub mod raster;
pub mod render;
pub mod robot;
pub mod view;
pub mod world;

pub use error::{Result, SimError};
pub use frame::Frame;
pub use render::{CameraConfig, Renderer};
pub use robot::{Robot, StepOutcome};
pub use world::{Pose, World};

// HELD_OUT_SEED_START, TRAIN_SEEDS, DEV_SEEDS: from seeds.json (see build.rs), the one
// definition the Python package reads too.
include!(concat!(env!("OUT_DIR"), "/seeds.rs"));
