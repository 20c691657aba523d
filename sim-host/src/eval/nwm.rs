//! `plan8-sim nwm-eval`: the open-loop NWM protocol (DESIGN.md, "Evaluation protocol") on
//! exploration trajectories of worlds the models never saw, for every shipped model pair and
//! latent cost asked for, beside baselines on the same samples.
//!
//! Each sample (see [`crate::eval::split`]) gives four history frames ending at the start and a
//! goal frame 8 steps later. A planner returns 8 actions; the poses it claims to reach are those
//! actions integrated from the true start pose without obstacles ([`Pose::moved_by`]), and
//! they are scored against the ground truth with ATE and RPE. The planners:
//!
//! - **world model**: plan8's CEM with the NWM configuration ([`CemConfig::nwm`]) through the
//!   ONNX world model, latent L1 or L2 cost of the predicted final frame against the goal's
//!   tokens;
//! - **oracle dynamics**: the same CEM (same seed, so the same first-iteration candidates) and
//!   the same cost, but each candidate's final frame is simulated (collisions included),
//!   rendered and encoded: only the world model is replaced, which isolates its error from
//!   the tokenizer's and the cost's;
//! - **oracle, pixels**: oracle dynamics scored on the camera frames instead of tokens: the
//!   mean absolute RGB difference between each candidate's rendered final view (64 × 64, the
//!   default camera) and the goal frame, the reference the tokens' cost is measured against;
//! - **pose oracle**: the same CEM on the true final pose's distance to the goal pose
//!   (`‖Δposition‖ + 0.5 m/rad · |Δyaw|`), the best a planner of this parametrisation can do;
//! - **zero action**: standing still;
//! - **random actions**: one candidate drawn from the CEM's initial Gaussian, unscored.
//!
//! Samples are drawn from trajectories recorded on the fly with [`record_motion`]
//! (trajectory indices from 0). Training datasets use the same streams, so the world seeds must
//! be ones the models were not trained on: the default, 900100–900119, lies in the
//! development range above the shipped models' training (0..500) and model-card (900000..900060)
//! worlds.

use std::collections::HashMap;
use std::ops::RangeInclusive;
use std::path::PathBuf;
use std::time::Instant;

use plan8_core::profile::{HOST_BATCH, HostScratch, NwmPlanner};
use plan8_core::{
    Action, CemConfig, GoalCodes, HeadKind, HistoryWindow, LatentCost, Parametrisation, TokenFrame,
    WorldModel,
};
use plan8_onnx::{Encoder, LoadOptions, OnnxWorldModel};
use serde::Serialize;

use crate::dataset::record_motion;
use crate::error::{Result, SimError};
use crate::eval::Percentiles;
use crate::eval::bench::machine_description;
use crate::eval::split::{EvalSample, EvalSplitConfig, TrajectoryMotion, sample_split};
use crate::frame::Frame;
use crate::render::{CameraConfig, Renderer};
use crate::robot::Robot;
use crate::world::Pose;
use crate::world::World;

/// One encoder and world-model pair to evaluate.
#[derive(Clone, Debug)]
pub struct ModelPair {
    /// Encoder ONNX file.
    pub encoder: PathBuf,
    /// World-model ONNX file.
    pub world_model: PathBuf,
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct NwmEvalConfig {
    /// World seeds, inclusive (worlds the models were not trained on, below 1,000,000).
    pub world_seeds: RangeInclusive<u64>,
    /// Exploration trajectories recorded per world.
    pub trajectories_per_world: u32,
    /// Frames per trajectory.
    pub frames_per_trajectory: u32,
    /// How samples are drawn from the trajectories.
    pub split: EvalSplitConfig,
    /// The model pairs; each is evaluated with every cost.
    pub models: Vec<ModelPair>,
    /// Latent costs.
    pub costs: Vec<LatentCost>,
    /// Candidate parametrisation (the protocol's is the straight line).
    pub parametrisation: Parametrisation,
    /// World-model lanes.
    pub lanes: usize,
    /// Seed of every plan (sample `i` plans with `seed + i`).
    pub plan_seed: u64,
    /// What computes the world models.
    pub runtime: plan8_onnx::Runtime,
}

/// Mean open-loop errors of one planner over all samples.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Row {
    /// `world model`, `oracle dynamics`, `oracle, pixels`, `pose oracle`, `zero action` or
    /// `random actions`.
    pub planner: String,
    /// Tokens per frame (planners that use the models).
    pub tokens: Option<usize>,
    /// `f32` or `int8` (planners that use the models).
    pub precision: Option<String>,
    /// `l1` or `l2` (planners that use the latent cost).
    pub cost: Option<String>,
    /// Samples scored.
    pub samples: usize,
    /// Mean ATE, metres.
    pub ate_m: f64,
    /// Mean RPE, metres.
    pub rpe_m: f64,
    /// Wall time of one trajectory optimisation (world-model planner only).
    pub plan_latency_ms: Option<Percentiles>,
}

