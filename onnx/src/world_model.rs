//! The world model on tract, behind `plan8_core`'s [`WorldModel`] trait.

use std::path::Path;

use plan8_core::{Action, HeadKind, WorldModel};
use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::format_err;

use crate::contract::{Dim, ModelInfo, ModelKind, expect_tensor, graph_of, read_proto};
use crate::error::{ModelError, Result};
use crate::float::{self, Arithmetic};
use crate::lanes::{Lanes, Plans, fma_per_run};
use crate::locator::OnnxGoalLocator;
use crate::native::NativeWorldModel;

/// Parses `proto` with tract, sets the input facts that `facts` builds from the batch
/// dimension (symbolic `B` when `batch` is `None`), translates it to `arithmetic`, optimises it
/// and returns the runnable plan.
pub(crate) fn optimise(
    path: &Path,
    proto: &pb::ModelProto,
    batch: Option<usize>,
    arithmetic: Arithmetic,
    facts: impl Fn(TDim) -> Vec<InferenceFact>,
) -> Result<Arc<TypedSimplePlan>> {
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
    let batch: TDim = match batch {
        Some(b) => b.into(),
        None => model.symbols.sym("B").into(),
    };
    for (i, f) in facts(batch).into_iter().enumerate() {
        model.set_input_fact(i, f).map_err(tract_err("parse"))?;
    }
    let typed = model.into_typed().map_err(tract_err("type"))?;
    let typed = match arithmetic {
        Arithmetic::F32 | Arithmetic::Auto => typed,
        Arithmetic::F16 => float::to_f16(typed).map_err(tract_err("translate to f16"))?,
    };
    typed
        .into_optimized()
        .map_err(tract_err("optimise"))?
        .into_runnable()
        .map_err(tract_err("plan"))
}

/// What `arithmetic` means for this export ([`Arithmetic::resolve`]); refuses f16 on an export
/// that is not f32 (an int8 file is already quantised).
pub(crate) fn check_arithmetic(info: &ModelInfo, arithmetic: Arithmetic) -> Result<Arithmetic> {
    if arithmetic == Arithmetic::F16 && info.precision != "f32" {
        return Err(ModelError::Metadata {
            path: info.path.clone(),
            key: "plan8.precision",
            expected: "f32 (f16 arithmetic translates an f32 export)".into(),
            found: info.precision.clone(),
        });
    }
    Ok(arithmetic.resolve(&info.precision))
}

/// Copies the single f32 output of a run, checking its length.
pub(crate) fn output_f32(model: &str, out: &TVec<TValue>, expected: usize) -> Result<Vec<f32>> {
    let mut v = vec![0.0; expected];
    copy_output_f32(model, out, &mut v)?;
    Ok(v)
}

/// Copies the single f32 (or f16, converted) output of a run into `into`, which must be
/// exactly its size.
fn copy_output_f32(model: &str, out: &TVec<TValue>, into: &mut [f32]) -> Result<()> {
    let run = |reason: String| ModelError::Run {
        model: model.to_string(),
        reason,
    };
    let t = out
        .first()
        .ok_or_else(|| run("the graph produced no output".into()))?;
    let size_err = |len: usize, shape: &[usize]| {
        run(format!(
            "output has {len} values, expected {} (shape {shape:?})",
            into.len()
        ))
    };
    if t.datum_type() == f16::datum_type() {
        let view = t
            .to_plain_array_view::<f16>()
            .map_err(|e| run(format!("output is not f16: {e}")))?;
        if view.len() != into.len() {
            return Err(size_err(view.len(), view.shape()));
        }
        into.iter_mut()
            .zip(view.iter())
            .for_each(|(d, v)| *d = half::f16::to_f32(*v));
        return Ok(());
    }
    let view = t
        .to_plain_array_view::<f32>()
        .map_err(|e| run(format!("output is not f32: {e}")))?;
    if view.len() != into.len() {
        return Err(size_err(view.len(), view.shape()));
    }
    match view.as_slice() {
        Some(s) => into.copy_from_slice(s),
        None => into.iter_mut().zip(view.iter()).for_each(|(d, &v)| *d = v),
    }
    Ok(())
}

