//! Closed-loop evaluation in one process, with link faults injected at the camera. Both ends
//! record what they sent, so every frame accepted on either side is checked against what was
//! really sent (`corrupt_frames_accepted`).
//!
//! Three ways to run the planner:
//! - **lockstep** (the default): the planner node runs in the camera's thread on a simulated
//!   clock ([`crate::eval::lockstep`]): simulated time waits for every plan, so the episodes are the
//!   same however loaded the machine is; plan latency is still measured in wall time;
//! - **realtime**: the node runs on its own thread behind OS pipes on the wall clock, as on a
//!   robot: a plan slower than the camera's retry time makes it resend, and outcomes change
//!   with the machine's load;
//! - **oracle dynamics** ([`crate::eval::oracle`]): the same CEM in the camera's process, each
//!   candidate executed in the true world and scored by tokens, pixels or the pose, to tell
//!   which part of the planner loses an episode.

use std::collections::HashSet;
use std::io::Write;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use plan8_core::profile::{HOST_BATCH, HostScratch, WIDE_POPULATION};
use plan8_core::{CemConfig, HeadKind, WorldModel};
use plan8_firmware_host::link::Link;
use plan8_firmware_host::serve::{ServeOptions, StdClock, serve};
use plan8_firmware_host::{HostNode, NodeConfig};
use plan8_onnx::{Encoder, Ensemble, ModelError, ModelInfo, OnnxGoalLocator, OnnxWorldModel};
use serde::Serialize;

use crate::camera::{
    Camera, CameraLink, CameraTransport, EpisodeOutcome, FrameOracle, LocalPlanner, LoopOptions,
    OsTransport, paired_episode_index,
};
use crate::episode::{EpisodeSpec, position_error_m, yaw_error_rad};
use crate::error::{Result, SimError};
use crate::eval::lockstep::{LockstepNode, LockstepTransport, PlanTimes, SimClock, Unconnected};
use crate::eval::oracle::{CostKind, Dynamics, OraclePlanner};
use crate::eval::oracle_locator::{OracleLocated, OracleReadings, PoseTap};
use crate::eval::pixel_locator::PixelLocator;
use crate::eval::ranking::{RankingAudit, RankingSummary};
use crate::eval::trace::{self, Tracer};
use crate::link::{LinkConfig, LinkSim};
use crate::render::{CameraConfig, Renderer};
use crate::world::World;

/// How far one unit of [`EvalConfig::seed_salt`] moves an episode's paired index: odd, so
/// that the tick base (1,024 ticks an index, mod 2^32), the sequence-number base (mod 64
/// indices) and the goal id (mod 2^16) all move.
pub const SEED_SALT_STRIDE: u32 = 1_000_003;

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// World seeds, inclusive.
    pub world_seeds: RangeInclusive<u64>,
    /// Episodes in each world.
    pub episodes_per_world: u32,
    /// Goal distance `K` in steps.
    pub goal_steps: u32,
    /// Encoder ONNX file.
    pub encoder: PathBuf,
    /// World-model ONNX file.
    pub world_model: PathBuf,
    /// More world-model files planned with as one ensemble beside `world_model`
    /// ([`plan8_onnx::Ensemble`]: rollout `r` of a candidate by member `r mod M`); empty: the
    /// one model.
    pub ensemble: Vec<PathBuf>,
    /// The goal locator the world model carries for the search's goal prior
    /// ([`CemConfig::goal_prior`]; model dynamics); `None`: none, and the search runs without
    /// the prior (its report's search says no prior).
    pub goal_locator: Option<PathBuf>,
    /// Locate the goal from the true poses instead of the goal locator's reading (model
    /// dynamics, lockstep; [`crate::eval::oracle_locator`]): `Some(σ)`, each reading's position
    /// off by a Gaussian error of σ metres per component, for the readings of
    /// [`EvalConfig::oracle_readings`] (the goal locator answers the others); `None`: the goal
    /// locator.
    pub oracle_locator: Option<f32>,
    /// Which readings the oracle locator answers (with [`EvalConfig::oracle_locator`]).
    pub oracle_readings: OracleReadings,
    /// With [`EvalConfig::oracle_locator`]: the oracle's readings come from this pixel goal
    /// locator ([`crate::eval::pixel_locator`]) on the camera's frames instead of the true
    /// poses (the noise must then be 0); `None`: the true poses.
    pub pixel_locator: Option<PathBuf>,
    /// Link speed and faults.
    pub link: LinkConfig,
    /// Sleep for the link's transit time (real time); off for fast evaluations.
    pub pace: bool,
    /// Seed of the link's fault generator.
    pub link_seed: u64,
    /// Timeouts and MPC execution of the camera loop.
    pub loop_options: LoopOptions,
    /// The planner's search (e.g. [`CemConfig::closed_loop`] for the model's token count);
    /// its `rollout` is replaced by the one [`EvalConfig::rollout`] resolves to.
    pub cem: CemConfig,
    /// The rollout asked for (model dynamics); `None`: the world model's own choice
    /// ([`plan8_onnx::ModelInfo::rollout_for`]: a jump where it was trained for one).
    pub rollout: Option<plan8_core::Rollout>,
    /// What predicts the candidates' outcomes.
    pub dynamics: Dynamics,
    /// How candidates are scored; model dynamics score tokens.
    pub cost: CostKind,
    /// The learned cost's file ([`CostKind::Learned`]; `None` for the others).
    pub cost_model: Option<PathBuf>,
    /// Oracle dynamics with the token cost: the folder to record every plan's comparisons in
    /// ([`crate::eval::candidates`]); `None`: no record.
    pub record_candidates: Option<PathBuf>,
    /// Run the planner on its own thread on the wall clock (otherwise in lockstep).
    pub realtime: bool,
    /// Model dynamics: run the deployed search in the camera's process and audit how the world
    /// model's costs rank every iteration's candidates against their true outcomes
    /// ([`crate::eval::ranking`]; clean link, lockstep).
    pub audit_ranking: bool,
    /// With the ranking audit: the file to write every iteration's candidates to (JSON
    /// lines); `None`: none.
    pub audit_candidates: Option<PathBuf>,
    /// Start every episode's ticks, sequence numbers and goal id at a base set by its world
    /// and its index in the world ([`crate::camera::Camera::start_episode_at`],
    /// [`crate::camera::paired_episode_index`]), so that runs which part in one episode stay
    /// paired in the others, and a world's episodes plan alike in every run that holds them
    /// (on a clean link: a faulty link's random stream still runs across the episodes).
    pub paired_seeds: bool,
    /// Other plan seeds for the same episodes (paired seeds only): every episode's paired
    /// index moves by `seed_salt ×` [`SEED_SALT_STRIDE`]; 0, the default seeds. Two runs with
    /// other salts measure how much of a figure is the planner's luck.
    pub seed_salt: u32,
    /// What computes the world model (model dynamics).
    pub runtime: plan8_onnx::Runtime,
    /// The file to write every episode's ticks to, one JSON line a tick
    /// ([`crate::eval::trace`]: the true and the located goal, the view's cost); `None`: none.
    pub trace: Option<PathBuf>,
}

