//! How the evaluations print: the text reports of `plan8-sim eval`, `bench-plan` and
//! `nwm-eval` (each report's `Display`), the decomposition table, and the one-line JSON.

use std::fmt;

use serde::Serialize;

use super::bench::BenchReport;
use super::closed_loop::EvalSummary;
use super::nwm::NwmEvalReport;
use super::oracle::{CostKind, Dynamics};
use super::ranking::{AuditMeans, NEAR_COST, RankingSummary};
use crate::error::{Result, SimError};

/// The decomposition's runs, in the table's order: the deployed planner, then oracle
/// dynamics scored by tokens, pixels and the pose.
pub const DECOMPOSITION: [(Dynamics, CostKind); 4] = [
    (Dynamics::Model, CostKind::Tokens),
    (Dynamics::Oracle, CostKind::Tokens),
    (Dynamics::Oracle, CostKind::Pixels),
    (Dynamics::Oracle, CostKind::Pose),
];

/// The settings of `c` that say how frames are predicted and scored and how MaskGIT samples
/// them, as every report names them: `candidates mean (1, 0, 0) std (1.5, 1, 1.5), rollout
/// jump, scored frames final; MaskGIT temperature 1, Gumbel 1, history mask 0.2`. `rollout`
/// names the rollout where it differs from `c`'s (e.g. `auto` before the world model has
/// chosen); `None`: `c`'s.
pub fn sampling_settings(c: &plan8_core::CemConfig, rollout: Option<&str>) -> String {
    let (m, s) = (c.init_mean, c.init_std);
    let prior = match c.goal_prior {
        Some(p) if c.goal_prior_max_distance_m.is_finite() => format!(
            ", goal prior std ({}, {}, {}) within {} m",
            p.dx_m, p.dy_m, p.dyaw_rad, c.goal_prior_max_distance_m
        ),
        Some(p) => format!(", goal prior std ({}, {}, {})", p.dx_m, p.dy_m, p.dyaw_rad),
        None => String::new(),
    };
    format!(
        "candidates mean ({}, {}, {}) std ({}, {}, {}){prior}, rollout {}, scored frames {}; \
         MaskGIT temperature {}, Gumbel {}, history mask {}",
        m.dx_m,
        m.dy_m,
        m.dyaw_rad,
        s.dx_m,
        s.dy_m,
        s.dyaw_rad,
        rollout.unwrap_or(c.rollout.name()),
        c.scored_frames.name(),
        c.maskgit.temperature,
        c.maskgit.gumbel_scale,
        c.maskgit.history_mask_ratio
    )
}

/// `value` as one line of JSON.
pub fn json_line<T: Serialize>(value: &T) -> Result<String> {
    serde_json::to_string(value).map_err(|source| SimError::Json {
        path: "(report)".into(),
        source,
    })
}

/// The decomposition as a Markdown table, one row per summary.
pub fn decomposition_table(summaries: &[EvalSummary]) -> String {
    let mut t = String::from(
        "| dynamics | cost | success | final error | plan median |\n|---|---|---|---|---|\n",
    );
    for s in summaries {
        t.push_str(&format!(
            "| {} | {} | {} / {} ({:.0} %) | {:.2} m, {:.2} rad | {:.0} ms |\n",
            s.dynamics,
            s.cost,
            s.successes,
            s.episodes,
            s.success_rate * 100.0,
            s.mean_final_position_error_m,
            s.mean_final_yaw_error_rad,
            s.plan_latency_ms.median
        ));
    }
    t
}

