//! # plan8-firmware-host
//!
//! The planner node: a protocol state machine ([`node::PlannerNode`]) that speaks plan8's wire
//! protocol over any `embedded-io` serial link, with a clock the caller provides, so the same
//! code runs on a board and in a host process. It owns the world model, the CEM planner and the
//! rollout buffers; it handshakes with the camera node, keeps the history window, plans on
//! observations, and stops the robot safely when observations go stale or the link drops.
//!
//! Not here (yet): the `plan8-planner` host binary (serial port, pty, TCP, stdio) and the tract
//! runtime that runs a trained world model; they arrive with the "Runtime and links" issue.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

pub mod node;

pub use node::{Clock, LinkState, NodeConfig, NodeError, NodeSetupError, NodeStats, PlannerNode};

/// The wire protocol version this node speaks.
pub const PROTOCOL_VERSION: u16 = plan8_core::wire::PROTOCOL_VERSION;
