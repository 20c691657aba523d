//! Evaluation: how well camera, tokens, world model and planner reach goals in the simulated
//! world, and how long a plan takes.
//!
//! - [`closed_loop`]: camera and planner joined by a (faulty) link, MPC episodes to goals `K`
//!   steps away, in [`lockstep`] or real time, or on [`oracle`] dynamics for the decomposition
//!   of a miss into search, cost and world model, on the tasks of [`crate::episode`]; with
//!   [`ranking`], an audit of how the world model's costs rank each plan's candidates; with
//!   [`oracle_locator`], the search centred on where the goal truly lies, or where a locator
//!   on the camera's pixels ([`pixel_locator`]) puts it.
//! - [`nwm`] and [`split`]: the paper's open-loop NWM protocol (history 4, horizon 8) on
//!   exploration trajectories of unseen worlds.
//! - [`stats`]: ATE, RPE and closed-loop success.
//! - [`compare`]: two sets of closed-loop reports episode by episode (`plan8-sim compare`).
//! - [`bench`](mod@bench): per-plan latency on the shipped models, split by stage.
//! - [`report`]: how each of them prints (text and JSON).

pub mod bench;
pub mod candidates;
pub mod closed_loop;
pub mod compare;
pub mod learned_cost;
pub mod lockstep;
pub mod nwm;
pub mod oracle;
pub mod oracle_locator;
pub mod pixel_locator;
pub mod ranking;
pub mod report;
pub mod split;
pub mod stats;
pub mod trace;

pub use closed_loop::{
    EpisodeRecord, EvalConfig, EvalSummary, Percentiles, parse_seed_range, run_eval,
};
