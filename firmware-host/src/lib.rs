//! # plan8-firmware-host
//!
//! The planner node: a protocol state machine ([`node::PlannerNode`]) that speaks plan8's wire
//! protocol over any `embedded-io` serial link, with a clock the caller provides, so the same
//! code runs on a board and in a host process. It owns the world model, the CEM planner and the
//! rollout buffers; it handshakes with the camera node, keeps the history window, plans on
//! observations, and stops the robot safely when observations go stale or the link drops.
//!
//! With the `host` feature (default) it also has [`link`] (serial port, pty, TCP, stdio) for
//! the `plan8-planner` binary, which runs a trained world model through `plan8-onnx`.
//! Without default features the node builds for `no_std` targets.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "host")]
pub mod link;
pub mod node;
#[cfg(feature = "host")]
pub mod serve;

pub use node::{Clock, LinkState, NodeConfig, NodeError, NodeSetupError, NodeStats, PlannerNode};

/// A host planner node for `N`-token frames with room for `POP` candidates, its rollout buffers
/// on the heap: the host profile's history, batch, width and horizon
/// ([`plan8_core::profile`]). `POP` is [`plan8_core::profile::NWM_POPULATION`] or
/// [`plan8_core::profile::WIDE_POPULATION`].
#[cfg(feature = "std")]
pub type HostNode<M, C, const N: usize, const POP: usize> = PlannerNode<
    M,
    std::boxed::Box<plan8_core::profile::HostScratch<N>>,
    C,
    N,
    { plan8_core::profile::HISTORY },
    { plan8_core::profile::HOST_BATCH },
    { plan8_core::profile::FACTORIZED_WIDTH },
    POP,
    { plan8_core::profile::HORIZON },
>;

/// The wire protocol version this node speaks.
pub const PROTOCOL_VERSION: u16 = plan8_core::wire::PROTOCOL_VERSION;
