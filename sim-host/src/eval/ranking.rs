//! The world model's ranking audit of `plan8-sim eval --audit-ranking`: how well the world
//! model's costs order one plan's candidates, against the costs of their true outcomes.
//!
//! The planner runs in the camera's process, with the world model and the search of the
//! deployed planner node and the history the camera would have sent (the start frame four
//! times, then each tick's frame), so it makes the node's plans (the closed-loop tests check
//! that the episodes are the same). Each iteration of each plan, every candidate is also
//! executed in the true world from the true pose, its final frame rendered and encoded, and
//! three costs are compared over the same candidates:
//!
//! - **model**: the world model's cost, by which the search ranks;
//! - **exact tokens**: the latent cost of the true final frame's tokens (what the model would
//!   give if it predicted every token right; the oracle-dynamics token row);
//! - **pose**: the true final pose's distance to the goal ([`crate::eval::oracle`]'s pose cost).
//!
//! Per iteration it records the Spearman correlations between them, how much farther from the
//! goal (in pose cost) the candidate each cost puts first ends than the best candidate there
//! was, and how many of the model's elites are among the exact tokens' elites. The summary
//! averages them over plans, by iteration and by whether the episode reached its goal: where
//! the model's ranking falls short of the exact tokens' on the same candidates, the world model
//! loses the episode; where both fall short of the pose, the tokens do.

use plan8_core::cem::Iteration;
use plan8_core::frame::HistoryWindow;
use plan8_core::memory::GoalMemory;
use plan8_core::profile::{HISTORY, HostScratch, WidePlanner};
use plan8_core::{Action, CemConfig, GoalCodes, TokenFrame};
use plan8_onnx::{Encoder, Ensemble};
use serde::Serialize;

use crate::camera::LocalPlanner;
use crate::error::{Result, SimError};
use crate::eval::oracle::{EndTokens, execute, pose_cost, token_costs};
use crate::render::Renderer;
use crate::world::{Pose, World};

/// One iteration of one plan, as audited.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct IterationAudit {
    /// Episode, counted from 0 in the order run.
    pub episode: u32,
    /// Iteration of the plan, from 0.
    pub iteration: u32,
    /// Spearman correlation of the model's costs and the exact tokens' costs.
    pub rho_model_tokens: f32,
    /// Spearman correlation of the model's costs and the pose costs.
    pub rho_model_pose: f32,
    /// Spearman correlation of the exact tokens' costs and the pose costs.
    pub rho_tokens_pose: f32,
    /// Pose cost of the model's cheapest candidate minus the lowest pose cost there was.
    pub regret_model: f32,
    /// Pose cost of the exact tokens' cheapest candidate minus the lowest pose cost there was.
    pub regret_tokens: f32,
    /// Share of the model's elites that are among the exact tokens' elites.
    pub elite_overlap: f32,
    /// Mean pose cost of the candidates minus the lowest: the regret of a random choice.
    pub regret_random: f32,
    /// Pose cost of the pose the plan starts from.
    pub start_cost: f32,
}

/// Means of [`IterationAudit`]'s numbers over a set of plans' iterations.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct AuditMeans {
    /// Iterations averaged.
    pub n: usize,
    /// Mean [`IterationAudit::rho_model_tokens`].
    pub rho_model_tokens: f64,
    /// Mean [`IterationAudit::rho_model_pose`].
    pub rho_model_pose: f64,
    /// Mean [`IterationAudit::rho_tokens_pose`].
    pub rho_tokens_pose: f64,
    /// Mean [`IterationAudit::regret_model`], pose-cost units (m).
    pub regret_model: f64,
    /// Mean [`IterationAudit::regret_tokens`].
    pub regret_tokens: f64,
    /// Mean [`IterationAudit::elite_overlap`].
    pub elite_overlap: f64,
    /// Mean [`IterationAudit::regret_random`].
    pub regret_random: f64,
}