/// One episode's result, for comparing runs episode by episode.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EpisodeRecord {
    /// World seed.
    pub world_seed: u64,
    /// Episode index in the world.
    pub index: u32,
    /// Reached the goal.
    pub success: bool,
    /// Steps taken.
    pub steps: u32,
    /// Final distance to the goal, metres.
    pub position_error_m: f32,
    /// Final heading error, radians.
    pub yaw_error_rad: f32,
    /// The task: the goal's distance from the start, metres.
    pub start_distance_m: f32,
    /// The task: the goal's heading difference from the start's, radians (0 to π).
    pub start_yaw_error_rad: f32,
}

/// Upper ends of the start heading differences by which [`EvalSummary::by_start_heading`]
/// splits the episodes (radians; the last bucket is open).
pub const START_HEADING_SPLITS: [f32; 2] = [0.75, 1.5];

/// The episodes whose goal heading differs from the start's by `from_rad` up to `to_rad`.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct HeadingBucket {
    /// Lower end of the heading difference, radians (inclusive).
    pub from_rad: f32,
    /// Upper end, radians (exclusive); π for the last bucket.
    pub to_rad: f32,
    /// Episodes in the bucket.
    pub episodes: usize,
    /// Of them, reached.
    pub successes: usize,
}

/// The episodes of `records` split by their start heading difference at
/// [`START_HEADING_SPLITS`].
pub fn by_start_heading(records: &[EpisodeRecord]) -> Vec<HeadingBucket> {
    let mut ends = vec![0.0];
    ends.extend(START_HEADING_SPLITS);
    ends.push(std::f32::consts::PI);
    ends.windows(2)
        .enumerate()
        .map(|(i, w)| {
            let last = i + 2 == ends.len();
            let inside = |r: &&EpisodeRecord| {
                r.start_yaw_error_rad >= w[0] && (last || r.start_yaw_error_rad < w[1])
            };
            let group: Vec<_> = records.iter().filter(inside).collect();
            HeadingBucket {
                from_rad: w[0],
                to_rad: w[1],
                episodes: group.len(),
                successes: group.iter().filter(|r| r.success).count(),
            }
        })
        .collect()
}

/// Median and 95th percentile.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Samples.
    pub n: usize,
}

impl Percentiles {
    /// Of `v` (any order); zeros when empty.
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let at = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
        Self {
            median: at(0.5),
            p95: at(0.95),
            n: s.len(),
        }
    }
}

