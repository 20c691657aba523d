//! `plan8-sim bench-plan`: the latency of one trajectory optimisation on the shipped models,
//! from real camera frames of a simulated world, with the NWM CEM configuration (80
//! candidates × 3 rollouts × 8 steps, 4 MaskGIT steps for 8 tokens, 8 for 16) or the
//! closed-loop one, and any search override.
//!
//! Where a plan's time goes: the world model (tract), split into `set_context` (history and
//! action) and `predict` (targets to logits), timed around the core planner by a wrapper that
//! also counts calls; the latent cost of one batch of final frames, measured apart and
//! multiplied by the batches of a plan; the CEM's own sampling and refit, measured by planning
//! with a free cost (no model, no MaskGIT); MaskGIT sampling is what remains of the plan. The
//! encoder's time per camera frame is measured apart. Multiply-adds per plan come from tract's
//! cost model, and are compared with the machine's matmul peak measured by
//! [`plan8_onnx::peak`].
//!
//! With [`BenchConfig::inputs`] (`--inputs FILE`) the process only plans: the history and
//! goal tokens come from an earlier report's `inputs`, and neither the encoder, the world and
//! its renderer nor the peak probe is loaded or run, so that its peak memory is a planner's
//! alone, as a peer that plans from the same tokens has it (`scripts/peers.sh`). Time per tract operator inside a call: `cargo run --release -p
//! plan8-onnx --example profile_ops`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use plan8_core::profile::{HOST_BATCH, HostScratch, WidePlanner};
use plan8_core::{
    CemConfig, GoalCodes, HeadKind, HistoryWindow, LatentCost, Observed, Observer, TokenFrame,
    WorldModel,
};
use plan8_onnx::{Arithmetic, Encoder, LoadOptions, OnnxGoalLocator, OnnxWorldModel, Runtime};
use serde::{Deserialize, Serialize};

use crate::episode::EpisodeSpec;
use crate::error::{Result, SimError};
use crate::eval::Percentiles;
use crate::render::{CameraConfig, Renderer};
use crate::world::World;

/// What to benchmark.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Encoder ONNX file.
    pub encoder: PathBuf,
    /// World-model ONNX file.
    pub world_model: PathBuf,
    /// World the frames come from (training range, below 1,000,000).
    pub world_seed: u64,
    /// Plans to time (each from its own episode's start and goal).
    pub plans: usize,
    /// Untimed plans first.
    pub warmup: usize,
    /// Goal distance in steps.
    pub goal_steps: u32,
    /// World-model lanes (tract states on their own threads).
    pub lanes: usize,
    /// The float type tract computes in (f16 only for f32 exports; both models).
    pub arithmetic: Arithmetic,
    /// Which engine computes the world model.
    pub runtime: Runtime,
    /// How long the matmul peak probe runs.
    pub peak_probe: Duration,
    /// Put every plan's history and goal tokens in the report (for peers planning the same
    /// inputs).
    pub with_inputs: bool,
    /// Plan from these tokens instead of frames of `world_seed` (the plans they mark timed are
    /// timed; `plans` and `warmup` are then theirs): no encoder, renderer or peak probe.
    pub inputs: Option<Vec<PlanInput>>,
    /// The search (its token count must be the model's).
    pub cem: CemConfig,
    /// The goal locator the world model carries for the search's goal prior; `None`: none
    /// (a prior then changes nothing).
    pub goal_locator: Option<std::path::PathBuf>,
    /// The rollout asked for; `None`: the world model's own choice
    /// ([`plan8_onnx::ModelInfo::rollout_for`]).
    pub rollout: Option<plan8_core::Rollout>,
    /// A name for the search in the report (e.g. `nwm`, `closed-loop`).
    pub search: String,
}

/// The tokens one plan started from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlanInput {
    /// The history window, oldest frame first.
    pub history: Vec<Vec<u16>>,
    /// The goal frame.
    pub goal: Vec<u16>,
    /// False for a warm-up plan.
    pub timed: bool,
}