impl AuditMeans {
    /// The means of `rows` (zeros when there are none; correlations that are not numbers, of
    /// iterations whose costs were all equal, are left out of their mean).
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a IterationAudit>) -> Self {
        let rows: Vec<&IterationAudit> = rows.into_iter().collect();
        let mean = |f: &dyn Fn(&IterationAudit) -> f32| {
            let v: Vec<f64> = rows
                .iter()
                .map(|r| f64::from(f(r)))
                .filter(|x| x.is_finite())
                .collect();
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        Self {
            n: rows.len(),
            rho_model_tokens: mean(&|r| r.rho_model_tokens),
            rho_model_pose: mean(&|r| r.rho_model_pose),
            rho_tokens_pose: mean(&|r| r.rho_tokens_pose),
            regret_model: mean(&|r| r.regret_model),
            regret_tokens: mean(&|r| r.regret_tokens),
            elite_overlap: mean(&|r| r.elite_overlap),
            regret_random: mean(&|r| r.regret_random),
        }
    }
}

/// The audit's summary in `plan8-sim eval --json` (`ranking`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RankingSummary {
    /// Every iteration of every plan.
    pub all: AuditMeans,
    /// By iteration index.
    pub by_iteration: Vec<AuditMeans>,
    /// The plans of episodes that reached their goal.
    pub reached: AuditMeans,
    /// The plans of episodes that did not.
    pub missed: AuditMeans,
    /// The plans that start within [`NEAR_COST`] of the goal (pose cost).
    pub near: AuditMeans,
    /// The plans that start farther.
    pub far: AuditMeans,
}

/// Pose cost below which a plan counts as starting near the goal in [`RankingSummary`].
pub const NEAR_COST: f32 = 1.0;

impl RankingSummary {
    /// The summary of `rows`; `reached[e]` says whether episode `e` reached its goal.
    pub fn of(rows: &[IterationAudit], reached: &[bool]) -> Self {
        let iterations = rows.iter().map(|r| r.iteration + 1).max().unwrap_or(0);
        let ok = |r: &&IterationAudit| reached.get(r.episode as usize).copied().unwrap_or(false);
        Self {
            all: AuditMeans::of(rows),
            by_iteration: (0..iterations)
                .map(|i| AuditMeans::of(rows.iter().filter(|r| r.iteration == i)))
                .collect(),
            reached: AuditMeans::of(rows.iter().filter(ok)),
            missed: AuditMeans::of(rows.iter().filter(|r| !ok(r))),
            near: AuditMeans::of(rows.iter().filter(|r| r.start_cost < NEAR_COST)),
            far: AuditMeans::of(rows.iter().filter(|r| r.start_cost >= NEAR_COST)),
        }
    }
}

/// Ranks of `v` from 0, ties given their mean rank, into `out`; `order` is scratch.
fn ranks(v: &[f32], order: &mut Vec<usize>, out: &mut Vec<f64>) {
    order.clear();
    order.extend(0..v.len());
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    out.clear();
    out.resize(v.len(), 0.0);
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && v[order[j]].total_cmp(&v[order[i]]).is_eq() {
            j += 1;
        }
        let r = (i + j - 1) as f64 / 2.0;
        for &k in &order[i..j] {
            out[k] = r;
        }
        i = j;
    }
}

/// Spearman's rank correlation of `a` and `b` (the Pearson correlation of their ranks, ties
/// at their mean rank); NaN when either has no spread.
pub fn spearman(a: &[f32], b: &[f32]) -> f32 {
    let (mut order, mut ra, mut rb) = (Vec::new(), Vec::new(), Vec::new());
    ranks(a, &mut order, &mut ra);
    ranks(b, &mut order, &mut rb);
    let n = ra.len().min(rb.len());
    if n < 2 {
        return f32::NAN;
    }
    let mean = |r: &[f64]| r[..n].iter().sum::<f64>() / n as f64;
    let (ma, mb) = (mean(&ra), mean(&rb));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra[..n].iter().zip(&rb[..n]) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        return f32::NAN;
    }
    (sab / (saa * sbb).sqrt()) as f32
}

