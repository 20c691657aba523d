//! Loads a goal locator file (onnx/CONTRACT.md, "Goal locator") into
//! [`plan8_core::locate::GoalLocator`], which computes it natively: a ReLU MLP of a few
//! thousand multiply-adds is not worth an inference engine on the planner board.
//!
//! The file is checked as the other models are (metadata, tensor names, types and shapes), its
//! dense layers are read from the initializers `layers.{i}.weight` (`[out, in]`) and
//! `layers.{i}.bias` (`[out]`), and the native outputs on the probe batch are compared with the
//! ones the exporter recorded (`plan8.reference_pose`), so that a graph of another form is
//! refused rather than computed wrongly.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use plan8_core::Action;
use plan8_core::locate::{GoalLocator, MAX_LAYERS, OUTPUTS};
use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;

use crate::contract::{Dim, expect_tensor, graph_of, read_proto};
use crate::error::{ModelError, Result};
use crate::native::weights::dense;
use crate::{ModelInfo, ModelKind};

/// The metadata key of the outputs recorded on the probe batch.
pub const REFERENCE_POSE_KEY: &str = "plan8.reference_pose";

/// Rows of the probe batch ([`probe_batch`]).
pub const PROBE_ROWS: usize = 5;

/// Largest difference allowed between a native output and the recorded one.
pub const PARITY_TOLERANCE: f32 = 1e-4;

/// The probe batch: row `r`, token `t` of the newest frame is `(r · 7919 + t · 104729 + 13)
/// mod K` and of the goal `(r · 15485863 + t · 32452843 + 7) mod K`, `K` the codebook size (as
/// `plan8_models.goal_locator.probe_batch`).
pub fn probe_batch(tokens: usize, codebook: u16) -> Vec<(Vec<u16>, Vec<u16>)> {
    let k = u64::from(codebook);
    (0..PROBE_ROWS as u64)
        .map(|r| {
            let row = |a: u64, b: u64, c: u64| -> Vec<u16> {
                (0..tokens as u64)
                    .map(|t| ((r * a + t * b + c) % k) as u16)
                    .collect()
            };
            (row(7919, 104_729, 13), row(15_485_863, 32_452_843, 7))
        })
        .collect()
}

/// A loaded goal locator and its file's metadata.
#[derive(Clone, Debug)]
pub struct OnnxGoalLocator {
    info: ModelInfo,
    locator: GoalLocator<Vec<f32>>,
}

impl OnnxGoalLocator {
    /// Loads and checks `path` (see the module's documentation).
    pub fn load(path: &Path) -> Result<Self> {
        let proto = read_proto(path)?;
        let info = ModelInfo::from_proto(path, &proto, ModelKind::GoalLocator)?;
        let graph = graph_of(path, &proto)?;
        let n = info.tokens;
        for name in ["now", "goal"] {
            expect_tensor(
                path,
                graph,
                false,
                name,
                DataType::Int64,
                &[Dim::Batch, Dim::Fixed(n)],
            )?;
        }
        expect_tensor(
            path,
            graph,
            true,
            "pose",
            DataType::Float,
            &[Dim::Batch, Dim::Fixed(OUTPUTS)],
        )?;
        let refuse = |reason: String| ModelError::Native {
            path: path.to_path_buf(),
            reason,
        };
        let (widths, weights) = read_layers(graph).map_err(refuse)?;
        let locator = GoalLocator::new(info.fsq, n, &widths, weights)
            .map_err(|e| refuse(format!("its layers: {e}")))?;
        let m = Self { info, locator };
        let recorded = proto
            .metadata_props
            .iter()
            .find(|p| p.key == REFERENCE_POSE_KEY)
            .ok_or_else(|| {
                refuse(format!(
                    "it records no {REFERENCE_POSE_KEY}, so the native computation cannot be checked against its graph (export it with python -m plan8_models.goal_locator)"
                ))
            })?;
        m.check_against(&recorded.value).map_err(refuse)?;
        Ok(m)
    }

