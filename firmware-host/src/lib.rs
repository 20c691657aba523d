//! # plan8-firmware-host
//!
//! The planner node: a protocol state machine over any `embedded-io` serial link, and the
//! `plan8-planner` host binary that wires it to a serial port, pty, TCP socket or stdio.
//!
//! Not yet built: this crate only reserves its place in the workspace. It arrives with the
//! "Runtime and links" issue, on top of `plan8_core::wire`.
#![deny(missing_docs)]

/// The wire protocol version this node speaks.
pub const PROTOCOL_VERSION: u16 = plan8_core::wire::PROTOCOL_VERSION;