/// The index of the lowest of `v` (the first of equals, as the planner's ranking breaks
/// ties); 0 when empty.
fn argmin(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if x.total_cmp(&v[best]).is_lt() {
            best = i;
        }
    }
    best
}

/// The `k` indices of the lowest of `v` (ties by index), into `out`.
fn lowest(v: &[f32], k: usize, out: &mut Vec<usize>) {
    out.clear();
    out.extend(0..v.len());
    out.sort_by(|&a, &b| v[a].total_cmp(&v[b]).then(a.cmp(&b)));
    out.truncate(k);
}

/// The audit of one iteration from its three cost vectors (candidate order) and `elites`.
fn audit_iteration(
    episode: u32,
    iteration: u32,
    start_cost: f32,
    model: &[f32],
    tokens: &[f32],
    pose: &[f32],
    elites: usize,
) -> IterationAudit {
    let best_pose = pose.iter().copied().fold(f32::INFINITY, f32::min);
    let mean_pose = pose.iter().sum::<f32>() / pose.len().max(1) as f32;
    let (mut em, mut et) = (Vec::new(), Vec::new());
    lowest(model, elites, &mut em);
    lowest(tokens, elites, &mut et);
    let shared = em.iter().filter(|i| et.contains(i)).count();
    IterationAudit {
        episode,
        iteration,
        rho_model_tokens: spearman(model, tokens),
        rho_model_pose: spearman(model, pose),
        rho_tokens_pose: spearman(tokens, pose),
        regret_model: pose[argmin(model)] - best_pose,
        regret_tokens: pose[argmin(tokens)] - best_pose,
        elite_overlap: shared as f32 / elites.max(1) as f32,
        regret_random: mean_pose - best_pose,
        start_cost,
    }
}

/// What the audit needs to score candidates' true outcomes.
struct Exact<const N: usize> {
    /// The renderer (the camera's frames too) and the candidates' encoder.
    end: EndTokens,
    goal: Pose,
    goal_codes: Option<GoalCodes<N>>,
    ends: Vec<Pose>,
    token_costs: Vec<f32>,
    pose_costs: Vec<f32>,
    model_costs: Vec<f32>,
}

impl<const N: usize> Exact<N> {
    /// Executes every candidate of `it` from `pose`, and fills the three cost vectors.
    fn score<const P: usize, const H: usize>(
        &mut self,
        world: &World,
        pose: Pose,
        it: &Iteration<'_, P, H>,
    ) -> Result<()> {
        let codes = self
            .goal_codes
            .as_ref()
            .ok_or_else(|| SimError::InvalidConfig("the ranking audit has no goal".into()))?;
        // `actions(j)` is `Some` for every `j < len()`: a `None` ends the batch short.
        execute(
            world,
            pose,
            (0..it.len()).map_while(|j| it.actions(j)),
            it.horizon(),
            &mut self.ends,
        )?;
        if self.ends.len() != it.len() {
            return Err(SimError::InvalidConfig("a candidate out of range".into()));
        }
        let tokens = self.end.encode::<N>(world, &self.ends)?;
        self.token_costs.resize(self.ends.len(), 0.0);
        token_costs(codes, tokens, &mut self.token_costs)?;
        self.pose_costs.clear();
        self.pose_costs
            .extend(self.ends.iter().map(|&end| pose_cost(end, self.goal)));
        self.model_costs.clear();
        self.model_costs.extend_from_slice(it.costs());
        Ok(())
    }
}

/// One iteration's candidates as `--audit-candidates` writes them (a JSON line each).
#[derive(Serialize)]
struct CandidateLine<'a> {
    episode: u32,
    iteration: u32,
    /// The plan's start pose and the goal pose, `[x m, y m, yaw rad]`.
    start: [f32; 3],
    goal: [f32; 3],
    /// Each candidate's whole displacement (its actions composed), `[dx m, dy m, dyaw rad]`
    /// in the robot's frame at the start.
    jump: Vec<[f32; 3]>,
    model: &'a [f32],
    tokens: &'a [f32],
    pose: &'a [f32],
}

