//! A native forward pass for plan8's world model: the same function as the ONNX export, run
//! without a graph interpreter.
//!
//! Why it exists (measured, `cargo run --release -p plan8-onnx --example profile_ops`): the
//! shipped d32 world model is ~0.47 MFLOP per rollout row, and tract spends a 240-row call in
//! per-operator overhead rather than arithmetic: 271 nodes, the batched 8 × 16 · 16 × 32
//! attention products and their packing about a third of the call, broadcasting adaLN
//! multiplies and adds that tract runs on its generic (non-unicast) path another quarter; it
//! reaches ~10 % of its own matrix-product peak, and onnxruntime does no better on the graph
//! (`plan8_models.one_call`). Here the linear layers of a whole chunk of rows are single
//! matrix products on weights packed at load (the `gemm` module, which says why it is not a
//! library's), attention, layer norms and
//! activations are fused loops per row, and what depends only on the context (history
//! keys and values, the action's conditioning, every adaLN vector) is computed in
//! [`WorldModel::set_context`], not in every predict; the action's part is kept while the
//! actions repeat (the MaskGIT steps of one frame redraw only the history's mask).
//!
//! The weights are read from the ONNX file itself (the `weights` module; the export form it
//! reads is described in `onnx/CONTRACT.md`); the model is refused when the
//! graph is not the export form plan8 writes, and [`NativeWorldModel::load_with`] compares its
//! logits with tract's on probe inputs before returning it, so a file this module misreads is
//! an error at load time, never a silently different model. f32 exports only.

mod forward;
mod gemm;
mod weights;

use std::path::Path;

use plan8_core::{Action, HeadKind, WorldModel};

use crate::contract::{ModelInfo, ModelKind, read_proto};
use crate::error::{ModelError, Result};
use crate::world_model::{LoadOptions, OnnxWorldModel, Runtime};

use forward::{Context, Isa, Work};
use weights::Weights;

/// One lane's rows and buffers.
#[derive(Default)]
struct Lane {
    start: usize,
    len: usize,
    actions: Vec<[f32; 3]>,
    ctx: Context,
    work: Work,
}

/// The world model computed natively (see the [module docs](self)); implements
/// [`WorldModel`] like [`OnnxWorldModel`], with the same inputs and outputs.
pub struct NativeWorldModel {
    info: ModelInfo,
    name: String,
    weights: Weights,
    lanes: Vec<Lane>,
    lane_count: usize,
    head: HeadKind,
    isa: Isa,
}

/// Largest difference from tract's logits accepted at load, relative to the largest logit
/// (measured on the shipped model: about 1e-6).
pub const PARITY_TOLERANCE: f32 = 1e-4;

impl NativeWorldModel {
    /// Loads `path` with `options.lanes` lanes (`options.batch` and `options.arithmetic` are
    /// tract's and ignored: this runs f32), then checks it against tract on probe inputs.
    pub fn load_with(path: &Path, options: LoadOptions) -> Result<Self> {
        let m = Self::load_unchecked(path, options.lanes)?;
        let reference = OnnxWorldModel::load_with(
            path,
            LoadOptions {
                lanes: 1,
                batch: None,
                arithmetic: crate::Arithmetic::F32,
                runtime: Runtime::Tract,
            },
        )?;
        m.check_against(reference)
    }

