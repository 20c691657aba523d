//! Errors of loading and running models. Every message names the file (or model), the tensor
//! or metadata key, what was expected and what was found.

use std::path::PathBuf;

/// What went wrong with a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("{path}: cannot read the model file: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX model (truncated, corrupt, or another format).
    #[error(
        "{path}: not a valid ONNX model ({reason}); is the file truncated or of another format?"
    )]
    NotOnnx {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        reason: String,
    },
    /// A `plan8.*` metadata key is missing or has the wrong value.
    #[error("{path}: metadata `{key}`: expected {expected}, found {found}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What the contract requires.
        expected: String,
        /// What the file holds (`missing` when absent).
        found: String,
    },
    /// An input or output tensor has the wrong name, type or shape.
    #[error("{path}: tensor `{tensor}`: expected {expected}, found {found}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        tensor: String,
        /// What the contract requires.
        expected: String,
        /// What the graph declares.
        found: String,
    },
    /// The encoder and the world model were made with different tokenizers.
    #[error(
        "tokenizer mismatch: {encoder} has plan8.tokenizer_id {encoder_id:016x} but {world_model} has {world_model_id:016x}; the world model only understands tokens of its own tokenizer"
    )]
    TokenizerMismatch {
        /// The encoder file.
        encoder: PathBuf,
        /// Its tokenizer id.
        encoder_id: u64,
        /// The world-model file.
        world_model: PathBuf,
        /// Its tokenizer id.
        world_model_id: u64,
    },
    /// The encoder and the world model disagree on tokens per frame or FSQ levels.
    #[error("{world_model}: {what} is {found} but the encoder {encoder} has {expected}")]
    Incompatible {
        /// The encoder file.
        encoder: PathBuf,
        /// The world-model file.
        world_model: PathBuf,
        /// Which property.
        what: &'static str,
        /// The encoder's value.
        expected: String,
        /// The world model's value.
        found: String,
    },
    /// A goal locator and the world model it would sit beside read other tokens.
    #[error(
        "{locator}: {reason} the world model {world_model}; a goal locator only reads tokens of its own tokenizer"
    )]
    LocatorMismatch {
        /// The goal-locator file.
        locator: PathBuf,
        /// The world-model file.
        world_model: PathBuf,
        /// Which property differs, and how (`plan8.tokens is 16 but 8 in`).
        reason: String,
    },
    /// tract refused the graph while loading or optimising it.
    #[error("{path}: tract could not {stage} the model: {reason}")]
    Tract {
        /// The file.
        path: PathBuf,
        /// What tract was doing (`parse`, `type`, `translate to f16`, `optimise`, `plan`).
        stage: &'static str,
        /// tract's message.
        reason: String,
    },
    /// The native runtime cannot compute this file (not plan8's f32 export form, or its
    /// logits differ from tract's).
    #[error("{path}: the native world-model runtime refuses it: {reason}")]
    Native {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Running the model failed, or its inputs or outputs did not have the expected size.
    #[error("{model}: {reason}")]
    Run {
        /// The model's file name.
        model: String,
        /// What went wrong.
        reason: String,
    },
}

/// `Result` with [`ModelError`].
pub type Result<T> = std::result::Result<T, ModelError>;