/// The deployed planner's search on the world model, in the camera's process, auditing every
/// iteration's ranking (see the module docs).
pub struct RankingAudit<const N: usize> {
    cem: WidePlanner,
    model: Ensemble,
    scratch: Box<HostScratch<N>>,
    history: HistoryWindow<N, HISTORY>,
    /// The camera's encoder (history and goal frames, one at a time as the camera sends them).
    camera_encoder: Encoder,
    frame: Vec<u8>,
    goal_tokens: TokenFrame<N>,
    exact: Exact<N>,
    episode: Option<u32>,
    rows: Vec<IterationAudit>,
    /// Where to write every iteration's candidates, and the lines so far.
    dump: Option<(std::path::PathBuf, Vec<u8>)>,
    /// The goal remembered from its first view, as the node remembers it.
    memory: GoalMemory,
    /// Whether the goal's first plan remembers the goal when no scan did
    /// ([`RankingAudit::remember_goal`]).
    remember_goal: bool,
}

impl<const N: usize> RankingAudit<N> {
    /// An audit of `cem` planning on `model`, whose rollout must already be resolved
    /// (`cem.rollout`); `camera_encoder` makes the history and goal tokens, `scorer_encoder`
    /// the candidates' exact tokens (the same file: two instances, so that batch sizes never
    /// change the camera's), both of frames rendered by `renderer`.
    pub fn new(
        cem: CemConfig,
        model: Ensemble,
        renderer: Renderer,
        camera_encoder: Encoder,
        scorer_encoder: Encoder,
    ) -> Result<Self> {
        let info = camera_encoder.info().clone();
        if info.tokens != N || model.info().tokens != N {
            return Err(SimError::Model(format!(
                "the encoder makes {} tokens per frame and the world model {}; the audit was \
                 built for {N}",
                info.tokens,
                model.info().tokens
            )));
        }
        Ok(Self {
            cem: WidePlanner::new(cem, info.fsq)?,
            model,
            scratch: HostScratch::<N>::boxed(),
            history: HistoryWindow::new(),
            camera_encoder,
            frame: vec![0; renderer.config().frame_bytes()],
            goal_tokens: TokenFrame::new([0; N]),
            exact: Exact {
                end: EndTokens::new(renderer, scorer_encoder),
                goal: Pose::new(0.0, 0.0, 0.0),
                goal_codes: None,
                ends: Vec::new(),
                token_costs: Vec::new(),
                pose_costs: Vec::new(),
                model_costs: Vec::new(),
            },
            episode: None,
            rows: Vec::new(),
            dump: None,
            memory: GoalMemory::new(),
            remember_goal: false,
        })
    }

    /// Remember the goal at its first plan when no scan did, as the node does with
    /// [`plan8_core::scan::ScanConfig::remember_goal`] (off until called with `true`).
    pub fn remember_goal(&mut self, on: bool) {
        self.remember_goal = on;
    }

    /// Writes every iteration's candidates (their displacements and three costs, one JSON
    /// line per iteration) to `path` when the evaluation finishes.
    pub fn write_candidates(&mut self, path: &std::path::Path) {
        self.dump = Some((path.to_path_buf(), Vec::new()));
    }

    /// The tokens the camera would send for `pose`.
    fn camera_tokens(&mut self, world: &World, pose: Pose) -> Result<[u16; N]> {
        self.exact
            .end
            .renderer
            .render_into(world, pose, &mut self.frame)?;
        let mut t = [0u16; N];
        self.camera_encoder
            .encode(&self.frame, 1, &mut t)
            .map_err(SimError::from)?;
        Ok(t)
    }

