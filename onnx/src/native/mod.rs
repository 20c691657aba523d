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
//! logits on a fixed probe batch with a reference before returning it, so a file this module
//! misreads is an error at load time, never a silently different model. The reference is the
//! exporter's own logits on that batch where the file records them
//! ([`REFERENCE_LOGITS_KEY`], written by `plan8_models.export` with onnxruntime), else tract's,
//! computed at load. The recorded reference keeps tract out of the planner's process: a
//! load that runs tract touches ~11 MB more of its code and heap (`plan_fingerprint`'s peak
//! RSS 25.3 MB against 14.1 MB). f32 exports only.

mod forward;
mod gemm;
pub(crate) mod weights;

use std::path::Path;

use plan8_core::{Action, HeadKind, WorldModel};

use crate::contract::{ModelInfo, ModelKind, read_proto};
use crate::error::{ModelError, Result};
use crate::lane_pool::LanePool;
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
    pool: LanePool,
    head: HeadKind,
    isa: Isa,
    parity: ParityReference,
}

/// What a [`NativeWorldModel`]'s logits were compared with at load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParityReference {
    /// The exporter's logits on the probe batch, recorded in the file
    /// ([`REFERENCE_LOGITS_KEY`]).
    Recorded,
    /// tract's logits on the probe batch, computed at load (the file records none).
    Tract,
    /// Nothing yet (a model loaded for a test without its check).
    Unchecked,
}

/// The metadata key under which an exporter records the model's logits on the parity probe
/// batch: [`REFERENCE_FORMAT`], then 8 hexadecimal digits per logit (an f32's bits, most
/// significant digit first), `[PROBE_ROWS, N, width]` in row-major order. Optional; see
/// `onnx/CONTRACT.md`.
pub const REFERENCE_LOGITS_KEY: &str = "plan8.reference_logits";

/// The prefix of [`REFERENCE_LOGITS_KEY`]'s value, naming the probe batch it was computed on
/// (`probe1`: [`PROBE_ROWS`] rows drawn by the xorshift32 recipe of `probe_batch`, which
/// `plan8_models.export.probe_batch` repeats).
pub const REFERENCE_FORMAT: &str = "probe1:";

/// Rows of the parity probe batch.
pub const PROBE_ROWS: usize = 7;

/// Largest difference from tract's logits accepted at load, relative to the largest logit
/// (measured on the shipped model: about 1e-6).
pub const PARITY_TOLERANCE: f32 = 1e-4;

impl NativeWorldModel {
    /// Loads `path` with `options.lanes` lanes (`options.batch` and `options.arithmetic` are
    /// tract's and ignored: this runs f32), then checks its logits on the probe batch against
    /// the ones the file records, or against tract's where it records none
    /// ([`ParityReference`]).
    pub fn load_with(path: &Path, options: LoadOptions) -> Result<Self> {
        let (m, recorded) = Self::load_unchecked(path, options.lanes)?;
        match recorded {
            Some(logits) => m.check_against_recorded(&logits),
            None => {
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
        }
    }

    /// Loads `path` with `lanes` lanes without the parity check; also returns the reference
    /// logits the file records, if any (checked for their length).
    fn load_unchecked(path: &Path, lanes: usize) -> Result<(Self, Option<Vec<f32>>)> {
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
        let recorded = proto
            .metadata_props
            .iter()
            .find(|p| p.key == REFERENCE_LOGITS_KEY)
            .map(|p| parse_reference(&p.value, PROBE_ROWS * info.tokens * width))
            .transpose()
            .map_err(|reason| ModelError::Native {
                path: path.to_path_buf(),
                reason: format!("its {REFERENCE_LOGITS_KEY} metadata: {reason}"),
            })?;
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let m = Self {
            info,
            name,
            weights,
            lanes: Vec::new(),
            lane_count: lanes.max(1),
            pool: LanePool::new(lanes.max(1) - 1),
            head,
            isa: Isa::detect(),
            parity: ParityReference::Unchecked,
        };
        Ok((m, recorded))
    }

    /// The fixed probe batch of the parity check: `(history, targets, actions)` for
    /// [`PROBE_ROWS`] rows, ids scattered over the codebook (mask ids included) by xorshift32.
    fn probe_batch(&self) -> (Vec<u16>, Vec<u16>, Vec<Action>) {
        let (n, tau, rows) = (self.tokens(), self.history_len(), PROBE_ROWS);
        let mask = u16::try_from(self.weights.mask_id).unwrap_or(u16::MAX);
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
        (history, targets, actions)
    }

    /// This model's logits on the probe batch.
    fn probe_logits(&mut self) -> Result<Vec<f32>> {
        let (history, targets, actions) = self.probe_batch();
        let mut ours = vec![0.0; PROBE_ROWS * self.tokens() * self.weights.width];
        self.set_context(&history, &actions)?;
        self.predict(&targets, &mut ours)?;
        self.lanes.clear();
        Ok(ours)
    }

    /// Compares this model's logits with `reference`'s on the probe batch.
    fn check_against(mut self, mut reference: OnnxWorldModel) -> Result<Self> {
        let ours = self.probe_logits()?;
        let (history, targets, actions) = self.probe_batch();
        let mut theirs = vec![0.0; ours.len()];
        reference.set_context(&history, &actions)?;
        reference.predict(&targets, &mut theirs)?;
        self.accept_if_close(&ours, &theirs, "tract's")?;
        self.parity = ParityReference::Tract;
        Ok(self)
    }

    /// Compares this model's logits with the ones its file records for the probe batch.
    fn check_against_recorded(mut self, recorded: &[f32]) -> Result<Self> {
        let ours = self.probe_logits()?;
        self.accept_if_close(&ours, recorded, "the ones its exporter recorded")?;
        self.parity = ParityReference::Recorded;
        Ok(self)
    }

    /// An error unless `ours` lies within [`PARITY_TOLERANCE`] of `theirs` (relative to the
    /// largest of `theirs`); `whose` names them in the message.
    fn accept_if_close(&self, ours: &[f32], theirs: &[f32], whose: &str) -> Result<()> {
        let scale = theirs.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let diff = ours
            .iter()
            .zip(theirs)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        if ours.len() != theirs.len() || diff.is_nan() || diff > PARITY_TOLERANCE * scale {
            return Err(ModelError::Native {
                path: self.info.path.clone(),
                reason: format!(
                    "its logits differ from {whose} by up to {diff:.3e} on probe inputs (largest logit {scale:.3}); the graph is not the export form this runtime reads"
                ),
            });
        }
        Ok(())
    }

    /// What the logits were compared with at load.
    pub fn parity_reference(&self) -> ParityReference {
        self.parity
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
        let result = {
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
            on_lanes(&self.pool, lanes, &run)
        };
        match result {
            Ok(()) => Ok(()),
            Err(e) => {
                // Some lanes may hold the new context and some the old: none is kept, so that a
                // predict before the next good context is an error rather than a mixed batch.
                self.lanes.clear();
                Err(self.run_err(e))
            }
        }
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        self.predict_on_lanes(targets, logits, false)
    }

    /// Only the masked positions' logits, where every row has as many masked positions (the
    /// others are NaN): the last block's cross-attention and MLP and the head skip the other
    /// tokens (`bench-plan`: see `docs/performance.md`).
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        self.predict_on_lanes(targets, logits, true)
    }

    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        // A panic in `work` is a bug; on a lane thread it is caught, so it is raised here.
        assert!(
            self.pool.for_each_chunk(rows, work),
            "a lane's thread panicked"
        );
    }
}

