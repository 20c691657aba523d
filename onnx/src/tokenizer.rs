//! The tokenizer (the paper's CompACT tokenizer; its ONNX file and type are the "encoder"):
//! camera bytes (u8 NHWC RGB) → pre-quantisation latents (tract) → tokens (FSQ of
//! `plan8-core`).

use std::path::Path;

use tract_onnx::pb::tensor_proto::DataType;
use tract_onnx::prelude::*;

use crate::contract::{Dim, ModelInfo, ModelKind, expect_tensor, graph_of, read_proto};
use crate::error::{ModelError, Result};
use crate::float::Arithmetic;
use crate::world_model::{check_arithmetic, optimise, output_f32};

/// A loaded, optimised encoder.
pub struct Encoder {
    info: ModelInfo,
    name: String,
    state: TypedSimpleState,
    arithmetic: Arithmetic,
}

impl Encoder {
    /// Loads `path`, checks it against the contract and optimises it for any batch size.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_in(path, Arithmetic::F32)
    }

    /// [`Encoder::load`], computing in `arithmetic` ([`Arithmetic::F16`] only for an f32
    /// export; the latents come back as f32 either way).
    pub fn load_in(path: &Path, arithmetic: Arithmetic) -> Result<Self> {
        let proto = read_proto(path)?;
        let info = ModelInfo::from_proto(path, &proto, ModelKind::Encoder)?;
        let arithmetic = check_arithmetic(&info, arithmetic)?;
        let (h, w) = info.image.unwrap_or((0, 0));
        let graph = graph_of(path, &proto)?;
        expect_tensor(
            path,
            graph,
            false,
            "image",
            DataType::Uint8,
            &[Dim::Batch, Dim::Fixed(h), Dim::Fixed(w), Dim::Fixed(3)],
        )?;
        expect_tensor(
            path,
            graph,
            true,
            "latents",
            DataType::Float,
            &[
                Dim::Batch,
                Dim::Fixed(info.tokens),
                Dim::Fixed(info.fsq.dims()),
            ],
        )?;
        let plan = optimise(path, &proto, None, arithmetic, |b| {
            vec![InferenceFact::dt_shape(
                u8::datum_type(),
                tvec![b, h.into(), w.into(), 3.into()],
            )]
        })?;
        let state = TypedSimpleState::new(&plan).map_err(|e| ModelError::Tract {
            path: path.to_path_buf(),
            stage: "plan",
            reason: format!("{e:#}"),
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            info,
            name,
            state,
            arithmetic,
        })
    }

    /// The checked metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The float type tract computes in (resolved: never [`Arithmetic::Auto`]).
    pub fn arithmetic(&self) -> Arithmetic {
        self.arithmetic
    }

    /// Bytes of one camera image (`H·W·3`).
    pub fn image_bytes(&self) -> usize {
        let (h, w) = self.info.image.unwrap_or((0, 0));
        h * w * 3
    }

    /// Runs the graph on `batch` images (`images.len() == batch·H·W·3`) and returns the latents
    /// (`batch × N × D`).
    pub fn latents(&mut self, images: &[u8], batch: usize) -> Result<Vec<f32>> {
        let (h, w) = self.info.image.unwrap_or((0, 0));
        if batch == 0 || images.len() != batch * self.image_bytes() {
            return Err(ModelError::Run {
                model: self.name.clone(),
                reason: format!(
                    "expected {batch} images of {h}x{w}x3 bytes ({} bytes), got {} bytes",
                    batch * self.image_bytes(),
                    images.len()
                ),
            });
        }
        let input = Tensor::from_shape(&[batch, h, w, 3], images).map_err(|e| self.run_err(e))?;
        let out = self
            .state
            .run(tvec![input.into()])
            .map_err(|e| self.run_err(e))?;
        output_f32(
            &self.name,
            &out,
            batch * self.info.tokens * self.info.fsq.dims(),
        )
    }

    /// Encodes `batch` images into `tokens` (`batch × N`).
    pub fn encode(&mut self, images: &[u8], batch: usize, tokens: &mut [u16]) -> Result<()> {
        if tokens.len() != batch * self.info.tokens {
            return Err(ModelError::Run {
                model: self.name.clone(),
                reason: format!(
                    "token buffer holds {} tokens, {batch} frames need {}",
                    tokens.len(),
                    batch * self.info.tokens
                ),
            });
        }
        let latents = self.latents(images, batch)?;
        self.info
            .fsq
            .quantize_batch(&latents, tokens)
            .map_err(|e| ModelError::Run {
                model: self.name.clone(),
                reason: e.to_string(),
            })
    }

    fn run_err(&self, e: impl std::fmt::Display) -> ModelError {
        ModelError::Run {
            model: self.name.clone(),
            reason: e.to_string(),
        }
    }
}