    /// Every iteration audited so far, in order.
    pub fn rows(&self) -> &[IterationAudit] {
        &self.rows
    }
}

impl<const N: usize> LocalPlanner for RankingAudit<N> {
    fn set_goal(&mut self, world: &World, goal: Pose) -> Result<()> {
        self.cem.reset();
        self.history.clear();
        self.memory.reset();
        self.episode = Some(self.episode.map_or(0, |e| e + 1));
        let tokens = self.camera_tokens(world, goal)?;
        self.goal_tokens = TokenFrame::new(tokens);
        self.exact.goal = goal;
        let fsq = self.camera_encoder.info().fsq;
        self.exact.goal_codes =
            Some(GoalCodes::new(&fsq, self.cem.config().cost, &tokens).map_err(SimError::from)?);
        Ok(())
    }

    fn restart_history(&mut self, _world: &World, _pose: Pose) -> Result<()> {
        // The next plan fills the history with its frame, as the node's restart does; the
        // node forgets its warm start there too.
        self.history.clear();
        self.cem.reset();
        Ok(())
    }

    fn scan_turned(&mut self, now: &[u16], goal: &[u16], first: bool, turn: Action) {
        let model = &self.model;
        let reading = || plan8_core::WorldModel::locate_goal(model, now, goal);
        self.memory.scan_turned(first, reading, turn);
    }

    fn plan(&mut self, world: &World, pose: Pose, seed: u64) -> Result<Vec<Action>> {
        let now = self.camera_tokens(world, pose)?;
        if self.history.is_empty() {
            // The camera's three observations while the robot stands still at the start.
            for _ in 0..HISTORY - 1 {
                self.history.push(now);
            }
        }
        self.history.push(now);
        let episode = self.episode.unwrap_or(0);
        let elites = self.cem.config().elites;
        let (exact, rows, dump) = (&mut self.exact, &mut self.rows, &mut self.dump);
        let mut failed: Option<SimError> = None;
        // The node's plans head for the goal it remembered, at a scan's start or here.
        let remember = self.remember_goal && self.cem.config().goal_prior.is_some();
        let (model, goal) = (&self.model, &self.goal_tokens.tokens);
        let located = self.memory.plan_goal(remember, || {
            plan8_core::WorldModel::locate_goal(model, &now, goal)
        });
        let plan = self
            .cem
            .plan_observed_towards(
                &mut self.model,
                &self.history,
                &self.goal_tokens,
                &mut *self.scratch,
                seed,
                located,
                |it| {
                    if failed.is_some() {
                        return;
                    }
                    let scored = exact.score(world, pose, it).and_then(|()| match dump {
                        Some((_, out)) => write_line(out, episode, pose, exact, it),
                        None => Ok(()),
                    });
                    match scored {
                        Ok(()) => rows.push(audit_iteration(
                            episode,
                            it.index() as u32,
                            pose_cost(pose, exact.goal),
                            &exact.model_costs,
                            &exact.token_costs,
                            &exact.pose_costs,
                            elites,
                        )),
                        Err(e) => failed = Some(e),
                    }
                },
            )
            .map_err(|e| SimError::Model(format!("the audited plan failed: {e}")))?;
        if let Some(e) = failed {
            return Err(e);
        }
        if let Some(first) = plan.actions().first() {
            self.memory.moved(*first);
        }
        Ok(plan.actions().to_vec())
    }

    fn ranking(&self) -> Option<&[IterationAudit]> {
        Some(&self.rows)
    }

    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        plan8_core::WorldModel::locate_goal(&self.model, now, goal)
    }

    fn finish(&mut self) -> Result<()> {
        match &self.dump {
            Some((path, lines)) => std::fs::write(path, lines).map_err(|e| {
                SimError::InvalidConfig(format!("cannot write {}: {e}", path.display()))
            }),
            None => Ok(()),
        }
    }
}

