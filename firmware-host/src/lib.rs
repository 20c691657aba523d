//! # plan8-firmware-host
//!
//! The planner's host shell. The planner node itself — the protocol state machine that owns the
//! world model, the CEM planner and the rollout buffers, handshakes with the camera, keeps the
//! history window, plans on observations and stops the robot safely when observations go stale
//! or the link drops — is [`plan8_core::node`] (`no_std`, over any `embedded-io` writer, with a
//! clock the caller provides), re-exported here as [`node`]. This crate adds what a host needs
//! around it:
//!
//! - [`link`]: OS links (serial port, pty, TCP, stdio), with the `host` feature (default);
//! - [`serve`]: the loop that runs a node on a link, reopening it when it drops;
//! - [`HostNode`]: the host capacity profile of the node;
//! - [`args`]: the command-line values that `plan8-planner` and `plan8-sim` share;
//! - the `plan8-planner` binary, which runs a trained world model through `plan8-onnx`.
//!
//! Without default features it builds for `no_std` targets (then it is the node alone).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "host")]
pub mod args;
#[cfg(feature = "host")]
pub mod link;
#[cfg(feature = "host")]
pub mod serve;

/// The planner node's protocol state machine, which lives in `plan8-core` (its `no_std`
/// part); this crate is its host shell.
pub use plan8_core::node;
pub use plan8_core::node::{
    Clock, LinkState, NodeConfig, NodeError, NodeSetupError, NodeStats, PlannerNode,
};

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