impl fmt::Display for EvalSummary {
    /// The success line, and for the deployed planner the link's line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (low, high) = crate::eval::compare::wilson_interval(
            self.successes,
            self.episodes,
            crate::eval::compare::Z95,
        );
        write!(
            f,
            "{} dynamics, {} cost{}: success {}/{} ({:.0} %, 95 % interval {:.0}–{:.0} %), final error {:.2} m / {:.2} rad, plan latency median {:.1} ms p95 {:.1} ms, reply median {:.1} ms",
            self.dynamics,
            self.cost,
            if self.locator == "model" {
                String::new()
            } else {
                format!(", {} locator", self.locator)
            },
            self.successes,
            self.episodes,
            self.success_rate * 100.0,
            low * 100.0,
            high * 100.0,
            self.mean_final_position_error_m,
            self.mean_final_yaw_error_rad,
            self.plan_latency_ms.median,
            self.plan_latency_ms.p95,
            self.reply_latency_ms.median
        )?;
        let buckets: Vec<String> = self
            .by_start_heading
            .iter()
            .map(|b| {
                format!(
                    "{:.2}–{:.2} rad {}/{}",
                    b.from_rad, b.to_rad, b.successes, b.episodes
                )
            })
            .collect();
        write!(
            f,
            "\nreached by the goal's heading difference from the start: {}",
            buckets.join(", ")
        )?;
        if let Some(r) = &self.ranking {
            write!(f, "\n{r}")?;
        } else if self.dynamics == Dynamics::Model.name() {
            write!(
                f,
                "\nlink: {} frames sent, {} rejected, {} corrupt accepted, {:.1} bytes per observation (max {})",
                self.frames_sent,
                self.frames_rejected,
                self.corrupt_frames_accepted,
                self.bytes_per_observation,
                self.max_observation_frame_bytes
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for RankingSummary {
    /// The audit as a table: one row per set of plans' iterations.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "ranking audit (Spearman of the costs over one iteration's candidates; regret: pose \
             cost of the candidate put first minus the best there was, m; elites shared):"
        )?;
        writeln!(
            f,
            "  {:<22} {:>6} {:>13} {:>12} {:>13} {:>13} {:>14} {:>14} {:>13}",
            "iterations",
            "n",
            "model~tokens",
            "model~pose",
            "tokens~pose",
            "regret model",
            "regret tokens",
            "regret random",
            "elites shared"
        )?;
        let mut rows: Vec<(String, &AuditMeans)> = vec![
            ("all".into(), &self.all),
            ("episodes reached".into(), &self.reached),
            ("episodes missed".into(), &self.missed),
            (format!("start < {NEAR_COST} from goal"), &self.near),
            ("start farther".into(), &self.far),
        ];
        for (i, m) in self.by_iteration.iter().enumerate() {
            rows.push((format!("iteration {}", i + 1), m));
        }
        for (name, m) in rows {
            writeln!(
                f,
                "  {:<22} {:>6} {:>13.3} {:>12.3} {:>13.3} {:>13.3} {:>14.3} {:>14.3} {:>13.2}",
                name,
                m.n,
                m.rho_model_tokens,
                m.rho_model_pose,
                m.rho_tokens_pose,
                m.regret_model,
                m.regret_tokens,
                m.regret_random,
                m.elite_overlap
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for BenchReport {
    /// Where a plan's time goes, medians.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(f, "machine: {}", r.machine)?;
        writeln!(
            f,
            "plan latency ({}): median {:.1} ms, p95 {:.1} ms over {} plans ({} world-model calls of {} rows each)",
            r.search,
            r.plan_latency_ms.median,
            r.plan_latency_ms.p95,
            r.plans,
            r.model_calls_per_plan,
            r.rows_per_call
        )?;
        writeln!(
            f,
            "  world model on {} {:.1} ms ({:.1} set_context + {:.1} predict; {:.2} ms per call)",
            r.runtime,
            r.rollout_model_ms.median,
            r.model_context_ms.median,
            r.model_predict_ms.median,
            r.model_call_ms.median
        )?;
        writeln!(
            f,
            "  the rest {:.1} ms: MaskGIT sampling {:.1}, latent cost {:.2}, CEM sampling + refit {:.2} (medians)",
            r.sampling_and_cem_ms.median,
            r.maskgit_sampling_ms.median,
            r.cost_per_plan_ms.median,
            r.cem_sampling_and_refit_ms.median
        )?;
        if r.encode_ms.n == 0 {
            // Planned from given tokens: no encoder ran, and the peak was not probed.
            writeln!(
                f,
                "  planned from given tokens (no encoder, no peak probe); latent cost of 240 frames {:.3} ms",
                r.cost_batch_ms.median
            )?;
            return write!(
                f,
                "  {:.2} GFLOP per plan -> {:.1} GFLOP/s in the world model on {} thread(s)",
                r.gflop_per_plan, r.achieved_gflop_per_s, r.lanes
            );
        }
        writeln!(
            f,
            "  encoder {:.2} ms per frame; latent cost of 240 frames {:.3} ms",
            r.encode_ms.median, r.cost_batch_ms.median
        )?;
        write!(
            f,
            "  {:.2} GFLOP per plan -> {:.1} GFLOP/s in the world model, {:.0} % of the {:.1} GFLOP/s matmul peak on {} thread(s)",
            r.gflop_per_plan,
            r.achieved_gflop_per_s,
            100.0 * r.fraction_of_peak,
            r.matmul_peak_gflop_per_s,
            r.lanes
        )
    }
}

impl fmt::Display for NwmEvalReport {
    /// The protocol's table (ATE, RPE, latency per planner) and its comparisons.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(
            f,
            "machine: {}\nworlds {}: {} trajectories, {} samples, history {}, horizon {} steps, {} candidates",
            r.machine,
            r.world_seeds,
            r.trajectories,
            r.samples,
            r.history_frames,
            r.horizon_steps,
            r.parametrisation
        )?;
        write!(
            f,
            "{:<16} {:>6} {:>9} {:>4} {:>8} {:>8} {:>12}",
            "planner", "tokens", "precision", "cost", "ATE m", "RPE m", "latency ms"
        )?;
        for row in &r.rows {
            let dash = || "-".to_string();
            write!(
                f,
                "\n{:<16} {:>6} {:>9} {:>4} {:>8.3} {:>8.3} {:>12}",
                row.planner,
                row.tokens.map_or_else(dash, |t| t.to_string()),
                row.precision.clone().unwrap_or_else(dash),
                row.cost.clone().unwrap_or_else(dash),
                row.ate_m,
                row.rpe_m,
                row.plan_latency_ms
                    .map_or_else(dash, |p| format!("{:.0} (p95 {:.0})", p.median, p.p95))
            )?;
        }
        for c in &r.comparisons {
            write!(
                f,
                "\n  {}: {:.3} (target {}): {}",
                c.what,
                c.ratio,
                c.target,
                if c.met { "met" } else { "MISSED" }
            )?;
        }
        Ok(())
    }
}