/// One of the issue's targets, checked on the rows.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Comparison {
    /// What is compared.
    pub what: String,
    /// The ratio measured.
    pub ratio: f64,
    /// The target, as text.
    pub target: String,
    /// Whether the ratio meets it.
    pub met: bool,
}

/// The result; with `--json` it is the last line of stdout.
#[derive(Clone, Debug, Serialize)]
pub struct NwmEvalReport {
    /// CPU model and logical cores.
    pub machine: String,
    /// World seeds, `A-B`.
    pub world_seeds: String,
    /// Trajectories the samples came from.
    pub trajectories: usize,
    /// Samples per planner.
    pub samples: usize,
    /// History frames τ.
    pub history_frames: usize,
    /// Horizon H in steps.
    pub horizon_steps: usize,
    /// Candidate parametrisation.
    pub parametrisation: String,
    /// One row per planner, model pair and cost.
    pub rows: Vec<Row>,
    /// The targets of the evaluation issue.
    pub comparisons: Vec<Comparison>,
}

fn cost_name(c: LatentCost) -> &'static str {
    match c {
        LatentCost::L1 => "l1",
        LatentCost::L2 => "l2",
    }
}

/// The poses `actions` reach from `start` without obstacles.
fn integrate(start: Pose, actions: &[Action]) -> Vec<Pose> {
    actions
        .iter()
        .scan(start, |p, a| {
            *p = p.moved_by(*a);
            Some(*p)
        })
        .collect()
}

/// Where the simulated robot ends after `actions` from `start`, collisions included.
fn simulate(world: &World, start: Pose, actions: &[Action]) -> Result<Pose> {
    let mut robot = Robot::new(world, start)?;
    for a in actions {
        robot.step(world, *a);
    }
    Ok(robot.pose())
}

/// Running means of ATE and RPE.
#[derive(Default)]
struct Errors {
    ate: Vec<f64>,
    rpe: Vec<f64>,
    latency_ms: Vec<f64>,
}

impl Errors {
    fn add(&mut self, sample: &EvalSample, actions: &[Action]) -> Result<()> {
        let start = sample.start_pose().ok_or_else(|| {
            SimError::InvalidConfig(format!("sample of {} has no poses", sample.trajectory_id))
        })?;
        let e = sample.evaluate_open_loop(&integrate(start, actions))?;
        self.ate.push(e.ate_m);
        self.rpe.push(e.rpe_m);
        Ok(())
    }

    fn row(&self, planner: &str, model: Option<(usize, &str)>, cost: Option<LatentCost>) -> Row {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        Row {
            planner: planner.to_string(),
            tokens: model.map(|m| m.0),
            precision: model.map(|m| m.1.to_string()),
            cost: cost.map(|c| cost_name(c).to_string()),
            samples: self.ate.len(),
            ate_m: mean(&self.ate),
            rpe_m: mean(&self.rpe),
            plan_latency_ms: (!self.latency_ms.is_empty())
                .then(|| Percentiles::of(&self.latency_ms)),
        }
    }
}

/// A sample with its rendered history and goal frames.
struct Prepared {
    sample: EvalSample,
    history: Vec<Frame>,
    goal: Frame,
}