/// The result; with `--json` it is the last line of stdout.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// CPU model and logical cores, from the OS.
    pub machine: String,
    /// Every plan's inputs, warm-up first (only when asked for).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<PlanInput>>,
    /// Every timed plan's latency in milliseconds (only with the inputs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_times_ms: Option<Vec<f64>>,
    /// Tokens per frame.
    pub tokens: usize,
    /// `f32` or `int8` (the export's).
    pub precision: String,
    /// `f32` or `f16`: what tract computed the world model in (`auto` resolved).
    pub arithmetic: &'static str,
    /// `tract` or `native`: the engine that computed the world model.
    pub runtime: &'static str,
    /// World-model lanes.
    pub lanes: usize,
    /// Timed plans.
    pub plans: usize,
    /// The search: its name and population × iterations × rollouts × horizon.
    pub search: String,
    /// World-model calls per plan.
    pub model_calls_per_plan: u32,
    /// Rows (rollouts) per world-model call: the batch, at most 240.
    pub rows_per_call: usize,
    /// Whole plan, milliseconds.
    pub plan_latency_ms: Percentiles,
    /// Inside the world model (tract), per plan.
    pub rollout_model_ms: Percentiles,
    /// Of that, in `set_context` (history and action in), per plan.
    pub model_context_ms: Percentiles,
    /// Of that, in `predict` (targets in, logits out), per plan.
    pub model_predict_ms: Percentiles,
    /// One world-model call (`predict` with its share of `set_context`), milliseconds.
    pub model_call_ms: Percentiles,
    /// The rest of a plan: MaskGIT sampling, CEM statistics, the latent cost.
    pub sampling_and_cem_ms: Percentiles,
    /// Of the rest: the latent cost of a plan's final frames (the batch cost below times the
    /// batches of a plan).
    pub cost_per_plan_ms: Percentiles,
    /// Of the rest: the CEM's candidate sampling and elite refit, measured by planning with a
    /// free cost.
    pub cem_sampling_and_refit_ms: Percentiles,
    /// Of the rest: MaskGIT sampling (the rest less the cost and the CEM's own work).
    pub maskgit_sampling_ms: Percentiles,
    /// Encoding one camera frame (the camera's side, once per observation).
    pub encode_ms: Percentiles,
    /// The latent L1 cost of one batch of 240 final frames, measured apart.
    pub cost_batch_ms: Percentiles,
    /// World-model multiply-adds per plan ×2, in 10⁹ (from tract's cost model).
    pub gflop_per_plan: f64,
    /// `gflop_per_plan` over the median time in the world model.
    pub achieved_gflop_per_s: f64,
    /// The machine's f32 matmul peak as tract reaches it, all lanes' threads together (0 when
    /// planning from given inputs: not measured).
    pub matmul_peak_gflop_per_s: f64,
    /// `achieved_gflop_per_s / matmul_peak_gflop_per_s`.
    pub fraction_of_peak: f64,
    /// This process's peak resident memory at the end of the run, MB (`VmHWM` of
    /// `/proc/self/status`; absent where the OS does not say). Unlike a parent's `wait4`
    /// figure it never includes the parent's own pages, which a spawned child's count starts
    /// from.
    pub peak_rss_mb: Option<f64>,
}

/// Adds up the time spent inside a world model, split by phase, and counts its calls.
#[derive(Default)]
struct StageTimes {
    context: Duration,
    predict: Duration,
    calls: u32,
    /// Rows predicted (rollouts summed over calls).
    rows: usize,
    started: Option<Instant>,
}

impl StageTimes {
    fn reset(&mut self) {
        *self = Self::default();
    }

    fn spent(&self) -> Duration {
        self.context + self.predict
    }

    fn lap(&mut self) -> Duration {
        self.started.take().map_or(Duration::ZERO, |t| t.elapsed())
    }
}

impl Observer for StageTimes {
    fn before_context(&mut self) {
        self.started = Some(Instant::now());
    }
    fn after_context(&mut self) {
        let t = self.lap();
        self.context += t;
    }
    fn before_predict(&mut self, rows: usize) {
        self.calls += 1;
        self.rows += rows;
        self.started = Some(Instant::now());
    }
    fn after_predict(&mut self) {
        let t = self.lap();
        self.predict += t;
    }
}

