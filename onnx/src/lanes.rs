//! Parallel tract states over chunks of one batch: lane 0 runs on the caller's thread, every
//! other lane on a thread of its own that lives as long as the model. All lanes share one
//! optimised plan (the weights are in memory once).

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{bail, format_err};
use tract_onnx::tract_core::ops::Cost;

/// A result from a lane's thread.
type LaneResult = TractResult<TVec<TValue>>;

/// A lane's states: one for any batch size and, where the caller named its batch, one
/// optimised for exactly that chunk size (tract fuses more when every dimension is known:
/// about 25 % faster on the world model).
struct LaneStates {
    any: TypedSimpleState,
    fixed: Option<(usize, TypedSimpleState)>,
}

impl LaneStates {
    fn new(plans: &Plans) -> TractResult<Self> {
        Ok(Self {
            any: TypedSimpleState::new(&plans.any)?,
            fixed: match &plans.fixed {
                Some((b, p)) => Some((*b, TypedSimpleState::new(p)?)),
                None => None,
            },
        })
    }

    fn run(&mut self, inputs: TVec<TValue>) -> LaneResult {
        let batch = inputs.first().and_then(|t| t.shape().first().copied());
        match &mut self.fixed {
            Some((b, state)) if Some(*b) == batch => state.run(inputs),
            _ => self.any.run(inputs),
        }
    }
}

/// The optimised plans lanes run: one for any batch, and maybe one for a fixed chunk size.
pub(crate) struct Plans {
    /// The plan with a symbolic batch dimension.
    pub(crate) any: Arc<TypedSimplePlan>,
    /// A chunk size and the plan optimised for exactly it.
    pub(crate) fixed: Option<(usize, Arc<TypedSimplePlan>)>,
}

/// Multiply-adds that one run of `plan` performs, from tract's own cost model (MatMul and
/// EinSum nodes); `None` while a dimension is symbolic.
pub(crate) fn fma_per_run(plan: &TypedSimplePlan) -> Option<u64> {
    let model = plan.model();
    let mut total = 0u64;
    for node in model.nodes() {
        let inputs = model.node_input_facts(node.id).ok()?;
        for (cost, count) in node.op.cost(&inputs).ok()? {
            if let Cost::FMA(_) = cost {
                total += u64::try_from(count.to_i64().ok()?).ok()?;
            }
        }
    }
    Some(total)
}

/// A lane's thread: it owns a state and runs the inputs it is sent.
struct Worker {
    jobs: Option<SyncSender<TVec<TValue>>>,
    results: Receiver<LaneResult>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.jobs = None; // closes the channel: the thread's loop ends
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Tract states that run chunks of a batch at the same time.
pub(crate) struct Lanes {
    local: LaneStates,
    workers: Vec<Worker>,
}

impl Lanes {
    /// `count` lanes (at least one) over `plans`.
    pub(crate) fn new(plans: &Plans, count: usize) -> TractResult<Self> {
        let local = LaneStates::new(plans)?;
        let mut workers = Vec::new();
        for i in 1..count.max(1) {
            let mut state = LaneStates::new(plans)?;
            let (jobs, job_rx) = sync_channel::<TVec<TValue>>(1);
            let (result_tx, results) = sync_channel::<LaneResult>(1);
            let thread = std::thread::Builder::new()
                .name(format!("plan8-wm-lane{i}"))
                .spawn(move || {
                    while let Ok(inputs) = job_rx.recv() {
                        if result_tx.send(state.run(inputs)).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| format_err!("cannot start lane thread {i}: {e}"))?;
            workers.push(Worker {
                jobs: Some(jobs),
                results,
                thread: Some(thread),
            });
        }
        Ok(Self { local, workers })
    }

    /// How many lanes run at once.
    pub(crate) fn count(&self) -> usize {
        1 + self.workers.len()
    }

    /// Runs the `i`-th of `inputs` on lane `i` (at most [`Lanes::count`] of them), all at the
    /// same time, and hands each lane's outputs to `take(i, outputs)` in lane order. Every lane
    /// that was started is waited for, even when another failed; the first error is returned.
    pub(crate) fn run(
        &mut self,
        inputs: impl ExactSizeIterator<Item = TVec<TValue>>,
        mut take: impl FnMut(usize, TVec<TValue>) -> TractResult<()>,
    ) -> TractResult<()> {
        if inputs.len() > self.count() {
            bail!("{} chunks for {} lanes", inputs.len(), self.count());
        }
        let mut inputs = inputs;
        let first = inputs.next();
        let mut started = 0;
        let mut error: Option<TractError> = None;
        for (w, job) in self.workers.iter().zip(inputs) {
            match w.jobs.as_ref().map(|tx| tx.send(job)) {
                Some(Ok(())) => started += 1,
                _ => {
                    error.get_or_insert_with(|| format_err!("a lane thread has stopped"));
                    break;
                }
            }
        }
        if let Some(job) = first {
            match self.local.run(job) {
                Ok(out) => {
                    if let Err(e) = take(0, out) {
                        error.get_or_insert(e);
                    }
                }
                Err(e) => {
                    error.get_or_insert(e);
                }
            }
        }
        for (i, w) in self.workers.iter().take(started).enumerate() {
            let r = w
                .results
                .recv()
                .map_err(|_| format_err!("lane thread {} stopped", i + 1))
                .and_then(|r| r)
                .and_then(|out| take(i + 1, out));
            if let Err(e) = r {
                error.get_or_insert(e);
            }
        }
        error.map_or(Ok(()), Err)
    }
}

/// Runs `work` on `rows` split into at most `lanes` contiguous chunks at the same time: the
/// first on the caller's thread, the others on scoped threads (spawned per call: tens of
/// microseconds). Both world-model engines split MaskGIT's sampling this way.
pub(crate) fn for_each_chunk<R: Send>(
    lanes: usize,
    rows: &mut [R],
    work: &(dyn Fn(&mut [R]) + Sync),
) {
    let lanes = lanes.min(rows.len()).max(1);
    if lanes == 1 {
        return work(rows);
    }
    let per = rows.len().div_ceil(lanes);
    std::thread::scope(|scope| {
        let mut chunks = rows.chunks_mut(per);
        let first = chunks.next();
        for chunk in chunks {
            scope.spawn(move || work(chunk));
        }
        if let Some(chunk) = first {
            work(chunk);
        }
    });
}