/// The evaluation's numbers (the `--json` object).
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that reached the goal.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// Mean distance to the goal at the end, metres.
    pub mean_final_position_error_m: f64,
    /// Mean heading error at the end, radians.
    pub mean_final_yaw_error_rad: f64,
    /// Planner-side time per plan, milliseconds.
    pub plan_latency_ms: Percentiles,
    /// Camera-side time from sending an observation to receiving its plan, milliseconds.
    pub reply_latency_ms: Percentiles,
    /// Frames sent by the camera.
    pub frames_sent: u64,
    /// Corrupted frames rejected, both directions.
    pub frames_rejected: u64,
    /// Accepted frames that were not sent as such, both directions.
    pub corrupt_frames_accepted: u64,
    /// Mean bytes on the wire per observation frame.
    pub bytes_per_observation: f64,
    /// Longest observation frame on the wire.
    pub max_observation_frame_bytes: usize,
    /// Replies that never came.
    pub reply_timeouts: u64,
    /// Observations sent again because their reply was late or planned for an older goal.
    pub observation_retries: u64,
    /// Goals sent again because the planner had none or an older one (its Goal frame was lost).
    pub goal_resends: u64,
    /// The fault spec.
    pub link_faults: String,
    /// Goal distance in steps.
    pub goal_steps: u32,
    /// Tokens per frame.
    pub tokens: usize,
    /// Model precision.
    pub precision: String,
    /// The encoder's `plan8.tokenizer_id` (16 hex digits), so that a report says which models
    /// it ran (the world model carries the same id: the pair is checked at load).
    pub tokenizer_id: String,
    /// World seeds, `A-B`.
    pub world_seeds: String,
    /// The planner's candidate parametrisation.
    pub parametrisation: &'static str,
    /// Candidates × iterations (elites, rollouts per candidate, warm start) of the search.
    pub search: String,
    /// `model` or `oracle`.
    pub dynamics: &'static str,
    /// `tokens`, `pixels` or `pose`.
    pub cost: &'static str,
    /// Where the goal prior read the goal from ([`locator_name`]).
    pub locator: String,
    /// `lockstep` or `realtime`.
    pub timing: &'static str,
    /// Whether every episode's plan seeds started from a base set by its world and index
    /// (the default; `--chained-seeds` carries them over from the previous episode instead).
    pub paired_seeds: bool,
    /// The seed salt (`--seed-salt`; 0, the default seeds).
    pub seed_salt: u32,
    /// Actions of each plan carried out before the next observation (`--execute`; 1, MPC).
    pub execute: usize,
    /// The scan in place before planning (`--scan`): its thresholds, or `off`.
    pub scan: String,
    /// Every episode, in order.
    pub outcomes: Vec<EpisodeRecord>,
    /// Successes split by how far the goal's heading differs from the start's
    /// ([`by_start_heading`]): what the camera cannot see at the start is what the planner
    /// misses most.
    pub by_start_heading: Vec<HeadingBucket>,
    /// The ranking audit (`--audit-ranking`), else absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranking: Option<RankingSummary>,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// A writer that remembers every frame written through it (split at `0x00`).
struct RecordingWriter<W: Write> {
    inner: W,
    pending: Vec<u8>,
    frames: FrameOracle,
}

impl<W: Write> Write for RecordingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        // Record first: the reader may decode the frame as soon as the bytes are written.
        for &b in buf {
            self.pending.push(b);
            if b == 0 {
                let frame = std::mem::take(&mut self.pending);
                if let Ok(mut set) = self.frames.lock() {
                    set.insert(frame);
                }
            }
        }
        self.inner.write_all(buf)?;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// What the evaluation's planner node is told: the actions of each plan the camera executes,
/// and the scan it runs ([`plan8_core::node::NodeConfig::scan`]).
type NodeOptions = (usize, Option<plan8_core::scan::ScanConfig>);

/// The planner node of the evaluation on `clock`, with `NodeOptions`, planning with `wm`
/// (the loaded models, or those models wrapped, e.g. in [`OracleLocated`]) described by `info`.
fn host_node<const N: usize, M: WorldModel<Error = ModelError>, C: plan8_firmware_host::Clock>(
    wm: M,
    info: &ModelInfo,
    cem: CemConfig,
    (reply_steps, scan): NodeOptions,
    clock: C,
) -> Result<HostNode<M, C, N, WIDE_POPULATION>> {
    let mut cfg = NodeConfig::new(info.fsq, info.tokenizer_id);
    // The camera executes this many actions of each plan: send no more.
    cfg.reply_steps = u8::try_from(reply_steps.max(1)).unwrap_or(0);
    cfg.scan = scan;
    Ok(HostNode::new(
        cfg,
        cem,
        wm,
        HostScratch::<N>::boxed(),
        clock,
    )?)
}

/// What an oracle locator reads: the camera's pose tap, the reading's error in metres, which
/// readings it answers, and the pixel locator that answers them from the tap's frames (else the
/// true poses do).
type OracleTap = (PoseTap, f32, OracleReadings, Option<PixelLocator>);