impl NativeWorldModel {
    /// [`WorldModel::predict`] (or, with `masked_only`, [`WorldModel::predict_masked`]) with
    /// each lane's rows on its own thread.
    fn predict_on_lanes(
        &mut self,
        targets: &[u16],
        logits: &mut [f32],
        masked_only: bool,
    ) -> Result<()> {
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
        // One small vector a call (the lanes' shares of the logits); the lanes' own buffers
        // are kept across calls.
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
            forward::predict(isa, weights, &lane.ctx, t, out, &mut lane.work, masked_only)
        };
        on_lanes(&self.pool, &mut jobs, &run).map_err(|e| self.run_err(e))
    }
}

/// Runs `job` on every item (a lane's), one on the caller's thread and each other on a
/// thread of `pool`; the first error, if any.
fn on_lanes<T: Send>(
    pool: &LanePool,
    items: &mut [T],
    job: &(dyn Fn(&mut T) -> std::result::Result<(), String> + Sync),
) -> std::result::Result<(), String> {
    let first_error = std::sync::Mutex::new(None);
    let ok = pool.for_each(items, &|item| {
        if let Err(e) = job(item) {
            let mut slot = first_error
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            slot.get_or_insert(e);
        }
    });
    let error = first_error
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    match (ok, error) {
        (_, Some(e)) => Err(e),
        // A panic in the forward pass is a bug; it is reported as a failed run.
        (false, None) => Err("a lane's thread panicked".into()),
        (true, None) => Ok(()),
    }
}

/// The `expected` logits of a [`REFERENCE_LOGITS_KEY`] value, or why it is not one.
fn parse_reference(value: &str, expected: usize) -> std::result::Result<Vec<f32>, String> {
    let Some(hex) = value.strip_prefix(REFERENCE_FORMAT) else {
        let start: String = value.chars().take(12).collect();
        return Err(format!(
            "it starts with {start:?}, not {REFERENCE_FORMAT:?} (a probe batch this runtime does not know)"
        ));
    };
    if hex.len() != expected * 8 {
        return Err(format!(
            "{} hexadecimal digits, {expected} logits need {}",
            hex.len(),
            expected * 8
        ));
    }
    hex.as_bytes()
        .chunks_exact(8)
        .enumerate()
        .map(|(i, c)| {
            std::str::from_utf8(c)
                .ok()
                .filter(|s| s.bytes().all(|b| b.is_ascii_hexdigit()))
                .and_then(|s| u32::from_str_radix(s, 16).ok())
                .map(f32::from_bits)
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("logit {i} is not 8 hexadecimal digits of a finite f32"))
        })
        .collect()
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
        let (mut m, _) = NativeWorldModel::load_unchecked(&path, 2).unwrap();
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