/// A loaded world model, ready to be driven by the planner.
///
/// It runs on one of two engines ([`Runtime`]): tract, or plan8's native forward pass
/// ([`NativeWorldModel`], f32 exports of plan8's export form only, checked when loaded against
/// the logits the file records, or tract's). On tract a batch is split into contiguous chunks, one per lane; the lanes (tract
/// states sharing one plan) run at the same time, lane 0 on the caller's thread. Each chunk's
/// input tensors are refilled in place, so after the first plan no call allocates an input of
/// ours.
pub struct OnnxWorldModel {
    info: ModelInfo,
    name: String,
    engine: Engine,
    width: usize,
    fma_per_row: Option<f64>,
    arithmetic: Arithmetic,
    fallback: Option<String>,
    /// The goal locator the planner's prior asks (`WorldModel::locate_goal`), if any.
    locator: Option<OnnxGoalLocator>,
}

/// What computes the model. (One per loaded model, moved only when it is built: the size
/// difference between the variants costs nothing.)
#[allow(clippy::large_enum_variant)]
enum Engine {
    Tract { lanes: Lanes, chunks: Vec<Chunk> },
    Native(NativeWorldModel),
}

/// Which engine computes a world model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Runtime {
    /// The native forward pass for an f32 export computed in f32 when it reads the file (and
    /// matches tract on the probe inputs); tract otherwise (int8, f16 arithmetic, other graphs).
    Auto,
    /// tract, always.
    Tract,
    /// The native forward pass, or an error saying why not.
    Native,
}

impl Runtime {
    /// Every runtime, in the order `--help` lists them.
    pub const ALL: [Runtime; 3] = [Runtime::Auto, Runtime::Tract, Runtime::Native];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Runtime::Auto => "auto",
            Runtime::Tract => "tract",
            Runtime::Native => "native",
        }
    }
}

impl std::str::FromStr for Runtime {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("runtime `{s}`: expected auto, tract or native"))
    }
}

/// One lane's share of the batch: rows `start..start + len`, and its input tensors (kept
/// between calls and refilled in place, see [`refill`]).
#[derive(Default)]
struct Chunk {
    start: usize,
    len: usize,
    history: Option<Arc<Tensor>>,
    actions: Option<Arc<Tensor>>,
    targets: Option<Arc<Tensor>>,
}

/// Puts `values` in `slot` as a tensor of `shape`. Once tract has run a tensor that a node
/// reads it holds no reference to it, so the one in `slot` is refilled in place when its shape
/// matches; a new one is made the first time, when the shape changes, or when tract still
/// holds the tensor (an input no node reads is never released).
fn refill<T: Datum + Copy>(
    slot: &mut Option<Arc<Tensor>>,
    shape: &[usize],
    values: impl Iterator<Item = T> + Clone,
) -> TractResult<()> {
    if let Some(t) = slot.as_mut().and_then(Arc::get_mut)
        && t.shape() == shape
        && let Some(dst) = t.to_plain_array_view_mut::<T>()?.as_slice_mut()
    {
        dst.iter_mut().zip(values).for_each(|(d, v)| *d = v);
        return Ok(());
    }
    let v: Vec<T> = values.collect();
    *slot = Some(Arc::new(Tensor::from_shape(shape, &v)?));
    Ok(())
}

/// The lanes a model gets when the caller does not say: one per core the OS offers, at most 4.
pub fn default_lanes() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(4))
}