/// The CPU model and core count, for the report.
pub fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {cores} logical cores")
}

/// Renders and encodes the four history frames (the start pose repeated, as a robot that has
/// just woken up sees) and the goal frame of an episode, timing each encoding.
fn frames<const N: usize>(
    world: &World,
    spec: &EpisodeSpec,
    renderer: &mut Renderer,
    encoder: &mut Encoder,
    encode_ms: &mut Vec<f64>,
) -> Result<(HistoryWindow<N, 4>, TokenFrame<N>)> {
    let mut encode = |pose| -> Result<[u16; N]> {
        let frame = renderer.render(world, pose)?;
        let mut tokens = [0u16; N];
        let t = Instant::now();
        encoder
            .encode(frame.as_bytes(), 1, &mut tokens)
            .map_err(SimError::from)?;
        encode_ms.push(t.elapsed().as_secs_f64() * 1e3);
        Ok(tokens)
    };
    let mut history = HistoryWindow::new();
    let first = encode(spec.start)?;
    for _ in 0..4 {
        history.push(first);
    }
    let goal = TokenFrame::new(encode(spec.goal)?);
    Ok((history, goal))
}

/// Runs the benchmark; `progress(done, total)` after each plan.
pub fn run_bench(cfg: &BenchConfig, mut progress: impl FnMut(usize, usize)) -> Result<BenchReport> {
    let options = LoadOptions {
        lanes: cfg.lanes,
        batch: Some(HOST_BATCH),
        arithmetic: cfg.arithmetic,
        runtime: cfg.runtime,
    };
    let (mut encoder, wm) = if cfg.inputs.is_some() {
        let wm = OnnxWorldModel::load_with(&cfg.world_model, options).map_err(SimError::from)?;
        (None, wm)
    } else {
        let (e, wm) = plan8_onnx::load_pair_with(&cfg.encoder, &cfg.world_model, options)
            .map_err(SimError::from)?;
        (Some(e), wm)
    };
    let wm = match &cfg.goal_locator {
        Some(path) if cfg.cem.goal_prior.is_some() => wm
            .with_goal_locator(OnnxGoalLocator::load(path).map_err(SimError::from)?)
            .map_err(SimError::from)?,
        _ => wm,
    };
    if wm.head() != HeadKind::Factorized {
        return Err(SimError::Model(format!(
            "{}: bench-plan runs factorized-head world models",
            cfg.world_model.display()
        )));
    }
    match wm.info().tokens {
        8 => bench::<8>(cfg, encoder.as_mut(), wm, &mut progress),
        16 => bench::<16>(cfg, encoder.as_mut(), wm, &mut progress),
        n => Err(SimError::Model(format!(
            "{}: {n} tokens per frame; bench-plan runs 8 or 16",
            cfg.world_model.display()
        ))),
    }
}

/// Where a plan's history and goal tokens come from.
enum Source<'a> {
    /// Frames of a world, rendered and encoded.
    Frames {
        world: Box<World>,
        renderer: Renderer,
        encoder: &'a mut Encoder,
    },
    /// An earlier report's tokens.
    Given(&'a [PlanInput]),
}

/// Plan `i`'s history window and goal from given tokens, checked against the model's shape.
fn given<const N: usize>(
    input: &PlanInput,
    i: usize,
    codebook: usize,
) -> Result<(HistoryWindow<N, 4>, TokenFrame<N>)> {
    let bad = |what: String| SimError::InvalidConfig(format!("--inputs: plan {i}: {what}"));
    let frame = |v: &[u16], what: &str| -> Result<[u16; N]> {
        if let Some(&id) = v.iter().find(|&&id| usize::from(id) >= codebook) {
            return Err(bad(format!(
                "{what} holds token {id}; the codebook has {codebook}"
            )));
        }
        <[u16; N]>::try_from(v)
            .map_err(|_| bad(format!("{what} has {} tokens, the model {N}", v.len())))
    };
    if input.history.len() != 4 {
        return Err(bad(format!(
            "{} history frames, the planner takes 4",
            input.history.len()
        )));
    }
    let mut history = HistoryWindow::new();
    for (k, f) in input.history.iter().enumerate() {
        history.push(frame(f, &format!("history frame {k}"))?);
    }
    Ok((history, TokenFrame::new(frame(&input.goal, "the goal")?)))
}