/// A planner node for the lockstep transport, on `clock`; with `oracle`, one that locates the
/// goal from the camera's tap (see [`OracleTap`]).
fn lockstep_node<const N: usize>(
    wm: Ensemble,
    cem: CemConfig,
    node_opts: NodeOptions,
    clock: SimClock,
    oracle: Option<OracleTap>,
) -> Result<Box<dyn LockstepNode>> {
    let info = wm.info().clone();
    Ok(match oracle {
        Some((tap, noise_m, readings, pixels)) => Box::new(host_node::<N, _, _>(
            OracleLocated::for_readings(wm, tap, noise_m, readings).with_pixels(pixels),
            &info,
            cem,
            node_opts,
            clock,
        )?),
        None => Box::new(host_node::<N, _, _>(wm, &info, cem, node_opts, clock)?),
    })
}

/// An oracle-dynamics planner for `N`-token frames, with the search and cost of `cfg`.
fn oracle_planner<const N: usize>(
    cfg: &EvalConfig,
    renderer: Renderer,
    encoder: Encoder,
) -> Result<Box<dyn LocalPlanner>> {
    let mut planner = OraclePlanner::<N>::new(
        cfg.cem,
        cfg.cost,
        renderer,
        encoder,
        cfg.cost_model.as_deref(),
    )?;
    if let Some(dir) = &cfg.record_candidates {
        planner.record_candidates(dir)?;
    }
    Ok(Box::new(planner))
}

/// The ranking audit for `N`-token frames ([`RankingAudit::new`]), writing its candidates
/// where `cfg` asks.
fn ranking_audit<const N: usize>(
    cfg: &EvalConfig,
    cem: CemConfig,
    wm: Ensemble,
    renderer: Renderer,
    camera_encoder: Encoder,
    scorer: Encoder,
) -> Result<Box<dyn LocalPlanner>> {
    let mut audit = RankingAudit::<N>::new(cem, wm, renderer, camera_encoder, scorer)?;
    audit.remember_goal(cfg.loop_options.scan.is_some_and(|s| s.remember_goal));
    if let Some(path) = &cfg.audit_candidates {
        audit.write_candidates(path);
    }
    Ok(Box::new(audit))
}

fn planner_thread<const N: usize>(
    wm: Ensemble,
    link: Link,
    cem: CemConfig,
    node_opts: NodeOptions,
) -> Result<std::thread::JoinHandle<Vec<f64>>> {
    let info = wm.info().clone();
    let mut node = host_node::<N, _, _>(wm, &info, cem, node_opts, StdClock::new())?;
    Ok(std::thread::spawn(move || {
        let mut link = Some(link);
        let mut times = Vec::new();
        serve(
            &mut node,
            || link.take().ok_or_else(|| "closed".to_string()),
            ServeOptions {
                deadline: None,
                reconnect: false,
            },
            |s| times.push(f64::from(s.last_plan_us) / 1e3),
        );
        times
    }))
}

/// Where the plan times of a run come from.
enum PlanClock {
    /// The realtime planner thread returns them when the link closes.
    Thread(std::thread::JoinHandle<Vec<f64>>),
    /// The lockstep transport collects them.
    Lockstep(PlanTimes),
    /// The local planner's decisions are timed by the camera.
    Local,
}

/// `; ensemble of M world models: FILE, ...` for a run with `--ensemble` (model dynamics), else
/// nothing: so that a report (and `plan8-sim eval`'s header) says which models predicted.
pub fn ensemble_note(cfg: &EvalConfig) -> String {
    if cfg.ensemble.is_empty() || cfg.dynamics != Dynamics::Model {
        return String::new();
    }
    let files: Vec<String> = std::iter::once(&cfg.world_model)
        .chain(&cfg.ensemble)
        .map(|p| p.display().to_string())
        .collect();
    format!(
        "; ensemble of {} world models: {}",
        files.len(),
        files.join(", ")
    )
}

/// Whether `cfg`'s link injects faults.
fn faulty_link(cfg: &EvalConfig) -> bool {
    !cfg.link.faults.is_clean()
}

/// The wrong token count for eval.
fn token_count_err(n: usize) -> SimError {
    SimError::Model(format!("{n} tokens per frame; eval runs 8 or 16"))
}

/// The trace's tracer (with the run's encoder and, where the run has one, its goal locator)
/// and its file, created (or emptied) at `path`.
fn open_trace(
    cfg: &EvalConfig,
    path: &Path,
) -> Result<(Tracer, std::io::BufWriter<std::fs::File>, PathBuf)> {
    let encoder = Encoder::load(&cfg.encoder).map_err(SimError::from)?;
    let renderer = Renderer::new(CameraConfig::for_encoder_image(encoder.info().image)?)?;
    let locator = match &cfg.goal_locator {
        Some(p) => Some(OnnxGoalLocator::load(p).map_err(SimError::from)?),
        None => None,
    };
    let file = std::fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    Ok((
        Tracer::new(renderer, encoder, locator, cfg.cem.cost),
        std::io::BufWriter::new(file),
        path.to_path_buf(),
    ))
}

