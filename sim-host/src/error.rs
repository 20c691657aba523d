//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in the simulator. Every message says what was expected and
/// what was found.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The link to the other node failed or the peer refused us.
    #[error("{0}")]
    Link(String),
    /// A model (tokenizer or world model) does not fit what the caller needs.
    #[error("model: {0}")]
    Model(String),
    /// Loading or running an ONNX model failed.
    #[error("model: {0}")]
    Onnx(#[from] plan8_onnx::ModelError),
    /// The planner failed (its world model, a shape, a configuration).
    #[error("planning: {0}")]
    Plan(#[from] plan8_core::PlanError<plan8_onnx::ModelError>),
    /// A token frame or goal that does not fit the tokenizer's FSQ code.
    #[error("tokens: {0}")]
    Fsq(#[from] plan8_core::FsqError),
    /// A CEM configuration outside what the planner supports.
    #[error("search: {0}")]
    Cem(#[from] plan8_core::cem::CemConfigError),
    /// The camera's protocol state machine refused a message or gave up on the planner.
    #[error("camera session: {0}")]
    Camera(#[from] plan8_core::camera::CameraError),
    /// A message that cannot be framed for the wire.
    #[error("wire: {0}")]
    Wire(#[from] plan8_core::wire::WireError),
    /// The planner node cannot be built from its models and configuration.
    #[error("planner node: {0}")]
    NodeSetup(#[from] plan8_firmware_host::NodeSetupError),
    /// An operating-system link (pipe, pty, process) failed.
    #[error("{what}: {source}")]
    LinkIo {
        /// What was being done.
        what: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A `--link-faults` or link specification that cannot be parsed.
    #[error("invalid link spec `{spec}`: {reason}")]
    InvalidLinkSpec {
        /// The text given.
        spec: String,
        /// What is wrong and what is expected.
        reason: String,
    },
    /// A camera resolution outside the supported range.
    #[error("camera resolution must be between 8x8 and 1024x1024 pixels, got {width}x{height}")]
    InvalidResolution {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// A camera parameter (field of view, mounting height) outside its range.
    #[error("camera {name} must be in {expected}, got {found}")]
    InvalidCamera {
        /// Which parameter.
        name: &'static str,
        /// The accepted range, in words.
        expected: &'static str,
        /// The value given.
        found: f32,
    },
    /// A pose with a NaN or infinite component.
    #[error("pose must be finite, got x={x_m} y={y_m} yaw={yaw_rad}")]
    NonFinitePose {
        /// x in metres.
        x_m: f32,
        /// y in metres.
        y_m: f32,
        /// yaw in radians.
        yaw_rad: f32,
    },
    /// A robot placed where its disk overlaps a landmark or a wall.
    #[error(
        "robot of radius {radius_m} m cannot stand at ({x_m}, {y_m}): it overlaps a landmark or lies outside the walls"
    )]
    PoseNotFree {
        /// x in metres.
        x_m: f32,
        /// y in metres.
        y_m: f32,
        /// Robot radius in metres.
        radius_m: f32,
    },
    /// No free pose was found in a world (only possible with hand-made, overfull worlds).
    #[error("no free pose for a robot of radius {radius_m} m found after {attempts} attempts")]
    NoFreePose {
        /// Robot radius in metres.
        radius_m: f32,
        /// How many candidates were tried.
        attempts: u32,
    },
    /// A hand-made landmark that is invalid (size, position, not finite).
    #[error("landmark {index} is invalid: {reason}")]
    InvalidLandmark {
        /// Index in the list given.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// An output buffer of the wrong size.
    #[error("buffer must hold {expected} bytes, got {found}")]
    BufferSize {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        found: usize,
    },
    /// Two frames or trajectories that must have the same shape do not.
    #[error("{what}: expected {expected}, found {found}")]
    ShapeMismatch {
        /// What was compared.
        what: &'static str,
        /// The expected size or shape.
        expected: String,
        /// The size or shape found.
        found: String,
    },
    /// A metric called with too few poses.
    #[error("{metric} needs at least {needed} poses, got {found}")]
    TooFewPoses {
        /// Which metric.
        metric: &'static str,
        /// Minimum number of poses.
        needed: usize,
        /// Number given.
        found: usize,
    },
    /// A metric input with a NaN or infinite coordinate.
    #[error("{metric}: pose {index} is not finite")]
    NonFiniteInput {
        /// Which metric.
        metric: &'static str,
        /// Index of the offending pose.
        index: usize,
    },
    /// Invalid dataset or split parameters.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file that could not be parsed or produced.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A dataset file with unexpected content.
    #[error("{path}: {reason}")]
    BadDataset {
        /// The file.
        path: PathBuf,
        /// What was expected and what was found.
        reason: String,
    },
    /// A PNG that could not be encoded.
    #[error("{path}: PNG encoding failed: {source}")]
    Png {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: png::EncodingError,
    },
}

impl SimError {
    /// Wraps an I/O error of a link with what was being done.
    pub fn link_io(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::LinkIo {
            what: what.into(),
            source,
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;