fn bench<const N: usize>(
    cfg: &BenchConfig,
    encoder: Option<&mut Encoder>,
    wm: OnnxWorldModel,
    progress: &mut impl FnMut(usize, usize),
) -> Result<BenchReport> {
    let info = wm.info().clone();
    let mut source = match (&cfg.inputs, encoder) {
        (Some(inputs), _) => {
            if !inputs.iter().any(|p| p.timed) {
                return Err(SimError::InvalidConfig(
                    "--inputs: the file marks no plan as timed".into(),
                ));
            }
            Source::Given(inputs)
        }
        (None, Some(encoder)) => Source::Frames {
            world: Box::new(World::generate(cfg.world_seed)),
            renderer: Renderer::new(CameraConfig::for_encoder_image(encoder.info().image)?)?,
            encoder,
        },
        (None, None) => {
            return Err(SimError::InvalidConfig(
                "bench-plan needs an encoder or given inputs".into(),
            ));
        }
    };
    let codebook = usize::from(info.fsq.codebook_size());
    let fma_per_row = wm.fma_per_row();
    let lanes = wm.lanes();
    let arithmetic = wm.arithmetic();
    let runtime = wm.runtime();
    let mut model = Observed::new(wm, StageTimes::default());
    let mut cem = cfg.cem;
    cem.rollout = info.rollout_for(cfg.rollout, cem.horizon)?;
    if cem.maskgit.steps != CemConfig::nwm(N).maskgit.steps {
        return Err(SimError::InvalidConfig(format!(
            "the search was made for another token count than the model's {N}"
        )));
    }
    let mut planner = WidePlanner::new(cem, info.fsq)?;
    let mut free = WidePlanner::new(cem, info.fsq)?;
    let mut scratch = HostScratch::<N>::boxed();
    let rows = HOST_BATCH.min(cem.population * cem.rollouts);
    let batches_per_plan = cem.iterations * (cem.population * cem.rollouts).div_ceil(HOST_BATCH);
    let (mut plan_ms, mut model_ms, mut rest_ms, mut encode_ms, mut cost_ms) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut context_ms, mut predict_ms, mut call_ms, mut plan_cost_ms, mut cem_ms, mut mg_ms) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut calls, mut rows_per_plan) = (0, 0);
    let mut inputs = Vec::new();
    let total = match &source {
        Source::Given(given) => given.len(),
        Source::Frames { .. } => cfg.warmup + cfg.plans,
    };
    let mut timed_plans = 0;
    for i in 0..total {
        let mut enc_times = Vec::new();
        let (history, goal, timed) = match &mut source {
            Source::Frames {
                world,
                renderer,
                encoder,
            } => {
                let spec = EpisodeSpec::new(world, i as u32, cfg.goal_steps)?;
                let (h, g) = frames::<N>(world, &spec, renderer, encoder, &mut enc_times)?;
                (h, g, i >= cfg.warmup)
            }
            Source::Given(given) => {
                let (h, g) = self::given::<N>(&given[i], i, codebook)?;
                (h, g, given[i].timed)
            }
        };
        if cfg.with_inputs {
            inputs.push(PlanInput {
                history: history.frames().iter().map(|f| f.to_vec()).collect(),
                goal: goal.tokens.to_vec(),
                timed,
            });
        }
        model.observer.reset();
        let t = Instant::now();
        let plan = planner
            .plan(&mut model, &history, &goal, &mut scratch, i as u64)
            .map_err(SimError::from)?;
        let elapsed = t.elapsed();
        calls = plan.model_calls;
        rows_per_plan = model.observer.rows;
        // The CEM alone: the same search with a cost that costs nothing.
        let tf = Instant::now();
        free.plan_with_batch_cost(i as u64, |_, _, costs| {
            costs.fill(0.0);
            Ok::<(), ()>(())
        })
        .map_err(|()| SimError::Model("free cost".into()))?;
        let cem_elapsed = tf.elapsed();
        // The latent cost of a batch of final frames, alone: 240 copies of the history's frames.
        let codes =
            GoalCodes::new(&info.fsq, LatentCost::L1, &goal.tokens).map_err(SimError::from)?;
        let finals = [*history.latest().unwrap_or(&goal.tokens); HOST_BATCH];
        let mut costs = [0f32; HOST_BATCH];
        let tc = Instant::now();
        codes
            .frame_costs(&finals, &mut costs)
            .map_err(SimError::from)?;
        let cost_elapsed = tc.elapsed();
        if timed {
            timed_plans += 1;
            let ms = |d: Duration| d.as_secs_f64() * 1e3;
            let rest = ms(elapsed - model.observer.spent().min(elapsed));
            let cost = ms(cost_elapsed) * batches_per_plan as f64;
            plan_ms.push(ms(elapsed));
            model_ms.push(ms(model.observer.spent()));
            context_ms.push(ms(model.observer.context));
            predict_ms.push(ms(model.observer.predict));
            call_ms.push(ms(model.observer.spent()) / f64::from(model.observer.calls.max(1)));
            rest_ms.push(rest);
            plan_cost_ms.push(cost);
            cem_ms.push(ms(cem_elapsed));
            mg_ms.push((rest - cost - ms(cem_elapsed)).max(0.0));
            encode_ms.extend(enc_times);
            cost_ms.push(ms(cost_elapsed));
        }
        progress(i + 1, total);
    }
    let gflop = fma_per_row.map_or(0.0, |f| 2.0 * f * rows_per_plan as f64 / 1e9);
    let model_p = Percentiles::of(&model_ms);
    let achieved = if model_p.median > 0.0 {
        gflop / (model_p.median / 1e3)
    } else {
        0.0
    };
    let peak_gflop = match source {
        Source::Given(_) => 0.0,
        Source::Frames { .. } => {
            let peak =
                plan8_onnx::peak::matmul_peak(lanes, cfg.peak_probe).map_err(SimError::from)?;
            2.0 * peak.gfma_per_s
        }
    };
    Ok(BenchReport {
        machine: machine_description(),
        inputs: cfg.with_inputs.then_some(inputs),
        plan_times_ms: cfg.with_inputs.then(|| plan_ms.clone()),
        tokens: N,
        precision: info.precision.clone(),
        arithmetic: arithmetic.name(),
        runtime: runtime.name(),
        lanes,
        plans: timed_plans,
        search: format!(
            "{} ({} x {} x {} x {}, {})",
            cfg.search,
            cem.population,
            cem.iterations,
            cem.rollouts,
            cem.horizon,
            super::report::sampling_settings(&cem, None)
        ),
        model_calls_per_plan: calls,
        rows_per_call: rows,
        plan_latency_ms: Percentiles::of(&plan_ms),
        rollout_model_ms: model_p,
        model_context_ms: Percentiles::of(&context_ms),
        model_predict_ms: Percentiles::of(&predict_ms),
        model_call_ms: Percentiles::of(&call_ms),
        sampling_and_cem_ms: Percentiles::of(&rest_ms),
        cost_per_plan_ms: Percentiles::of(&plan_cost_ms),
        cem_sampling_and_refit_ms: Percentiles::of(&cem_ms),
        maskgit_sampling_ms: Percentiles::of(&mg_ms),
        encode_ms: Percentiles::of(&encode_ms),
        cost_batch_ms: Percentiles::of(&cost_ms),
        gflop_per_plan: gflop,
        achieved_gflop_per_s: achieved,
        matmul_peak_gflop_per_s: peak_gflop,
        fraction_of_peak: if peak_gflop > 0.0 {
            achieved / peak_gflop
        } else {
            0.0
        },
        peak_rss_mb: crate::demo::peak_rss_kb(std::process::id()).map(|kb| kb as f64 / 1024.0),
    })
}