/// Runs the evaluation; `progress` gets a line per episode.
pub fn run_eval(
    cfg: &EvalConfig,
    mut progress: impl FnMut(&EpisodeOutcome, usize, usize),
) -> Result<EvalSummary> {
    let t0 = Instant::now();
    if cfg.record_candidates.is_some() && cfg.dynamics != Dynamics::Oracle {
        return Err(SimError::InvalidConfig(
            "candidates are recorded on oracle dynamics (--dynamics oracle --cost tokens)".into(),
        ));
    }
    if cfg.dynamics == Dynamics::Model && cfg.cost == CostKind::Learned {
        return Err(SimError::InvalidConfig(
            "the learned cost scores frames on oracle dynamics only (the planner node plans \
             with the latent cost); use --dynamics oracle"
                .into(),
        ));
    }
    if cfg.dynamics == Dynamics::Oracle && !cfg.ensemble.is_empty() {
        return Err(SimError::InvalidConfig(
            "an ensemble of world models predicts for model dynamics; oracle dynamics run no \
             world model (drop --ensemble or --dynamics oracle)"
                .into(),
        ));
    }
    if cfg.dynamics == Dynamics::Model && cfg.cost != CostKind::Tokens {
        return Err(SimError::InvalidConfig(format!(
            "the world model predicts tokens: model dynamics score tokens, not {}; use \
             --dynamics oracle for the {} cost",
            cfg.cost.name(),
            cfg.cost.name()
        )));
    }
    if cfg.audit_candidates.is_some() && !cfg.audit_ranking {
        return Err(SimError::InvalidConfig(
            "the audit's candidates are written by the ranking audit (--audit-ranking)".into(),
        ));
    }
    if cfg.audit_ranking && (cfg.dynamics != Dynamics::Model || cfg.realtime || faulty_link(cfg)) {
        return Err(SimError::InvalidConfig(
            "the ranking audit runs the world model's search in lockstep on a clean link \
             (--dynamics model, no --realtime, no --faults)"
                .into(),
        ));
    }
    if let Some(noise) = cfg.oracle_locator
        && !(noise.is_finite() && (0.0..=10.0).contains(&noise))
    {
        return Err(SimError::InvalidConfig(format!(
            "the oracle locator's error (--locator-noise) must be in 0..=10 m, got {noise}"
        )));
    }
    if cfg.oracle_locator.is_some()
        && (cfg.dynamics != Dynamics::Model || cfg.realtime || cfg.audit_ranking)
    {
        return Err(SimError::InvalidConfig(
            "the oracle locator answers the planner node on model dynamics in lockstep \
             (--dynamics model, no --realtime, no --audit-ranking)"
                .into(),
        ));
    }
    if cfg.oracle_locator.is_some() && cfg.cem.goal_prior.is_none() {
        return Err(SimError::InvalidConfig(
            "the oracle locator centres the search's goal prior, and this search has none \
             (--goal-prior off, or no goal locator beside the models turned it off)"
                .into(),
        ));
    }
    if cfg.oracle_locator.is_some()
        && cfg.oracle_readings != OracleReadings::All
        && cfg.goal_locator.is_none()
    {
        return Err(SimError::InvalidConfig(
            "an oracle locator for some of the readings needs the goal locator for the others \
             (--goal-locator)"
                .into(),
        ));
    }
    if cfg.pixel_locator.is_some() && cfg.oracle_locator != Some(0.0) {
        return Err(SimError::InvalidConfig(
            "a pixel locator answers the oracle locator's readings, without noise \
             (--locator oracle, oracle-first or oracle-later, no --locator-noise)"
                .into(),
        ));
    }
    // The camera's poses, for an oracle locator (with the pixel locator that reads its frames).
    let tap = PoseTap::new();
    let oracle_tap = |pixels: Option<PixelLocator>| {
        cfg.oracle_locator
            .map(|noise| (tap.clone(), noise, cfg.oracle_readings, pixels))
    };
    let node_opts = (cfg.loop_options.execute, cfg.loop_options.scan);
    // The search as run: the rollout is resolved once the world model is loaded.
    let mut cem = cfg.cem;
    let oracle: FrameOracle = Arc::new(Mutex::new(HashSet::new()));
    let faulty = faulty_link(cfg);
    let sim = |salt: u64| -> Result<Option<LinkSim>> {
        if faulty || cfg.pace {
            Ok(Some(LinkSim::new(cfg.link, cfg.link_seed ^ salt)?))
        } else {
            Ok(None)
        }
    };
    let camera_link = |transport: Box<dyn CameraTransport>| -> Result<CameraLink> {
        Ok(CameraLink::with_transport(
            transport,
            sim(1)?,
            sim(2)?,
            cfg.pace,
            Some(oracle.clone()),
        ))
    };
    let (encoder, cam_link, clock, mut local, tokens, precision) = match cfg.dynamics {
        Dynamics::Model => {
            let m = 1 + cfg.ensemble.len();
            if !cem.rollouts.is_multiple_of(m) || !HOST_BATCH.is_multiple_of(m) {
                return Err(SimError::InvalidConfig(format!(
                    "an ensemble of {m} world models needs rollouts per candidate (--rollouts \
                     {}) and the planner's batch of {HOST_BATCH} rows that it divides, so that \
                     every candidate is rolled out by each member equally often",
                    cem.rollouts
                )));
            }
            // Each member runs its share of every batch: its lanes get plans for that share.
            let options = plan8_onnx::LoadOptions {
                batch: Some(HOST_BATCH / m),
                runtime: cfg.runtime,
                ..Default::default()
            };
            let (encoder, wm) = plan8_onnx::load_pair_with(&cfg.encoder, &cfg.world_model, options)
                .map_err(SimError::from)?;
            if wm.head() != HeadKind::Factorized {
                return Err(SimError::Model(format!(
                    "{}: eval runs factorized-head world models",
                    cfg.world_model.display()
                )));
            }
            let mut members = vec![wm];
            for path in &cfg.ensemble {
                let member = OnnxWorldModel::load_with(path, options).map_err(SimError::from)?;
                members.push(member);
            }
            let mut wm = Ensemble::new(members).map_err(SimError::from)?;
            match (&cfg.goal_locator, cem.goal_prior.is_some()) {
                // The oracle answers every reading: the model's locator is not loaded.
                _ if cfg.oracle_locator.is_some() && cfg.oracle_readings == OracleReadings::All => {
                }
                (Some(path), true) => {
                    let locator = OnnxGoalLocator::load(path).map_err(SimError::from)?;
                    wm = wm.with_goal_locator(locator).map_err(SimError::from)?;
                }
                // No locator: the search runs without the prior, and the report says so.
                (None, true) => cem.goal_prior = None,
                (_, false) => {}
            }
            let info = wm.info().clone();
            cem.rollout = info.rollout_for(cfg.rollout, cem.horizon)?;
            if cfg.audit_ranking {
                let renderer =
                    Renderer::new(CameraConfig::for_encoder_image(encoder.info().image)?)?;
                let camera_encoder = Encoder::load(&cfg.encoder).map_err(SimError::from)?;
                let scorer = Encoder::load(&cfg.encoder).map_err(SimError::from)?;
                let audit = match info.tokens {
                    8 => ranking_audit::<8>(cfg, cem, wm, renderer, camera_encoder, scorer)?,
                    16 => ranking_audit::<16>(cfg, cem, wm, renderer, camera_encoder, scorer)?,
                    n => return Err(token_count_err(n)),
                };
                let link = camera_link(Box::<Unconnected>::default())?;
                (
                    encoder,
                    link,
                    PlanClock::Local,
                    Some(audit),
                    info.tokens,
                    info.precision,
                )
            } else {
                let (link, clock) = if cfg.realtime {
                    let pipe = |what: &str| {
                        std::io::pipe().map_err(|e| {
                            SimError::link_io(format!("cannot create the {what} pipe"), e)
                        })
                    };
                    let (to_cam_r, to_cam_w) = pipe("planner→camera")?;
                    let (to_planner_r, to_planner_w) = pipe("camera→planner")?;
                    let planner_link = Link::from_parts(
                        Box::new(to_planner_r),
                        Box::new(RecordingWriter {
                            inner: to_cam_w,
                            pending: Vec::new(),
                            frames: oracle.clone(),
                        }),
                    );
                    let handle = match info.tokens {
                        8 => planner_thread::<8>(wm, planner_link, cem, node_opts)?,
                        16 => planner_thread::<16>(wm, planner_link, cem, node_opts)?,
                        n => return Err(token_count_err(n)),
                    };
                    let link = camera_link(Box::new(OsTransport::new(Link::from_parts(
                        Box::new(to_cam_r),
                        Box::new(to_planner_w),
                    ))))?;
                    (link, PlanClock::Thread(handle))
                } else {
                    let clock = SimClock::new();
                    // A pixel locator reads the camera's frames, of the encoder's size.
                    let pixels = match &cfg.pixel_locator {
                        Some(path) => {
                            let (h, w) = encoder.info().image.unwrap_or((64, 64));
                            Some(PixelLocator::load(path, w, h)?)
                        }
                        None => None,
                    };
                    let located = oracle_tap(pixels);
                    let node = match info.tokens {
                        8 => lockstep_node::<8>(wm, cem, node_opts, clock.clone(), located)?,
                        16 => lockstep_node::<16>(wm, cem, node_opts, clock.clone(), located)?,
                        n => return Err(token_count_err(n)),
                    };
                    let times = PlanTimes::default();
                    let transport =
                        LockstepTransport::new(node, clock, Some(oracle.clone()), times.clone())?;
                    (
                        camera_link(Box::new(transport))?,
                        PlanClock::Lockstep(times),
                    )
                };
                (encoder, link, clock, None, info.tokens, info.precision)
            }
        }
        Dynamics::Oracle => {
            let encoder = Encoder::load(&cfg.encoder).map_err(SimError::from)?;
            let scorer_encoder = Encoder::load(&cfg.encoder).map_err(SimError::from)?;
            let info = encoder.info().clone();
            let renderer = Renderer::new(CameraConfig::for_encoder_image(info.image)?)?;
            let planner = match info.tokens {
                8 => oracle_planner::<8>(cfg, renderer, scorer_encoder)?,
                16 => oracle_planner::<16>(cfg, renderer, scorer_encoder)?,
                n => return Err(token_count_err(n)),
            };
            let link = camera_link(Box::<Unconnected>::default())?;
            (
                encoder,
                link,
                PlanClock::Local,
                Some(planner),
                info.tokens,
                info.precision,
            )
        }
    };
    let renderer = Renderer::new(CameraConfig::for_encoder_image(encoder.info().image)?)?;
    let tokenizer_id = format!("{:016x}", encoder.info().tokenizer_id);
    let worlds: Vec<u64> = cfg.world_seeds.clone().collect();
    let total = worlds.len() * cfg.episodes_per_world as usize;
    let mut outcomes = Vec::with_capacity(total);
    let mut camera = Camera::new(
        World::generate(*cfg.world_seeds.start()),
        renderer,
        encoder,
        cam_link,
        LoopOptions {
            // A scan in this process judges views by the planner's cost.
            scan_cost: cfg.cem.cost,
            ..cfg.loop_options
        },
    );
    if cfg.oracle_locator.is_some() {
        camera.set_pose_tap(tap.clone());
    }
    if local.is_none() {
        camera.handshake()?;
    }
    let mut tracer = match &cfg.trace {
        Some(path) => Some(open_trace(cfg, path)?),
        None => None,
    };
    for &seed in &worlds {
        camera.set_world(World::generate(seed));
        for e in 0..cfg.episodes_per_world {
            let spec = EpisodeSpec::new(camera.world(), e, cfg.goal_steps)?;
            if cfg.paired_seeds {
                let salt = cfg.seed_salt.wrapping_mul(SEED_SALT_STRIDE);
                camera.start_episode_at(
                    paired_episode_index(seed, cfg.episodes_per_world, e).wrapping_add(salt),
                );
            }
            let out = match local.as_mut() {
                Some(p) => camera.run_episode_local(spec, p.as_mut(), |_, _, _| {})?,
                None => camera.run_episode(spec, |_, _, _| {})?,
            };
            if let Some((tracer, file, path)) = tracer.as_mut() {
                let ticks = tracer.episode(camera.world(), &out)?;
                trace::write_lines(file, path, &ticks)?;
            }
            progress(&out, outcomes.len() + 1, total);
            outcomes.push(out);
        }
    }
    if let Some(p) = local.as_mut() {
        p.finish()?;
    }
    if let Some((_, file, path)) = tracer.as_mut() {
        file.flush().map_err(|e| SimError::io(path.as_path(), e))?;
    }
    let cam_stats = camera.stats();
    drop(camera); // closes the pipes: a realtime planner sees end of file and returns
    let records: Vec<EpisodeRecord> = outcomes
        .iter()
        .map(|o| EpisodeRecord {
            world_seed: o.spec.world_seed,
            index: o.spec.index,
            success: o.success,
            steps: o.steps,
            position_error_m: o.position_error_m,
            yaw_error_rad: o.yaw_error_rad,
            start_distance_m: position_error_m(o.spec.start, o.spec.goal),
            start_yaw_error_rad: yaw_error_rad(o.spec.start, o.spec.goal),
        })
        .collect();
    let reached: Vec<bool> = records.iter().map(|r| r.success).collect();
    let ranking = local
        .as_ref()
        .and_then(|p| p.ranking())
        .map(|rows| RankingSummary::of(rows, &reached));
    let reply: Vec<f64> = outcomes
        .iter()
        .flat_map(|o| o.reply_ms.iter().copied())
        .collect();
    let plan_ms = match clock {
        PlanClock::Thread(handle) => handle
            .join()
            .map_err(|_| SimError::Link("the planner thread panicked".into()))?,
        PlanClock::Lockstep(times) => times.lock().map(|v| v.clone()).unwrap_or_default(),
        PlanClock::Local => reply.clone(),
    };
    let n = outcomes.len().max(1) as f64;
    let successes = outcomes.iter().filter(|o| o.success).count();
    let c = &cem;
    Ok(EvalSummary {
        episodes: outcomes.len(),
        successes,
        success_rate: successes as f64 / n,
        mean_final_position_error_m: outcomes
            .iter()
            .map(|o| f64::from(o.position_error_m))
            .sum::<f64>()
            / n,
        mean_final_yaw_error_rad: outcomes
            .iter()
            .map(|o| f64::from(o.yaw_error_rad))
            .sum::<f64>()
            / n,
        plan_latency_ms: Percentiles::of(&plan_ms),
        reply_latency_ms: Percentiles::of(&reply),
        frames_sent: cam_stats.frames_sent,
        frames_rejected: cam_stats.frames_rejected + cam_stats.frames_rejected_by_planner,
        corrupt_frames_accepted: cam_stats.corrupt_frames_accepted,
        bytes_per_observation: cam_stats.observation_bytes as f64
            / cam_stats.observations_sent.max(1) as f64,
        max_observation_frame_bytes: cam_stats.max_observation_frame_bytes,
        reply_timeouts: cam_stats.reply_timeouts,
        observation_retries: cam_stats.observation_retries,
        goal_resends: cam_stats.goal_resends,
        link_faults: cfg.link.faults.to_string(),
        goal_steps: cfg.goal_steps,
        tokens,
        precision,
        tokenizer_id,
        world_seeds: format!("{}-{}", cfg.world_seeds.start(), cfg.world_seeds.end()),
        parametrisation: c.parametrisation.name(),
        search: format!(
            "{} x {} (elites {}, rollouts {}, warm start {}, {})",
            c.population,
            c.iterations,
            c.elites,
            c.rollouts,
            if c.warm_start {
                format!("std floor {}", c.warm_std_floor)
            } else {
                "off".into()
            },
            super::report::sampling_settings(c, None)
        ) + &ensemble_note(cfg),
        dynamics: cfg.dynamics.name(),
        cost: cfg.cost.name(),
        locator: locator_name(cfg),
        timing: match (cfg.dynamics, cfg.realtime) {
            (Dynamics::Model, true) => "realtime",
            _ => "lockstep",
        },
        paired_seeds: cfg.paired_seeds,
        seed_salt: cfg.seed_salt,
        execute: cfg.loop_options.execute,
        scan: scan_name(cfg.loop_options.scan),
        by_start_heading: by_start_heading(&records),
        outcomes: records,
        ranking,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// How a report names where the goal prior's readings came from: `model` (the goal locator,
/// or none where the search has no prior), `oracle`, `oracle at the first view` or `oracle
/// after the first view`, with `, noise M m` where the oracle's readings have an error.
pub fn locator_name(cfg: &EvalConfig) -> String {
    let Some(n) = cfg.oracle_locator else {
        return "model".into();
    };
    let which = match (cfg.oracle_readings, &cfg.pixel_locator) {
        (OracleReadings::All, None) => "oracle",
        (OracleReadings::FirstView, None) => "oracle at the first view",
        (OracleReadings::LaterViews, None) => "oracle after the first view",
        (OracleReadings::All, Some(_)) => "pixels",
        (OracleReadings::FirstView, Some(_)) => "pixels at the first view",
        (OracleReadings::LaterViews, Some(_)) => "pixels after the first view",
    };
    if n > 0.0 {
        format!("{which}, noise {n} m")
    } else {
        which.into()
    }
}

/// How a report names a scan: `trigger T, found F, step S rad`, with `, located heading
/// above Y rad` when the locator's trigger is on and `, goal remembered` with the goal memory,
/// or `off`.
pub fn scan_name(scan: Option<plan8_core::scan::ScanConfig>) -> String {
    match scan {
        Some(c) => {
            let yaw = if c.trigger_located_yaw_rad.is_finite() {
                format!(", located heading above {} rad", c.trigger_located_yaw_rad)
            } else {
                String::new()
            };
            let memory = if c.remember_goal {
                ", goal remembered"
            } else {
                ""
            };
            format!(
                "trigger {}, found {}, step {} rad{yaw}{memory}",
                c.trigger_cost, c.found_cost, c.step_rad
            )
        }
        None => "off".into(),
    }
}

/// Parses `A-B` (inclusive) into a seed range, refusing reversed ranges.
pub fn parse_seed_range(s: &str) -> Result<RangeInclusive<u64>> {
    let bad = |why: &str| {
        SimError::InvalidConfig(format!(
            "--world-seeds `{s}`: {why}; expected A-B, e.g. 0-9"
        ))
    };
    let (a, b) = s.split_once('-').unwrap_or((s, s));
    let a: u64 = a.trim().parse().map_err(|_| bad("not a number"))?;
    let b: u64 = b.trim().parse().map_err(|_| bad("not a number"))?;
    if a > b {
        return Err(bad("the first seed is larger than the last"));
    }
    Ok(a..=b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(start_yaw_error_rad: f32, success: bool) -> EpisodeRecord {
        EpisodeRecord {
            world_seed: 1,
            index: 0,
            success,
            steps: 3,
            position_error_m: 0.1,
            yaw_error_rad: 0.1,
            start_distance_m: 1.0,
            start_yaw_error_rad,
        }
    }

    #[test]
    fn episodes_split_by_start_heading_into_half_open_buckets_with_pi_in_the_last() {
        let records = [
            record(0.0, true),
            record(0.74, false),
            record(0.75, true),
            record(1.49, true),
            record(1.5, false),
            record(std::f32::consts::PI, true),
        ];
        let b = by_start_heading(&records);
        let counts: Vec<_> = b.iter().map(|b| (b.episodes, b.successes)).collect();
        assert_eq!(counts, [(2, 1), (2, 2), (2, 1)]);
        assert_eq!((b[0].from_rad, b[2].to_rad), (0.0, std::f32::consts::PI));
        assert!(by_start_heading(&[]).iter().all(|b| b.episodes == 0));
    }
}
