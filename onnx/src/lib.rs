//! # plan8-onnx
//!
//! Runs plan8's encoder and world-model exports with tract-onnx, checks their metadata contract
//! at load time and implements `plan8_core::world_model::WorldModel` on top of them.
//!
//! Not yet built: this crate only reserves its place in the workspace. The runtime arrives with
//! the "Runtime and links" issue; the models it runs with the "Models" issue.
#![deny(missing_docs)]

/// Tokens per frame that plan8's shipped models produce (8 or 16).
pub const SUPPORTED_TOKEN_COUNTS: [usize; 2] = [8, 16];