/// Runs the evaluation; `progress(stage, done, total)` after each sample of each stage.
pub fn run_nwm_eval(
    cfg: &NwmEvalConfig,
    mut progress: impl FnMut(&str, usize, usize),
) -> Result<NwmEvalReport> {
    if cfg.models.is_empty() || cfg.costs.is_empty() {
        return Err(SimError::InvalidConfig(
            "nwm-eval needs at least one model pair and one cost".into(),
        ));
    }
    if *cfg.world_seeds.end() >= crate::HELD_OUT_SEED_START {
        return Err(SimError::InvalidConfig(
            "world seeds from 1000000 up are reserved for the final held-out evaluation".into(),
        ));
    }
    // Every model is loaded and checked before any work.
    let options = LoadOptions {
        lanes: cfg.lanes,
        batch: Some(HOST_BATCH),
        runtime: cfg.runtime,
        ..Default::default()
    };
    let mut loaded = Vec::new();
    for pair in &cfg.models {
        let (encoder, wm) = plan8_onnx::load_pair_with(&pair.encoder, &pair.world_model, options)
            .map_err(SimError::from)?;
        if wm.head() != HeadKind::Factorized {
            return Err(SimError::Model(format!(
                "{}: nwm-eval runs factorized-head world models",
                pair.world_model.display()
            )));
        }
        if !matches!(wm.info().tokens, 8 | 16) {
            return Err(SimError::Model(format!(
                "{}: {} tokens per frame; nwm-eval runs 8 or 16",
                pair.world_model.display(),
                wm.info().tokens
            )));
        }
        loaded.push((encoder, wm));
    }
    // Trajectories and samples.
    let mut worlds = HashMap::new();
    let mut motions = Vec::new();
    for seed in cfg.world_seeds.clone() {
        let world = World::generate(seed);
        for t in 0..cfg.trajectories_per_world {
            let m = record_motion(&world, t, cfg.frames_per_trajectory)?;
            motions.push((crate::dataset::Trajectory::id_for(seed, t), seed, m));
        }
        worlds.insert(seed, world);
    }
    let views: Vec<TrajectoryMotion<'_>> = motions
        .iter()
        .map(|(id, seed, m)| TrajectoryMotion {
            id,
            world_seed: *seed,
            poses: &m.poses,
            actions: &m.actions,
        })
        .collect();
    let split = sample_split(&views, &cfg.split)?;
    if split.samples.is_empty() {
        return Err(SimError::InvalidConfig(format!(
            "no samples: trajectories of {} frames are shorter than {} history frames + {} steps",
            cfg.frames_per_trajectory, cfg.split.history_frames, cfg.split.horizon_steps
        )));
    }
    if cfg.split.history_frames != 4 || cfg.split.horizon_steps != 8 {
        return Err(SimError::InvalidConfig(
            "nwm-eval runs the NWM protocol: 4 history frames, 8 steps".into(),
        ));
    }

    let mut base = CemConfig::nwm(8);
    base.parametrisation = cfg.parametrisation;
    let mut rows = Vec::new();
    let total = split.samples.len();

    // Baselines that need no model.
    let (mut zero, mut random, mut pose, mut pixels) = (
        Errors::default(),
        Errors::default(),
        Errors::default(),
        Errors::default(),
    );
    let mut camera = Renderer::new(CameraConfig::default())?;
    let mut planner = NwmPlanner::new(base, plan8_core::Fsq::default_levels())?;
    for (i, s) in split.samples.iter().enumerate() {
        let world = &worlds[&s.world_seed];
        let start = s
            .start_pose()
            .ok_or_else(|| SimError::InvalidConfig("empty sample".into()))?;
        let goal = s.goal_pose().unwrap_or(start);
        let seed = cfg.plan_seed.wrapping_add(i as u64);
        zero.add(s, &[Action::STOP; 8])?;
        let r = planner.plan_with_cost(seed, |_| Ok::<f32, SimError>(0.0))?;
        random.add(s, r.actions())?;
        let p = planner.plan_with_cost(seed, |a| {
            let end = simulate(world, start, a)?;
            Ok::<f32, SimError>(crate::eval::oracle::pose_cost(end, goal))
        })?;
        pose.add(s, p.actions())?;
        let goal_frame = camera.render(world, goal)?;
        let px = planner.plan_with_cost(seed, |a| {
            let end = simulate(world, start, a)?;
            Ok::<f32, SimError>(camera.render(world, end)?.mean_abs_diff(&goal_frame)? as f32)
        })?;
        pixels.add(s, px.actions())?;
        progress("baselines", i + 1, total);
    }
    rows.push(zero.row("zero action", None, None));
    rows.push(random.row("random actions", None, None));
    rows.push(pose.row("pose oracle", None, None));
    rows.push(pixels.row("oracle, pixels", None, None));

    for (pair, (mut encoder, wm)) in cfg.models.iter().zip(loaded) {
        // Every sample's frames at this encoder's resolution (a few hundred renders: cheap).
        let mut r = Renderer::new(CameraConfig::for_encoder_image(encoder.info().image)?)?;
        let mut prepared = Vec::with_capacity(split.samples.len());
        for s in &split.samples {
            let world = &worlds[&s.world_seed];
            let poses = &motions
                .iter()
                .find(|(id, _, _)| *id == s.trajectory_id)
                .ok_or_else(|| SimError::InvalidConfig("sample without trajectory".into()))?
                .2
                .poses;
            let history = s
                .history_indices
                .iter()
                .map(|&k| r.render(world, poses[k]))
                .collect::<Result<Vec<_>>>()?;
            let goal = r.render(world, poses[s.goal_index])?;
            prepared.push(Prepared {
                sample: s.clone(),
                history,
                goal,
            });
        }
        let tokens = wm.info().tokens;
        let label = format!("{tokens} tok {}", wm.info().precision);
        let ctx = Ctx {
            cfg,
            base,
            worlds: &worlds,
            prepared: &prepared,
        };
        let new_rows = match tokens {
            8 => ctx.model_rows::<8>(&mut encoder, wm, &mut r, &label, &mut progress)?,
            16 => ctx.model_rows::<16>(&mut encoder, wm, &mut r, &label, &mut progress)?,
            n => {
                return Err(SimError::Model(format!(
                    "{}: {n} tokens per frame; nwm-eval runs 8 or 16",
                    pair.world_model.display()
                )));
            }
        };
        rows.extend(new_rows);
    }
    let comparisons = compare(&rows);
    Ok(NwmEvalReport {
        machine: machine_description(),
        world_seeds: format!("{}-{}", cfg.world_seeds.start(), cfg.world_seeds.end()),
        trajectories: motions.len(),
        samples: total,
        history_frames: cfg.split.history_frames,
        horizon_steps: cfg.split.horizon_steps,
        parametrisation: cfg.parametrisation.name().to_string(),
        rows,
        comparisons,
    })
}

