//! The world model on tract, behind `plan8_core`'s [`WorldModel`] trait.

use std::path::Path;

use plan8_core::{Action, HeadKind, WorldModel};
use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;
use tract_onnx::prelude::*;

use crate::contract::{Dim, ModelInfo, ModelKind, expect_tensor, graph_of, read_proto};
use crate::error::{ModelError, Result};

/// Parses `proto` with tract, sets the input facts that `facts` builds from the symbolic batch
/// dimension, optimises and plans it, and returns a reusable state.
pub(crate) fn optimise(
    path: &Path,
    proto: &pb::ModelProto,
    facts: impl Fn(TDim) -> Vec<InferenceFact>,
) -> Result<TypedSimpleState> {
    let tract_err = |stage: &'static str| {
        move |e: TractError| ModelError::Tract {
            path: path.to_path_buf(),
            stage,
            reason: format!("{e:#}"),
        }
    };
    let mut model = tract_onnx::onnx()
        .model_for_proto_model(proto)
        .map_err(tract_err("parse"))?;
    let batch: TDim = model.symbols.sym("B").into();
    for (i, f) in facts(batch).into_iter().enumerate() {
        model.set_input_fact(i, f).map_err(tract_err("parse"))?;
    }
    let plan = model
        .into_optimized()
        .map_err(tract_err("optimise"))?
        .into_runnable()
        .map_err(tract_err("plan"))?;
    TypedSimpleState::new(&plan).map_err(tract_err("plan"))
}

/// Copies the single f32 output of a run, checking its length.
pub(crate) fn output_f32(model: &str, out: &TVec<TValue>, expected: usize) -> Result<Vec<f32>> {
    let mut v = Vec::with_capacity(expected);
    copy_output_f32(model, out, &mut v, expected)?;
    Ok(v)
}

fn copy_output_f32(
    model: &str,
    out: &TVec<TValue>,
    into: &mut Vec<f32>,
    expected: usize,
) -> Result<()> {
    let run = |reason: String| ModelError::Run {
        model: model.to_string(),
        reason,
    };
    let t = out
        .first()
        .ok_or_else(|| run("the graph produced no output".into()))?;
    let view = t
        .to_plain_array_view::<f32>()
        .map_err(|e| run(format!("output is not f32: {e}")))?;
    if view.len() != expected {
        return Err(run(format!(
            "output has {} values, expected {expected} (shape {:?})",
            view.len(),
            view.shape()
        )));
    }
    into.clear();
    into.extend(view.iter().copied());
    Ok(())
}

/// A loaded world model, ready to be driven by the planner.
pub struct OnnxWorldModel {
    info: ModelInfo,
    name: String,
    state: TypedSimpleState,
    width: usize,
    history: Option<Tensor>,
    actions: Option<Tensor>,
    batch: usize,
    targets_i64: Vec<i64>,
    logits: Vec<f32>,
}

impl OnnxWorldModel {
    /// Loads `path`, checks it against the contract and optimises it for any batch size.
    pub fn load(path: &Path) -> Result<Self> {
        let proto = read_proto(path)?;
        let info = ModelInfo::from_proto(path, &proto, ModelKind::WorldModel)?;
        let (n, tau) = (info.tokens, info.history.unwrap_or(0));
        let width = info.head.unwrap_or(HeadKind::Factorized).width(&info.fsq);
        let graph = graph_of(path, &proto)?;
        expect_tensor(
            path,
            graph,
            false,
            "history",
            DataType::Int64,
            &[Dim::Batch, Dim::Fixed(tau), Dim::Fixed(n)],
        )?;
        expect_tensor(
            path,
            graph,
            false,
            "action",
            DataType::Float,
            &[Dim::Batch, Dim::Fixed(3)],
        )?;
        expect_tensor(
            path,
            graph,
            false,
            "targets",
            DataType::Int64,
            &[Dim::Batch, Dim::Fixed(n)],
        )?;
        expect_tensor(
            path,
            graph,
            true,
            "logits",
            DataType::Float,
            &[Dim::Batch, Dim::Fixed(n), Dim::Fixed(width)],
        )?;
        // Input order as declared by the graph.
        let init: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let order: Vec<String> = graph
            .input
            .iter()
            .filter(|v| !init.contains(&v.name.as_str()))
            .map(|v| v.name.clone())
            .collect();
        if order != ["history", "action", "targets"] {
            return Err(ModelError::Tensor {
                path: path.into(),
                tensor: "inputs".into(),
                expected: "inputs in the order history, action, targets".into(),
                found: format!("{order:?}"),
            });
        }
        let state = optimise(path, &proto, |b| {
            vec![
                InferenceFact::dt_shape(i64::datum_type(), tvec![b.clone(), tau.into(), n.into()]),
                InferenceFact::dt_shape(f32::datum_type(), tvec![b.clone(), 3.into()]),
                InferenceFact::dt_shape(i64::datum_type(), tvec![b, n.into()]),
            ]
        })?;
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            info,
            name,
            state,
            width,
            history: None,
            actions: None,
            batch: 0,
            targets_i64: Vec::new(),
            logits: Vec::new(),
        })
    }

    /// The checked metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    fn run_err(&self, reason: String) -> ModelError {
        ModelError::Run {
            model: self.name.clone(),
            reason,
        }
    }
}

impl WorldModel for OnnxWorldModel {
    type Error = ModelError;

    fn tokens(&self) -> usize {
        self.info.tokens
    }

    fn history_len(&self) -> usize {
        self.info.history.unwrap_or(0)
    }

    fn head(&self) -> HeadKind {
        self.info.head.unwrap_or(HeadKind::Factorized)
    }

    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<()> {
        let (n, tau, b) = (self.info.tokens, self.history_len(), actions.len());
        if b == 0 || history.len() != b * tau * n {
            return Err(self.run_err(format!(
                "history has {} tokens, {b} rollouts need {}",
                history.len(),
                b * tau * n
            )));
        }
        let h: Vec<i64> = history.iter().map(|&t| i64::from(t)).collect();
        let a: Vec<f32> = actions.iter().flat_map(|a| a.to_array()).collect();
        self.history =
            Some(Tensor::from_shape(&[b, tau, n], &h).map_err(|e| self.run_err(e.to_string()))?);
        self.actions =
            Some(Tensor::from_shape(&[b, 3], &a).map_err(|e| self.run_err(e.to_string()))?);
        self.batch = b;
        Ok(())
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        let (n, b) = (self.info.tokens, self.batch);
        let (Some(h), Some(a)) = (self.history.clone(), self.actions.clone()) else {
            return Err(self.run_err("predict called before set_context".into()));
        };
        if targets.len() != b * n || logits.len() != b * n * self.width {
            return Err(self.run_err(format!(
                "targets/logits hold {}/{} values, a batch of {b} needs {}/{}",
                targets.len(),
                logits.len(),
                b * n,
                b * n * self.width
            )));
        }
        self.targets_i64.clear();
        self.targets_i64
            .extend(targets.iter().map(|&t| i64::from(t)));
        let t = Tensor::from_shape(&[b, n], &self.targets_i64)
            .map_err(|e| self.run_err(e.to_string()))?;
        let out = self
            .state
            .run(tvec![h.into(), a.into(), t.into()])
            .map_err(|e| self.run_err(e.to_string()))?;
        let mut buf = std::mem::take(&mut self.logits);
        let r = copy_output_f32(&self.name, &out, &mut buf, logits.len());
        if r.is_ok() {
            logits.copy_from_slice(&buf);
        }
        self.logits = buf;
        r
    }
}