/// How a world model is loaded for running.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoadOptions {
    /// Tract states that split each batch between them, each on its own thread (at least 1).
    pub lanes: usize,
    /// The batch size the caller will mostly run, if it knows it (the planner's `B`): each
    /// lane then also gets a plan optimised for exactly its chunk of that batch. Every other
    /// size still runs, on the plan for any batch.
    pub batch: Option<usize>,
    /// The float type tract computes in ([`Arithmetic::F16`] only for an f32 export;
    /// [`Arithmetic::Auto`] picks it where the CPU has native f16).
    pub arithmetic: Arithmetic,
    /// Which engine computes the model.
    pub runtime: Runtime,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            lanes: default_lanes(),
            batch: None,
            arithmetic: Arithmetic::F32,
            runtime: Runtime::Auto,
        }
    }
}

impl OnnxWorldModel {
    /// Loads `path` with the default [`LoadOptions`]; see [`OnnxWorldModel::load_with`].
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, LoadOptions::default())
    }

    /// Loads `path`, checks it against the contract, optimises it for any batch size (and for
    /// `options.batch`'s chunk size) and starts `options.lanes` tract states that split each
    /// batch between them.
    pub fn load_with(path: &Path, options: LoadOptions) -> Result<Self> {
        let proto = read_proto(path)?;
        let info = ModelInfo::from_proto(path, &proto, ModelKind::WorldModel)?;
        let arith = check_arithmetic(&info, options.arithmetic)?;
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
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let native_fits = arith == Arithmetic::F32 && info.precision == "f32";
        let mut fallback = None;
        match options.runtime {
            Runtime::Tract => {}
            Runtime::Native if options.arithmetic == Arithmetic::F16 => {
                return Err(ModelError::Native {
                    path: path.to_path_buf(),
                    reason: "it computes in f32; f16 arithmetic runs on tract (--runtime tract)"
                        .into(),
                });
            }
            Runtime::Native => {
                // With `Arithmetic::Auto` the native pass is asked for by name: it computes f32.
                let m = NativeWorldModel::load_with(path, options)?;
                return Ok(Self::native(info, name, width, m));
            }
            Runtime::Auto if !native_fits => {
                fallback = Some(format!(
                    "tract: the native runtime computes f32 exports in f32, this is {} computed in {}",
                    info.precision,
                    arith.name()
                ));
            }
            Runtime::Auto => match NativeWorldModel::load_with(path, options) {
                Ok(m) => return Ok(Self::native(info, name, width, m)),
                Err(e) => fallback = Some(format!("tract, because {e}")),
            },
        }
        let facts = |b: TDim| {
            vec![
                InferenceFact::dt_shape(i64::datum_type(), tvec![b.clone(), tau.into(), n.into()]),
                InferenceFact::dt_shape(f32::datum_type(), tvec![b.clone(), 3.into()]),
                InferenceFact::dt_shape(i64::datum_type(), tvec![b, n.into()]),
            ]
        };
        let lanes = options.lanes.max(1);
        let any = optimise(path, &proto, None, arith, facts)?;
        let fixed = match options.batch {
            Some(b) if b > 0 => {
                // The chunk size `set_context` gives every lane but maybe the last.
                let chunk = b.div_ceil(lanes.min(b));
                Some((chunk, optimise(path, &proto, Some(chunk), arith, facts)?))
            }
            _ => None,
        };
        let fma_per_row = fixed
            .as_ref()
            .and_then(|(chunk, p)| Some(fma_per_run(p)? as f64 / *chunk as f64));
        let plans = Plans { any, fixed };
        let lanes = Lanes::new(&plans, lanes).map_err(|e| ModelError::Tract {
            path: path.to_path_buf(),
            stage: "plan",
            reason: format!("{e:#}"),
        })?;
        Ok(Self {
            info,
            name,
            engine: Engine::Tract {
                lanes,
                chunks: Vec::new(),
            },
            width,
            fma_per_row,
            arithmetic: arith,
            fallback,
            locator: None,
        })
    }

    fn native(info: ModelInfo, name: String, width: usize, m: NativeWorldModel) -> Self {
        Self {
            info,
            name,
            width,
            fma_per_row: Some(m.fma_per_row()),
            arithmetic: Arithmetic::F32,
            engine: Engine::Native(m),
            fallback: None,
            locator: None,
        }
    }

    /// The model with `locator` answering [`WorldModel::locate_goal`]; refused unless it reads
    /// the same tokens (tokenizer id, tokens per frame, FSQ levels).
    pub fn with_goal_locator(mut self, locator: OnnxGoalLocator) -> Result<Self> {
        crate::locator::check_beside(&self.info, locator.info())?;
        self.locator = Some(locator);
        Ok(self)
    }

    /// The goal locator, if one was given.
    pub fn goal_locator(&self) -> Option<&OnnxGoalLocator> {
        self.locator.as_ref()
    }

    /// The engine that computes this model.
    pub fn runtime(&self) -> Runtime {
        match self.engine {
            Engine::Tract { .. } => Runtime::Tract,
            Engine::Native(_) => Runtime::Native,
        }
    }

    /// Why [`Runtime::Auto`] chose tract, when it did (for the binaries to print).
    pub fn fallback(&self) -> Option<&str> {
        self.fallback.as_deref()
    }

    /// Multiply-adds per batch row (one rollout, one call): on tract counted by its cost model
    /// on the fixed-batch plan (`None` when the model was loaded without a batch size), on the
    /// native runtime from the layer sizes, without the per-context work.
    pub fn fma_per_row(&self) -> Option<f64> {
        self.fma_per_row
    }

    /// How many lanes (threads) split a batch between them.
    pub fn lanes(&self) -> usize {
        match &self.engine {
            Engine::Tract { lanes, .. } => lanes.count(),
            Engine::Native(m) => m.lanes(),
        }
    }

    /// The checked metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The float type tract computes in (resolved: never [`Arithmetic::Auto`]).
    pub fn arithmetic(&self) -> Arithmetic {
        self.arithmetic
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

    fn goal_in_history(&self) -> bool {
        self.info.goal_in_history
    }

    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        self.locator.as_ref()?.locate(now, goal)
    }

    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<()> {
        let (n, tau, b) = (self.info.tokens, self.history_len(), actions.len());
        let (lanes, chunks) = match &mut self.engine {
            Engine::Native(m) => return m.set_context(history, actions),
            Engine::Tract { lanes, chunks } => (lanes, chunks),
        };
        if b == 0 || history.len() != b * tau * n {
            return Err(ModelError::Run {
                model: self.name.clone(),
                reason: format!(
                    "history has {} tokens, {b} rollouts need {}",
                    history.len(),
                    b * tau * n
                ),
            });
        }
        let per = b.div_ceil(lanes.count().min(b));
        let count = b.div_ceil(per);
        chunks.truncate(count);
        chunks.resize_with(count, Chunk::default);
        for (i, c) in chunks.iter_mut().enumerate() {
            c.start = i * per;
            c.len = per.min(b - c.start);
            let rows = c.start..c.start + c.len;
            let h = &history[rows.start * tau * n..rows.end * tau * n];
            let a = actions[rows].iter().flat_map(|a| a.to_array());
            let arithmetic = self.arithmetic;
            refill(
                &mut c.history,
                &[c.len, tau, n],
                h.iter().map(|&t| i64::from(t)),
            )
            .and_then(|()| match arithmetic {
                Arithmetic::F16 => refill(&mut c.actions, &[c.len, 3], a.map(f16::from_f32)),
                Arithmetic::F32 | Arithmetic::Auto => refill(&mut c.actions, &[c.len, 3], a),
            })
            .map_err(|e| ModelError::Run {
                model: self.name.clone(),
                reason: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// One chunk per lane, the first on the caller's thread and the others on scoped threads
    /// (`bench-plan`: MaskGIT sampling, 18 % of an NWM plan on one thread, runs on both cores).
    /// A scoped thread is spawned per call (tens of microseconds, and an allocation, as tract's
    /// own runs make per call today); handing the chunks to the lanes' own worker threads would
    /// avoid both.
    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        crate::lanes::for_each_chunk(self.lanes(), rows, work);
    }

    /// On the native runtime only the masked positions' logits
    /// ([`NativeWorldModel`]'s `predict_masked`); tract computes every position.
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        match &mut self.engine {
            Engine::Native(m) => m.predict_masked(targets, logits),
            Engine::Tract { .. } => self.predict(targets, logits),
        }
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        let (n, width) = (self.info.tokens, self.width);
        let name = &self.name;
        let run_err = |reason: String| ModelError::Run {
            model: name.clone(),
            reason,
        };
        let (lanes, chunks) = match &mut self.engine {
            Engine::Native(m) => return m.predict(targets, logits),
            Engine::Tract { lanes, chunks } => (lanes, chunks),
        };
        let Some(b) = chunks.last().map(|c| c.start + c.len) else {
            return Err(run_err("predict called before set_context".into()));
        };
        if targets.len() != b * n || logits.len() != b * n * width {
            return Err(run_err(format!(
                "targets/logits hold {}/{} values, a batch of {b} needs {}/{}",
                targets.len(),
                logits.len(),
                b * n,
                b * n * width
            )));
        }
        for c in chunks.iter_mut() {
            let rows = &targets[c.start * n..(c.start + c.len) * n];
            refill(
                &mut c.targets,
                &[c.len, n],
                rows.iter().map(|&t| i64::from(t)),
            )
            .map_err(|e| run_err(e.to_string()))?;
        }
        let chunks = &*chunks;
        let jobs = chunks.iter().map(|c| {
            [&c.history, &c.actions, &c.targets]
                .into_iter()
                .flatten()
                .map(|t| t.clone().into_tvalue())
                .collect()
        });
        lanes
            .run(jobs, |i, out| {
                let c = &chunks[i];
                let dst = &mut logits[c.start * n * width..(c.start + c.len) * n * width];
                copy_output_f32(name, &out, dst).map_err(|e| format_err!("{e}"))
            })
            .map_err(|e| run_err(format!("{e:#}")))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    fn pointers(m: &OnnxWorldModel) -> Vec<*const Tensor> {
        let Engine::Tract { chunks, .. } = &m.engine else {
            panic!("not on tract");
        };
        chunks
            .iter()
            .flat_map(|c| [&c.history, &c.actions, &c.targets])
            .map(|t| t.as_ref().map_or(std::ptr::null(), Arc::as_ptr))
            .collect()
    }

    /// On the shipped model, which reads every input. (tract never releases an input that no
    /// node reads, such as the synthetic model's `history`; `refill` then allocates anew.)
    #[test]
    fn input_tensors_are_refilled_in_place_not_reallocated() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/world_model_8tok.onnx");
        let options = LoadOptions {
            lanes: 2,
            batch: Some(6),
            runtime: Runtime::Tract,
            ..Default::default()
        };
        let mut m = OnnxWorldModel::load_with(&path, options).unwrap();
        let step = |m: &mut OnnxWorldModel, t: u16| {
            m.set_context(&[t; 6 * 32], &[Action::STOP; 6]).unwrap();
            let mut logits = vec![0.0; 6 * 8 * 39];
            m.predict(&[t; 48], &mut logits).unwrap();
            m.predict(&[t + 1; 48], &mut logits).unwrap();
        };
        step(&mut m, 1);
        let first = pointers(&m);
        assert_eq!(first.len(), 6);
        assert!(first.iter().all(|p| !p.is_null()));
        step(&mut m, 2);
        assert_eq!(pointers(&m), first, "a tensor was allocated anew");
        // Another batch size changes the chunks' shapes: new tensors, still correct sizes.
        m.set_context(&[3; 4 * 32], &[Action::STOP; 4]).unwrap();
        let mut logits = vec![0.0; 4 * 8 * 39];
        m.predict(&[3; 32], &mut logits).unwrap();
        assert!(logits.iter().all(|v| v.is_finite()));
    }
}