/// What every model pair's evaluation shares.
struct Ctx<'a> {
    cfg: &'a NwmEvalConfig,
    base: CemConfig,
    worlds: &'a HashMap<u64, World>,
    prepared: &'a [Prepared],
}

impl Ctx<'_> {
    /// The world-model and oracle-dynamics rows of one model pair, one of each per cost.
    fn model_rows<const N: usize>(
        &self,
        encoder: &mut Encoder,
        mut wm: OnnxWorldModel,
        renderer: &mut Renderer,
        label: &str,
        progress: &mut impl FnMut(&str, usize, usize),
    ) -> Result<Vec<Row>> {
        let info = wm.info().clone();
        let mut encode = |frame: &Frame| -> Result<[u16; N]> {
            let mut t = [0u16; N];
            encoder
                .encode(frame.as_bytes(), 1, &mut t)
                .map_err(SimError::from)?;
            Ok(t)
        };
        let mut inputs = Vec::with_capacity(self.prepared.len());
        for p in self.prepared {
            let mut history = HistoryWindow::<N, 4>::new();
            for f in &p.history {
                history.push(encode(f)?);
            }
            inputs.push((history, TokenFrame::new(encode(&p.goal)?)));
        }
        let mut scratch = HostScratch::<N>::boxed();
        let model = Some((N, info.precision.as_str()));
        let mut rows = Vec::new();
        let total = self.prepared.len();
        for &cost in &self.cfg.costs {
            let mut c = self.base;
            c.maskgit = CemConfig::nwm(N).maskgit;
            c.cost = cost;
            let mut planner = NwmPlanner::new(c, info.fsq)?;
            let (mut learned, mut oracle) = (Errors::default(), Errors::default());
            let stage = format!("{label} {}", cost_name(cost));
            for (i, (p, (history, goal))) in self.prepared.iter().zip(&inputs).enumerate() {
                let seed = self.cfg.plan_seed.wrapping_add(i as u64);
                let t = Instant::now();
                let plan = planner
                    .plan(&mut wm, history, goal, &mut scratch, seed)
                    .map_err(SimError::from)?;
                learned.latency_ms.push(t.elapsed().as_secs_f64() * 1e3);
                learned.add(&p.sample, plan.actions())?;

                let world = &self.worlds[&p.sample.world_seed];
                let start = p.sample.start_pose().unwrap_or(Pose::new(0.0, 0.0, 0.0));
                let codes =
                    GoalCodes::new(&info.fsq, cost, &goal.tokens).map_err(SimError::from)?;
                let plan = planner.plan_with_cost(seed, |a| {
                    let end = simulate(world, start, a)?;
                    let frame = renderer.render(world, end)?;
                    codes.frame_cost(&encode(&frame)?).map_err(SimError::from)
                })?;
                oracle.add(&p.sample, plan.actions())?;
                progress(&stage, i + 1, total);
            }
            rows.push(learned.row("world model", model, Some(cost)));
            rows.push(oracle.row("oracle dynamics", model, Some(cost)));
        }
        Ok(rows)
    }
}

