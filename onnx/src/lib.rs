//! # plan8-onnx
//!
//! Runs plan8's exported models with tract-onnx: the tokenizer ([`tokenizer`], whose file and
//! type are the encoder: camera bytes → tokens, with FSQ from `plan8-core`) and the world model, which implements
//! [`plan8_core::world_model::WorldModel`] so that the CEM planner can drive it. An f32 world
//! model of plan8's export form runs by default on [`native`], a forward pass written for its
//! shape (tract spends the tiny model's calls in per-operator overhead; the native pass is
//! checked every time it is loaded, against the logits its exporter recorded or else against
//! tract's); [`Runtime`] chooses. Every model is
//! checked against the contract of `onnx/CONTRACT.md` when it is loaded — metadata, tensor
//! names, types and shapes, and the tokenizer id shared by encoder and world model — and the
//! errors name the file, the tensor or key, what was expected and what was found. Loading
//! follows tract's stages once, at start-up (decode → check → set input facts → optimise →
//! plan); the hot path only runs. [`ensemble`] plans with several world models trained alike
//! as one (an experiment: it measured no gain, docs/results.md). [`locator`] loads the goal
//! locator that the closed-loop search's prior reads, computed natively by `plan8_core::locate`.
//!
//! Not here: training and export (Python, `onnx/python/`), the planner node and links.
#![deny(missing_docs)]

pub mod contract;
pub mod ensemble;
pub mod error;
pub mod float;
mod lane_pool;
mod lanes;
pub mod locator;
pub mod native;
pub mod peak;
mod proto;
pub mod shipped;
#[cfg(feature = "synthetic")]
pub mod synthetic;
pub mod tokenizer;
pub mod world_model;

pub use contract::{ModelInfo, ModelKind};
pub use ensemble::Ensemble;
pub use error::{ModelError, Result};
pub use float::Arithmetic;
pub use locator::OnnxGoalLocator;
pub use native::{NativeWorldModel, ParityReference, REFERENCE_LOGITS_KEY};
pub use tokenizer::Encoder;
pub use world_model::{LoadOptions, OnnxWorldModel, Runtime, default_lanes};

use std::path::Path;

/// Loads an encoder and a world model and checks that they belong together (same tokenizer
/// id, tokens per frame and FSQ levels).
pub fn load_pair(encoder: &Path, world_model: &Path) -> Result<(Encoder, OnnxWorldModel)> {
    load_pair_with(encoder, world_model, LoadOptions::default())
}

/// [`load_pair`] with the world model loaded by [`OnnxWorldModel::load_with`] (and the encoder
/// computing in the same `options.arithmetic`).
pub fn load_pair_with(
    encoder: &Path,
    world_model: &Path,
    options: LoadOptions,
) -> Result<(Encoder, OnnxWorldModel)> {
    let enc = Encoder::load_in(encoder, options.arithmetic)?;
    let wm = OnnxWorldModel::load_with(world_model, options)?;
    check_pair(enc.info(), wm.info())?;
    Ok((enc, wm))
}

/// Checks that a world model consumes the tokens an encoder makes.
pub fn check_pair(enc: &ModelInfo, wm: &ModelInfo) -> Result<()> {
    match token_difference(enc, wm) {
        None => Ok(()),
        Some(("plan8.tokenizer_id", ..)) => Err(ModelError::TokenizerMismatch {
            encoder: enc.path.clone(),
            encoder_id: enc.tokenizer_id,
            world_model: wm.path.clone(),
            world_model_id: wm.tokenizer_id,
        }),
        Some((what, expected, found)) => Err(ModelError::Incompatible {
            encoder: enc.path.clone(),
            world_model: wm.path.clone(),
            what,
            expected,
            found,
        }),
    }
}

/// The first of tokens per frame, FSQ levels and tokenizer id in which two models' files
/// differ, as (key, `a`'s value, `b`'s value); `None` when they read the same tokens.
pub fn token_difference(a: &ModelInfo, b: &ModelInfo) -> Option<(&'static str, String, String)> {
    if a.tokens != b.tokens {
        return Some(("plan8.tokens", a.tokens.to_string(), b.tokens.to_string()));
    }
    if a.levels != b.levels {
        return Some((
            "plan8.levels",
            format!("{:?}", a.levels),
            format!("{:?}", b.levels),
        ));
    }
    if a.tokenizer_id != b.tokenizer_id {
        return Some((
            "plan8.tokenizer_id",
            format!("{:016x}", a.tokenizer_id),
            format!("{:016x}", b.tokenizer_id),
        ));
    }
    None
}