    /// Loads `path` with `lanes` lanes without the parity check.
    fn load_unchecked(path: &Path, lanes: usize) -> Result<Self> {
        let proto = read_proto(path)?;
        let info = ModelInfo::from_proto(path, &proto, ModelKind::WorldModel)?;
        if info.precision != "f32" {
            return Err(ModelError::Native {
                path: path.to_path_buf(),
                reason: format!(
                    "plan8.precision is {}; the native runtime computes f32 exports only (run int8 in tract)",
                    info.precision
                ),
            });
        }
        let head = info.head.unwrap_or(HeadKind::Factorized);
        let width = head.width(&info.fsq);
        let mask_id = usize::from(info.fsq.codebook_size());
        let weights = weights::read(
            path,
            &proto,
            info.tokens,
            info.history.unwrap_or(0),
            width,
            mask_id,
        )?;
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            info,
            name,
            weights,
            lanes: Vec::new(),
            lane_count: lanes.max(1),
            head,
            isa: Isa::detect(),
        })
    }

    /// Compares this model's logits with `reference`'s on a fixed probe batch.
    fn check_against(mut self, mut reference: OnnxWorldModel) -> Result<Self> {
        let (n, tau, width) = (self.tokens(), self.history_len(), self.weights.width);
        let rows = 7;
        let mask = u16::try_from(self.weights.mask_id).unwrap_or(u16::MAX);
        // A fixed scatter of ids over the codebook (mask ids included) and of actions.
        let mut state = 0x9e37_79b9_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        let mut id = |masked: bool| -> u16 {
            let r = next();
            if masked && r % 3 == 0 {
                mask
            } else {
                (r % (u32::from(mask) + 1)) as u16
            }
        };
        let history: Vec<u16> = (0..rows * tau * n).map(|i| id(i % 11 == 0)).collect();
        let targets: Vec<u16> = (0..rows * n).map(|_| id(true)).collect();
        let actions: Vec<Action> = (0..rows)
            .map(|r| {
                Action::new(
                    0.3 * r as f32 - 0.9,
                    0.1 * r as f32 - 0.3,
                    0.2 - 0.07 * r as f32,
                )
            })
            .collect();
        let mut ours = vec![0.0; rows * n * width];
        let mut theirs = vec![0.0; rows * n * width];
        self.set_context(&history, &actions)?;
        self.predict(&targets, &mut ours)?;
        reference.set_context(&history, &actions)?;
        reference.predict(&targets, &mut theirs)?;
        let scale = theirs.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let diff = ours
            .iter()
            .zip(&theirs)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        if diff.is_nan() || diff > PARITY_TOLERANCE * scale {
            return Err(ModelError::Native {
                path: self.info.path.clone(),
                reason: format!(
                    "its logits differ from tract's by up to {diff:.3e} on probe inputs (largest logit {scale:.3}); the graph is not the export form this runtime reads"
                ),
            });
        }
        self.lanes.clear();
        Ok(self)
    }

    /// The checked metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// How many threads split a batch.
    pub fn lanes(&self) -> usize {
        self.lane_count
    }

    /// Multiply-adds per batch row of one predict call, counted from the layer sizes (the
    /// per-context work, done once per `set_context`, not included).
    pub fn fma_per_row(&self) -> f64 {
        let w = &self.weights;
        let (d, n, t) = (w.d, w.tokens, w.history * w.tokens);
        let per_block: usize = w
            .blocks
            .iter()
            .map(|b| {
                n * (b.qkv.inputs * b.qkv.outputs
                    + b.self_out.inputs * b.self_out.outputs
                    + b.cross_q.inputs * b.cross_q.outputs
                    + b.cross_out.inputs * b.cross_out.outputs
                    + b.fc.inputs * b.fc.outputs
                    + b.proj.inputs * b.proj.outputs)
                    + 2 * n * n * d
                    + 2 * n * t * d
            })
            .sum();
        (per_block + n * d * w.width) as f64
    }

    fn run_err(&self, reason: String) -> ModelError {
        ModelError::Run {
            model: self.name.clone(),
            reason,
        }
    }
}

impl WorldModel for NativeWorldModel {
    type Error = ModelError;

    fn tokens(&self) -> usize {
        self.info.tokens
    }

    fn history_len(&self) -> usize {
        self.info.history.unwrap_or(0)
    }