/// The issue's targets on the rows: world model vs oracle dynamics (≤ 1.15×), both vs zero
/// action, int8 vs f32 (≤ 1.05×).
pub fn compare(rows: &[Row]) -> Vec<Comparison> {
    let mut out = Vec::new();
    let zero = rows.iter().find(|r| r.planner == "zero action");
    let find = |planner: &str, tokens, precision: &str, cost: &Option<String>| {
        rows.iter().find(|r| {
            r.planner == planner
                && r.tokens == Some(tokens)
                && r.precision.as_deref() == Some(precision)
                && &r.cost == cost
        })
    };
    let mut check = |what: String, ratio: f64, limit: f64, note: &str| {
        out.push(Comparison {
            what,
            ratio,
            target: format!("<= {limit}{note}"),
            met: ratio <= limit,
        });
    };
    const FAR_BELOW: &str = " (far below zero action)";
    for r in rows.iter().filter(|r| r.planner == "world model") {
        let (Some(n), Some(prec)) = (r.tokens, r.precision.as_deref()) else {
            continue;
        };
        let cost = r.cost.clone().unwrap_or_default();
        let tag = format!("{n} tok {prec} {cost}");
        if let Some(o) = find("oracle dynamics", n, prec, &r.cost) {
            let what = format!("{tag}: world-model ATE / oracle-dynamics ATE");
            check(what, r.ate_m / o.ate_m, 1.15, "");
            if let Some(z) = zero {
                let what = format!("{tag}: oracle-dynamics ATE / zero-action ATE");
                check(what, o.ate_m / z.ate_m, 0.5, FAR_BELOW);
            }
        }
        if let Some(z) = zero {
            let what = format!("{tag}: world-model ATE / zero-action ATE");
            check(what, r.ate_m / z.ate_m, 0.5, FAR_BELOW);
        }
        if prec == "int8"
            && let Some(f) = find("world model", n, "f32", &r.cost)
        {
            let what = format!("{n} tok {cost}: int8 ATE / f32 ATE");
            check(what, r.ate_m / f.ate_m, 1.05, "");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(planner: &str, tokens: Option<usize>, precision: Option<&str>, ate: f64) -> Row {
        Row {
            planner: planner.into(),
            tokens,
            precision: precision.map(str::to_string),
            cost: tokens.map(|_| "l1".to_string()),
            samples: 10,
            ate_m: ate,
            rpe_m: ate / 4.0,
            plan_latency_ms: None,
        }
    }

    #[test]
    fn comparisons_follow_the_issue_targets() {
        let rows = vec![
            row("zero action", None, None, 2.0),
            row("world model", Some(8), Some("f32"), 1.1),
            row("oracle dynamics", Some(8), Some("f32"), 1.0),
            row("world model", Some(8), Some("int8"), 1.21),
            row("oracle dynamics", Some(8), Some("int8"), 1.0),
        ];
        let c = compare(&rows);
        let get = |what: &str| c.iter().find(|x| x.what == what).unwrap();
        let wm = get("8 tok f32 l1: world-model ATE / oracle-dynamics ATE");
        assert!((wm.ratio - 1.1).abs() < 1e-12 && wm.met);
        assert!(!get("8 tok int8 l1: world-model ATE / oracle-dynamics ATE").met);
        let q = get("8 tok l1: int8 ATE / f32 ATE");
        assert!((q.ratio - 1.1).abs() < 1e-12 && !q.met);
        assert!(!get("8 tok f32 l1: world-model ATE / zero-action ATE").met);
        assert_eq!(c.len(), 7);
    }

    #[test]
    fn integrate_follows_the_robot_frame() {
        let p = integrate(
            Pose::new(1.0, 2.0, std::f32::consts::FRAC_PI_2),
            &[Action::new(1.0, 0.0, 0.0), Action::new(0.0, 1.0, 0.0)],
        );
        assert!((p[0].x_m - 1.0).abs() < 1e-6 && (p[0].y_m - 3.0).abs() < 1e-6);
        assert!((p[1].x_m - 0.0).abs() < 1e-6 && (p[1].y_m - 3.0).abs() < 1e-6);
    }
}