    /// The file's metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The native locator.
    pub fn locator(&self) -> &GoalLocator<Vec<f32>> {
        &self.locator
    }

    /// Where the goal lies from `now` ([`GoalLocator::locate`]); `None` for frames of another
    /// length or tokens outside the codebook.
    pub fn locate(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        self.locator.locate(now, goal).ok()
    }

    fn check_against(&self, recorded: &str) -> std::result::Result<(), String> {
        let values: Vec<f32> = recorded
            .split(',')
            .map(|v| v.trim().parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| format!("its {REFERENCE_POSE_KEY} is not comma-separated numbers"))?;
        if values.len() != PROBE_ROWS * OUTPUTS {
            return Err(format!(
                "its {REFERENCE_POSE_KEY} holds {} values; the probe's {PROBE_ROWS} rows need {}",
                values.len(),
                PROBE_ROWS * OUTPUTS
            ));
        }
        let probe = probe_batch(self.info.tokens, self.info.fsq.codebook_size());
        for (r, (now, goal)) in probe.iter().enumerate() {
            let out = self
                .locator
                .outputs(now, goal)
                .map_err(|e| format!("the probe batch was refused: {e}"))?;
            for (k, (a, b)) in out.iter().zip(&values[r * OUTPUTS..]).enumerate() {
                let close = (a - b).abs() <= PARITY_TOLERANCE;
                if !close {
                    return Err(format!(
                        "on probe row {r}, output {k} the native computation gives {a} but the exporter recorded {b}: the graph is not the ReLU MLP this runtime computes"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The layer widths (inputs first) and weights in `plan8_core::locate`'s layout.
fn read_layers(graph: &pb::GraphProto) -> std::result::Result<(Vec<usize>, Vec<f32>), String> {
    let named: HashMap<&str, &pb::TensorProto> = graph
        .initializer
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    let mut widths = Vec::new();
    let mut weights = Vec::new();
    for i in 0..=MAX_LAYERS {
        let Some(w) = named.get(format!("layers.{i}.weight").as_str()) else {
            break;
        };
        let b = named
            .get(format!("layers.{i}.bias").as_str())
            .ok_or_else(|| format!("`layers.{i}.weight` has no `layers.{i}.bias`"))?;
        let (w, b) = (dense(w)?, dense(b)?);
        let (wd, wv, bd, bv) = (w.dims, w.values, b.dims, b.values);
        let (out, inp) = match (wd.as_slice(), bd.as_slice()) {
            (&[o, i_], &[ob]) if o == ob => (o, i_),
            _ => {
                return Err(format!(
                    "layer {i}: weight {wd:?} and bias {bd:?} do not make a dense layer"
                ));
            }
        };
        match widths.last() {
            None => widths.push(inp),
            Some(&prev) if prev == inp => {}
            Some(&prev) => {
                return Err(format!(
                    "layer {i} takes {inp} inputs but the layer before gives {prev}"
                ));
            }
        }
        widths.push(out);
        weights.extend_from_slice(&wv);
        weights.extend_from_slice(&bv);
    }
    if widths.is_empty() {
        return Err("no initializer `layers.0.weight`: not plan8's goal locator form".into());
    }
    Ok((widths, weights))
}

/// Checks that a goal locator reads the tokens a world model reads (tokens per frame, FSQ
/// levels, tokenizer id: [`crate::token_difference`]).
pub fn check_beside(world_model: &ModelInfo, locator: &ModelInfo) -> Result<()> {
    match crate::token_difference(world_model, locator) {
        None => Ok(()),
        Some((what, expected, found)) => Err(ModelError::LocatorMismatch {
            locator: locator.path.clone(),
            world_model: world_model.path.clone(),
            reason: format!("{what} is {found} but {expected} in"),
        }),
    }
}

/// Where a goal locator for `tokens`-token frames sits beside the models in `dir`:
/// `goal_locator_<N>tok.onnx` (the hosts' default; the file may not exist).
pub fn path_beside(dir: &Path, tokens: usize) -> PathBuf {
    dir.join(format!("goal_locator_{tokens}tok.onnx"))
}