    fn head(&self) -> HeadKind {
        self.head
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
        let per = b.div_ceil(self.lane_count.min(b));
        let count = b.div_ceil(per);
        self.lanes.truncate(count);
        self.lanes.resize_with(count, Lane::default);
        let (weights, isa) = (&self.weights, self.isa);
        let results: Vec<std::result::Result<(), String>> = {
            let lanes = &mut self.lanes;
            for (i, lane) in lanes.iter_mut().enumerate() {
                lane.start = i * per;
                lane.len = per.min(b - lane.start);
                lane.actions.clear();
                lane.actions.extend(
                    actions[lane.start..lane.start + lane.len]
                        .iter()
                        .map(|a| a.to_array()),
                );
            }
            let run = |lane: &mut Lane| {
                let h = &history[lane.start * tau * n..(lane.start + lane.len) * tau * n];
                forward::set_context(isa, weights, h, &lane.actions, &mut lane.ctx)
            };
            on_lanes(lanes, &run)
        };
        match results.into_iter().find_map(|r| r.err()) {
            None => Ok(()),
            Some(e) => {
                // Some lanes may hold the new context and some the old: none is kept, so that a
                // predict before the next good context is an error rather than a mixed batch.
                self.lanes.clear();
                Err(self.run_err(e))
            }
        }
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        let (n, width) = (self.info.tokens, self.weights.width);
        let Some(b) = self.lanes.last().map(|c| c.start + c.len) else {
            return Err(self.run_err("predict called before set_context".into()));
        };
        if targets.len() != b * n || logits.len() != b * n * width {
            return Err(self.run_err(format!(
                "targets/logits hold {}/{} values, a batch of {b} needs {}/{}",
                targets.len(),
                logits.len(),
                b * n,
                b * n * width
            )));
        }
        let (weights, isa) = (&self.weights, self.isa);
        let mut jobs: Vec<(&mut Lane, &mut [f32])> = Vec::with_capacity(self.lanes.len());
        let mut rest = logits;
        for lane in self.lanes.iter_mut() {
            let (mine, tail) = rest.split_at_mut(lane.len * n * width);
            rest = tail;
            jobs.push((lane, mine));
        }
        let run = |(lane, out): &mut (&mut Lane, &mut [f32])| {
            let t = &targets[lane.start * n..(lane.start + lane.len) * n];
            let lane = &mut **lane;
            forward::predict(isa, weights, &lane.ctx, t, out, &mut lane.work)
        };
        let results = on_lanes(&mut jobs, &run);
        results
            .into_iter()
            .find_map(|r| r.err())
            .map_or(Ok(()), |e| Err(self.run_err(e)))
    }

    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        crate::lanes::for_each_chunk(self.lane_count, rows, work);
    }
}

/// Runs `job` on every item, the first on the caller's thread and each other on a scoped
/// thread of its own; returns the results in order.
fn on_lanes<T: Send>(
    items: &mut [T],
    job: &(dyn Fn(&mut T) -> std::result::Result<(), String> + Sync),
) -> Vec<std::result::Result<(), String>> {
    let Some((first, others)) = items.split_first_mut() else {
        return Vec::new();
    };
    if others.is_empty() {
        return vec![job(first)];
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = others
            .iter_mut()
            .map(|t| scope.spawn(move || job(t)))
            .collect();
        let mut out = vec![job(first)];
        for h in handles {
            // A panic in the forward pass is a bug; it is reported as a failed run.
            out.push(
                h.join()
                    .unwrap_or_else(|_| Err("a lane's thread panicked".into())),
            );
        }
        out
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    /// The target's baseline copy of the loops (the one aarch64 runs, and x86_64 without AVX2)
    /// computes what the copy this CPU picked does: the tests elsewhere run only the latter.
    #[test]
    fn baseline_loops_match_the_detected_ones() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/world_model_8tok.onnx");
        let mut m = NativeWorldModel::load_unchecked(&path, 2).unwrap();
        let rows = 9;
        let history: Vec<u16> = (0..rows * 32).map(|i| (i * 7919 % 64_001) as u16).collect();
        let targets: Vec<u16> = (0..rows * 8)
            .map(|i| {
                if i % 3 == 0 {
                    64_000
                } else {
                    (i * 104_729 % 64_000) as u16
                }
            })
            .collect();
        let actions: Vec<Action> = (0..rows)
            .map(|r| Action::new(0.2 * r as f32 - 0.8, 0.05 * r as f32, 0.3 - 0.1 * r as f32))
            .collect();
        let mut run = |isa: Isa| {
            m.isa = isa;
            m.lanes.clear(); // nothing of the other copy's context is kept
            let mut out = vec![0.0; rows * 8 * 39];
            m.set_context(&history, &actions).unwrap();
            m.predict(&targets, &mut out).unwrap();
            out
        };
        let detected = run(Isa::detect());
        let baseline = run(Isa::Baseline);
        let worst = detected
            .iter()
            .zip(&baseline)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(baseline.iter().all(|v| v.is_finite()));
        assert!(
            worst <= 1e-4,
            "baseline and detected loops differ by {worst}"
        );
    }
}
