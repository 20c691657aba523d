//! # plan8-core
//!
//! The part of plan8 that runs on every board, from a Cortex-M4 to an aarch64 Linux computer.
//! `#![no_std]` and free of `alloc`: every capacity is a const generic or a buffer the caller
//! owns, so a whole plan runs in memory whose size is known at compile time, and the same seed
//! gives the same plan, bit for bit, on every target.
//!
//! What is here: finite scalar quantization ([`fsq`]), the latent cost between token frames
//! ([`cost`]), token frames and the serial wire protocol ([`frame`], [`wire`]), the camera's end
//! of that protocol as a state machine without I/O ([`camera`]), the planner's end
//! ([`node`]: world model, CEM and rollout buffers behind the protocol, over any `embedded-io`
//! writer), a small seedable PRNG ([`rng`]), the scan in place for a goal out of view
//! ([`scan`]) and the goal it remembers from the goal's first view ([`memory`]), the MaskGIT
//! sampler ([`maskgit`]), a vectorisable exponential that gives the same bits on every target
//! ([`exp`]), the world-model interface ([`world_model`]), the goal locator that the planner's
//! prior reads ([`locate`]), the cross-entropy-method planner ([`cem`]), its capacity profiles
//! ([`profile`]) and the logging shim that routes to defmt or log ([`fmt`]).
//!
//! What is not here: running neural networks (that is `plan8-onnx`, on tract), serial ports and
//! processes (`plan8-firmware-host`, `plan8-sim-host`), and anything that reads a clock: callers
//! pass time in, as smoltcp does.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

pub mod fmt;

pub mod action;

pub use action::{Action, ActionBounds};
pub mod analytic;
pub mod camera;
pub mod cem;
pub mod cost;
pub mod exp;
pub mod frame;
pub mod fsq;
pub mod locate;
pub mod maskgit;
pub mod memory;
pub mod node;
pub mod profile;
pub mod rng;
pub mod scan;
pub mod selftest;
pub mod wire;
pub mod world_model;

pub use cem::{CemConfig, CemPlanner, Parametrisation, Plan, PlanError, Rollout, ScoredFrames};
pub use cost::{GoalCodes, LatentCost};
pub use frame::{HistoryWindow, TokenFrame, TokenFrame8, TokenFrame16};
pub use fsq::{Fsq, FsqError};
pub use maskgit::{MaskGitConfig, MaskGitSampler, MaskSchedule, RolloutScratch};
pub use rng::Rng;
pub use world_model::{HeadKind, Observed, Observer, WorldModel};