/// Appends iteration `it`'s JSON line (see [`CandidateLine`]) to `out`.
fn write_line<const N: usize, const P: usize, const H: usize>(
    out: &mut Vec<u8>,
    episode: u32,
    pose: Pose,
    exact: &Exact<N>,
    it: &Iteration<'_, P, H>,
) -> Result<()> {
    let xyz = |p: Pose| [p.x_m, p.y_m, p.yaw_rad];
    let jump = (0..it.len())
        .filter_map(|j| it.actions(j))
        .map(|acts| {
            let a = acts[..it.horizon()]
                .iter()
                .fold(Action::STOP, |acc, &a| acc.then(a));
            [a.dx_m, a.dy_m, a.dyaw_rad]
        })
        .collect();
    let line = CandidateLine {
        episode,
        iteration: it.index() as u32,
        start: xyz(pose),
        goal: xyz(exact.goal),
        jump,
        model: &exact.model_costs,
        tokens: &exact.token_costs,
        pose: &exact.pose_costs,
    };
    serde_json::to_writer(&mut *out, &line)
        .map_err(|e| SimError::InvalidConfig(format!("the audit's candidates: {e}")))?;
    out.push(b'\n');
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn spearman_is_one_for_the_same_order_minus_one_reversed_and_handles_ties() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 35.0]) - 1.0).abs() < 1e-6);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-6);
        // Ties share their mean rank: ranks (0.5, 0.5, 2) against (0, 1, 2).
        let r = spearman(&[1.0, 1.0, 2.0], &[1.0, 2.0, 3.0]);
        assert!((r - 0.866_025_4).abs() < 1e-5, "{r}");
        assert!(spearman(&[1.0, 1.0], &[1.0, 2.0]).is_nan());
    }

    #[test]
    fn an_iteration_audit_measures_regret_in_pose_cost_and_elite_overlap() {
        let model = [0.1, 0.2, 0.3, 0.4];
        let tokens = [0.4, 0.1, 0.2, 0.3];
        let pose = [2.0, 0.5, 1.0, 1.5];
        let a = audit_iteration(3, 1, 4.0, &model, &tokens, &pose, 2);
        assert_eq!((a.episode, a.iteration), (3, 1));
        // The model puts candidate 0 first, 1.5 m of pose cost worse than candidate 1.
        assert!((a.regret_model - 1.5).abs() < 1e-6);
        assert_eq!(a.regret_tokens, 0.0);
        // Model elites {0, 1}, token elites {1, 2}: one shared.
        assert!((a.elite_overlap - 0.5).abs() < 1e-6);
        assert!((a.rho_tokens_pose - 1.0).abs() < 1e-6);
        // A random candidate ends 0.75 worse than the best on average.
        assert!((a.regret_random - 0.75).abs() < 1e-6);
        assert_eq!(a.start_cost, 4.0);
    }

    #[test]
    fn the_summary_splits_plans_by_outcome_and_iteration() {
        let row = |episode, iteration, regret| IterationAudit {
            episode,
            iteration,
            rho_model_tokens: 0.5,
            rho_model_pose: f32::NAN,
            rho_tokens_pose: 0.2,
            regret_model: regret,
            regret_tokens: 0.0,
            elite_overlap: 1.0,
            regret_random: 2.0,
            start_cost: regret,
        };
        let rows = [row(0, 0, 1.0), row(0, 1, 3.0), row(1, 0, 5.0)];
        let s = RankingSummary::of(&rows, &[true, false]);
        assert_eq!((s.all.n, s.reached.n, s.missed.n), (3, 2, 1));
        assert_eq!((s.near.n, s.far.n), (0, 3));
        assert!((s.reached.regret_model - 2.0).abs() < 1e-9);
        assert!((s.missed.regret_model - 5.0).abs() < 1e-9);
        assert_eq!(s.by_iteration.len(), 2);
        assert!((s.by_iteration[0].regret_model - 3.0).abs() < 1e-9);
        // NaN correlations are left out of their mean.
        assert_eq!(s.all.rho_model_pose, 0.0);
    }
}
