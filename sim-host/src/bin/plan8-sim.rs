//! `plan8-sim`: the command line of plan8's simulated world. A thin shell over
//! `plan8_sim_host`; every subcommand's logic lives in the library.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use plan8_firmware_host::args::{GoalPrior, parse_action, parse_goal_prior, parse_spread};
use plan8_sim_host::dataset::{self, DatasetConfig};
use plan8_sim_host::eval::oracle_locator::OracleReadings;
use plan8_sim_host::robot::ROBOT_RADIUS_M;
use plan8_sim_host::view::{self, MapLayers, StripFrame};
use plan8_sim_host::world::{Pattern, Shape};
use plan8_sim_host::{CameraConfig, Frame, Pose, Renderer, Result, SimError, World};

/// plan8's deterministic simulated world: inspect worlds, render camera views, write
/// datasets and draw maps.
///
/// Worlds are 20 m x 20 m arenas generated from a u64 seed: x east, y north (metres), yaw
/// counter-clockwise from east (radians). Seeds below 1,000,000 are for training and
/// development; seeds from 1,000,000 up are reserved for the final held-out evaluation.
#[derive(Parser, Debug)]
#[command(name = "plan8-sim", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print a summary of a world: walls, landmarks (kind, position, size, colour, pattern) and
    /// the default spawn pose.
    #[command(after_help = "Example: plan8-sim world --seed 42")]
    World(WorldArgs),
    /// Render the camera view from a pose to a PNG.
    #[command(
        after_help = "Examples:\n  plan8-sim render --seed 42 --out view.png\n  plan8-sim render --seed 42 --x-m 10 --y-m 10 --yaw-rad 1.57 --width 128 --height 128 --scale 3 --out north.png"
    )]
    Render(RenderArgs),
    /// Write an exploration dataset (frames, poses, actions as .npy plus manifest.json) for a
    /// range of world seeds, using several threads.
    #[command(
        after_help = "Example (100,000 frames, about 1.2 GB):\n  plan8-sim dataset --seeds 0..250 --trajectories-per-world 4 --frames-per-trajectory 100 --out data/train\n\nThe format is described in manifest.json and in the plan8_sim_host::dataset docs; load the arrays with numpy.load."
    )]
    Dataset(DatasetArgs),
    /// Draw a top-down map of a world with a trajectory (recorded on the fly or read from a
    /// dataset), optional planned/executed trajectories and a strip of camera frames, to PNG.
    #[command(
        after_help = "Examples:\n  plan8-sim view --seed 42 --steps 400 --out map.png\n  plan8-sim view --dataset data/dev --trajectory w0000042_t000 --planned plan.json --executed run.json --goal-step 68 --out eval.png\n\nGround truth: solid black; planned: dashed orange; executed: blue with a dot per pose; start: green disk; goal: red ring."
    )]
    View(ViewArgs),
    /// Closed-loop evaluation: camera and planner in one process joined by pipes (link faults
    /// injected at the camera), MPC episodes with goals K steps away, summary and JSON.
    #[command(
        after_help = "Examples:\n  plan8-sim eval --world-seeds 900000-900009 --episodes-per-world 3 --goal-steps 8 --json\n  plan8-sim eval --world-seeds 0-9 --link-faults drop=0.01,flip=0.001 --json\n\nWith --json the last line of stdout is one JSON object. Seeds from 1000000 up are the final held-out evaluation's; use them only for that."
    )]
    Eval(EvalArgs),
    /// Paired comparison of closed-loop evaluations: the episodes that two sets of `eval
    /// --json` reports both hold (matched by world seed and index in the world), each side's
    /// successes with a 95 % Wilson interval, and an exact two-sided sign test on the episodes
    /// only one side reaches.
    #[command(
        after_help = "Example:\n  plan8-sim eval --world-seeds 900000-900024 --json > a1.txt\n  plan8-sim eval --world-seeds 900025-900049 --json > a2.txt\n  plan8-sim eval --world-seeds 900000-900049 --rollouts 6 --json > b.txt\n  plan8-sim compare a1.txt a2.txt --against b.txt\n\nEach report is its file's last non-empty line (eval --json prints its summary before it). With paired seeds (eval's default) a world's episodes plan with the same seeds in every run that holds them, so the sides may split their worlds into other runs. With one seed salt a side, episodes match on world and index (two salts of one planner: its luck); when a side holds several salts (eval --seed-salt), every episode matches on its salt too and the seedings pool."
    )]
    Compare(CompareArgs),
    /// The demo: starts the planner (plan8-planner) as a second process joined to this camera
    /// process by a pty pair at 115200 baud, runs closed-loop episodes in one world with the
    /// shipped models, prints progress and a summary, and draws plan8-demo.png.
    #[command(
        after_help = "Examples:\n  plan8-sim demo\n  plan8-sim demo --world-seed 7 --episodes 5 --goal-steps 8 --out /tmp/demo.png\n\nThe picture shows the map with each episode's executed path and goal, and the last episode's goal image and last camera image."
    )]
    Demo(DemoArgs),
    /// Times whole plans (NWM configuration: 80 candidates x 3 rollouts x 8 steps) on the
    /// shipped models from camera frames of one world: median and p95, split into the world
    /// model and the rest, encoder time per frame, GFLOP per plan and the fraction of the
    /// machine's matmul peak (measured by a tract probe after the plans).
    #[command(
        after_help = "Examples:\n  plan8-sim bench-plan\n  plan8-sim bench-plan --plans 50 --lanes 1 --json\n  plan8-sim bench-plan --tokens 8 --precision int8\n  plan8-sim bench-plan --search closed-loop --iterations 3 --rollouts 1"
    )]
    BenchPlan(BenchArgs),
    /// The open-loop NWM protocol: from exploration trajectories of worlds the models never
    /// saw, plan 8 steps from 4 history frames to the goal frame 8 steps ahead and score the
    /// planned poses against the true ones (ATE, RPE), for each model pair and latent cost,
    /// beside an oracle-dynamics planner (simulator in place of the world model), a pose
    /// oracle, zero action and random actions on the same samples.
    #[command(
        after_help = "Examples:\n  plan8-sim nwm-eval --json\n  plan8-sim nwm-eval --tokens 8 --precision f32 --costs l1 --world-seeds 900100-900104\n\nWith --json the last line of stdout is one JSON object: rows (planner, tokens, precision, cost, samples, ate_m, rpe_m, plan_latency_ms) and comparisons against the evaluation targets."
    )]
    NwmEval(NwmEvalArgs),
}

/// Which shipped models to load.
#[derive(Args, Debug)]
struct ModelArgs {
    /// Tokens per frame (selects the shipped models).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(8..=16))]
    tokens: u16,
    /// Model precision (selects the shipped models).
    #[arg(long, default_value = "f32", value_parser = ["f32", "int8"])]
    precision: String,
    /// Folder of the models (`encoder_{N}tok[_int8].onnx`, `world_model_{N}tok[_int8].onnx`);
    /// default: $PLAN8_MODELS, else onnx/models under the working directory, else the
    /// checkout plan8-sim was built from.
    #[arg(long)]
    models: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// World the frames come from (below 1000000).
    #[arg(long, default_value_t = 900_000)]
    world_seed: u64,
    /// Plans to time.
    #[arg(long, default_value_t = 20)]
    plans: usize,
    /// Untimed plans first.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Goal distance in steps of 0.25 s.
    #[arg(long, default_value_t = 8)]
    goal_steps: u32,
    /// World-model lanes: tract states splitting each batch, one thread each.
    #[arg(long, default_value_t = plan8_onnx::default_lanes())]
    lanes: usize,
    #[command(flatten)]
    model: ModelArgs,
    /// What tract computes the f32 models in: f32, f16 (native on aarch64 CPUs with FEAT_FP16,
    /// emulated and slow elsewhere) or auto (f16 where native, else f32).
    #[arg(long, default_value = "f32")]
    arithmetic: plan8_onnx::Arithmetic,
    /// What computes the world model: auto (the native forward pass for an f32 export in f32,
    /// tract otherwise), tract, or native (an error if it cannot read the file).
    #[arg(long, default_value = "auto")]
    runtime: plan8_onnx::Runtime,
    /// Print the report as JSON on the last line.
    #[arg(long)]
    json: bool,
    /// Add every plan's history and goal tokens to the JSON (`inputs`), so that a peer
    /// planner can plan from the same tokens (scripts/peers.sh).
    #[arg(long, requires = "json")]
    with_inputs: bool,
    /// Plan from the history and goal tokens of FILE (the `inputs` array of an earlier
    /// `--json --with-inputs` report, alone) instead of frames of --world-seed; the plans it
    /// marks timed are timed, overriding --plans and --warmup. The process then loads only the
    /// world model: no encoder, world, renderer or peak probe, so its peak memory is the
    /// planner's (scripts/peers.sh).
    #[arg(long, value_name = "FILE")]
    inputs: Option<PathBuf>,
    /// The search to time: nwm (the paper's open-loop protocol, 80 x 3 rollouts x 8 steps,
    /// straight-line candidates) or closed-loop (the planner node's default: the same budget,
    /// arc candidates); the options below change it.
    #[arg(long, default_value = "nwm")]
    search: BenchSearch,
    /// The goal locator for a search with a goal prior (default: goal_locator_<N>tok.onnx in
    /// the models' folder).
    #[arg(long, value_name = "FILE")]
    goal_locator: Option<PathBuf>,
    #[command(flatten)]
    overrides: SearchArgs,
}

/// Where `eval`'s planner reads the goal's position from (`--locator`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LocatorSource {
    /// The goal locator on the view's and the goal's tokens (as deployed).
    Model,
    /// The true goal, from the camera's poses, for every reading.
    Oracle,
    /// The true goal for the readings of the goal's first view (the goal memory's), the goal
    /// locator for the later ones.
    OracleFirst,
    /// The goal locator for the goal's first view, the true goal for the later views.
    OracleLater,
}

/// The searches `bench-plan` starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BenchSearch {
    /// `CemConfig::nwm`.
    Nwm,
    /// `CemConfig::closed_loop`.
    ClosedLoop,
}

#[derive(Args, Debug)]
struct DemoArgs {
    /// World seed (below 1000000).
    #[arg(long, default_value_t = 42)]
    world_seed: u64,
    /// Episodes to run.
    #[arg(long, default_value_t = 3)]
    episodes: u32,
    /// Goal distance in steps of 0.25 s.
    #[arg(long, default_value_t = 8)]
    goal_steps: u32,
    /// Folder of the models; default: $PLAN8_MODELS, else onnx/models under the working
    /// directory, else the checkout plan8-sim was built from.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Model precision.
    #[arg(long, default_value = "f32", value_parser = ["f32", "int8"])]
    precision: String,
    /// Link faults injected at the camera (none by default).
    #[arg(long, default_value = "none")]
    link_faults: String,
    /// The planner binary (default: plan8-planner next to this binary).
    #[arg(long)]
    planner: Option<PathBuf>,
    /// Where to write the picture.
    #[arg(long, default_value = "plan8-demo.png")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct CompareArgs {
    /// Side A: files of `plan8-sim eval --json` output (the report is each file's last
    /// non-empty line).
    #[arg(required = true, value_name = "A_REPORT")]
    reports: Vec<PathBuf>,
    /// Side B: the files to compare side A with.
    #[arg(long, required = true, num_args = 1.., value_name = "B_REPORT")]
    against: Vec<PathBuf>,
    /// Print the comparison as JSON on the last line too.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// What computes the world model: auto (the native forward pass for an f32 export in f32,
    /// tract otherwise), tract, or native (an error if it cannot read the file).
    #[arg(long, default_value = "auto")]
    runtime: plan8_onnx::Runtime,
    /// World seeds, an inclusive range A-B.
    #[arg(long, default_value = "900000-900009")]
    world_seeds: String,
    /// Episodes in each world.
    #[arg(long, default_value_t = 3)]
    episodes_per_world: u32,
    /// Goal distance in steps of 0.25 s (an episode may take 3x as many).
    #[arg(long, default_value_t = 8)]
    goal_steps: u32,
    #[command(flatten)]
    model: ModelArgs,
    /// Link faults, e.g. drop=0.01,flip=0.001,dup=0.01,truncate=0.01,garbage=0.01 (none by default).
    #[arg(long, default_value = "none")]
    link_faults: String,
    /// Link speed in baud.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// Pace the link at its baud rate in real time (slower; off: bytes move at once).
    #[arg(long)]
    pace: bool,
    #[command(flatten)]
    search: SearchArgs,
    /// What predicts each candidate's outcome: model (the world model, over the link: the
    /// deployed planner) or oracle (each candidate executed in the true world).
    #[arg(long, default_value = "model")]
    dynamics: plan8_sim_host::eval::oracle::Dynamics,
    /// How each candidate's final state is scored against the goal: tokens (latent cost of
    /// the encoded final frame), pixels (mean absolute RGB difference; oracle only), pose
    /// (distance to the goal pose; oracle only) or learned (a learned embedding's L1 between
    /// the final frame's tokens and the goal's, from --cost-model; oracle only).
    #[arg(long, default_value = "tokens")]
    cost: plan8_sim_host::eval::oracle::CostKind,
    /// The learned cost's file (`--cost learned`), written by `python -m
    /// plan8_models.learned_cost` (session 17's: docs/experiments/learned-cost/cost_8tok.json);
    /// default: cost_{N}tok.json beside the models.
    #[arg(long, value_name = "FILE")]
    cost_model: Option<PathBuf>,
    /// With --dynamics oracle --cost tokens: record every plan's comparisons (the goal's tokens,
    /// the candidates' final-frame tokens and their pose distances to the goal) as .npy files
    /// in DIR, for `python -m plan8_models.learned_cost --candidates DIR`.
    #[arg(long, value_name = "DIR", conflicts_with = "decompose")]
    record_candidates: Option<PathBuf>,
    /// More world-model files (comma-separated) planned with as one ensemble beside the
    /// models' own: a candidate's rollout r is predicted by member r mod M, so its averaged
    /// cost is the members' mean (M must divide --rollouts and the planner's batch of 240
    /// rows). Model dynamics only (with --decompose, its model row). Session 21's
    /// measurement: no gain (docs/results.md).
    #[arg(long, value_name = "FILES", value_delimiter = ',')]
    ensemble: Vec<PathBuf>,
    /// The goal locator for --goal-prior (default: goal_locator_<N>tok.onnx in the models'
    /// folder).
    #[arg(long, value_name = "FILE")]
    goal_locator: Option<PathBuf>,
    /// Where the planner's goal prior and goal memory read the goal from: model (the goal
    /// locator on the tokens; default) or oracle (the true goal from the camera's poses, for
    /// the decomposition: how many episodes a locator that is never wrong would reach, all
    /// else as deployed); oracle-first (the truth at the goal's first view, the one the goal
    /// memory remembers, the locator after it) or oracle-later (the locator at the first view,
    /// the truth after it) say which readings lose the episodes. The oracles: model dynamics in
    /// lockstep, no ranking audit; --trace's `located` column still shows the goal locator's
    /// reading.
    #[arg(long, value_enum, default_value_t = LocatorSource::Model)]
    locator: LocatorSource,
    /// With --locator oracle: each reading's position is off by a Gaussian error of M metres
    /// in each component (the same for the same poses, so a run repeats); the heading stays
    /// exact. The shipped locator's median position error on held-out goal views is about
    /// 0.45 m (onnx/models/goal_locator_8tok.md). Default 0.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    locator_noise: f32,
    /// With --locator oracle, oracle-first or oracle-later: the oracle's readings come from
    /// this pixel goal locator (ONNX: now, goal u8 [1,H,W,3] -> pose f32 [1,4]) run on the
    /// camera's rendered frames of the view and the goal, instead of the true poses. An
    /// attribution row (how much of the goal locator's loss is the tokens'), not a planner:
    /// docs/experiments/locator-probes/pixel_locator.py trains one.
    #[arg(long, value_name = "FILE")]
    locator_pixels: Option<PathBuf>,
    /// Run the decomposition instead of one configuration: model/tokens, oracle/tokens,
    /// oracle/pixels and oracle/pose on the same episodes and seeds; prints a Markdown table
    /// (and with --json one JSON object per row).
    #[arg(long, conflicts_with_all = ["dynamics", "cost"])]
    decompose: bool,
    /// Run the planner on its own thread on the wall clock, as on a robot: plans slower than
    /// the camera's retry time make it resend, so outcomes depend on the machine's load.
    /// Without it the planner runs in lockstep with simulated time (the default: the same
    /// episodes on any machine; plan latency is still measured).
    #[arg(long)]
    realtime: bool,
    /// With model dynamics: plan in the camera's process (the planner node's search, world
    /// model and history, so the same plans) and audit every iteration: each candidate is
    /// also executed in the true world, and the world model's costs are compared with the
    /// costs of the true final frame's tokens and pose (Spearman correlations, how far the
    /// candidate each puts first ends from the best one, elite overlap). Prints the audit and
    /// adds it to --json as `ranking`; clean link, lockstep; several times slower than a plain
    /// evaluation (every candidate is rendered and encoded).
    #[arg(long, conflicts_with_all = ["decompose", "realtime"])]
    audit_ranking: bool,
    /// With --audit-ranking: write every iteration's candidates to FILE, one JSON line per
    /// iteration (episode, iteration, start and goal poses, each candidate's composed
    /// displacement and its model, exact-token and pose costs), for analysis.
    #[arg(long, value_name = "FILE", requires = "audit_ranking")]
    audit_candidates: Option<PathBuf>,
    /// Write every episode's ticks to FILE, one JSON line a tick: the robot's pose, where the
    /// goal truly lies from it and where the goal locator puts it (robot frame), the view's
    /// latent cost against the goal, the step taken and whether the episode reached its goal.
    /// For finding where lost episodes go wrong; the episodes are the same with or without it.
    #[arg(long, value_name = "FILE", conflicts_with = "decompose")]
    trace: Option<PathBuf>,
    /// Carry every episode's tick and sequence numbers (which the plan seeds mix in) over from
    /// where the previous episode ended, as runs before session 15 did. Without it (the
    /// default) they and the goal id start at a base set by the episode's world and its index
    /// in the world, so that two runs that part in one episode (a stop on a faulty link, a
    /// success one step earlier, another cost) plan the later episodes with the same seeds (a
    /// paired comparison), and a world's episodes are the same in every run that holds them
    /// (`--world-seeds 0-9` and `0-4` then `5-9` alike; on a clean link). The two give every
    /// episode other seeds, so their figures are not comparable episode by episode.
    #[arg(long)]
    chained_seeds: bool,
    /// Plan the same episodes with other seeds: every episode's paired seed base moves by this
    /// salt (0: the default seeds). Runs with other salts say how much of a figure is the
    /// planner's luck; `plan8-sim compare` then counts the episodes that change.
    #[arg(long, default_value_t = 0, conflicts_with = "chained_seeds")]
    seed_salt: u32,
    /// Actions of each plan the robot carries out before the camera observes and the planner
    /// plans again (1: model-predictive control). A plan holds as many actions as the
    /// horizon's steps; a larger value carries out the whole plan.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=8))]
    execute: u16,
    /// Scan in place before planning when a goal's first view is far from it (its latent
    /// cost above --scan-trigger, or the goal locator's heading above --scan-trigger-yaw; on,
    /// the default since session 26, or off): the robot turns 0.5 rad a tick, watching the
    /// latent cost of its real views against the goal's (no world model), turns back to the
    /// best one and plans from there (`plan8_core::scan`). In every row: the planner node runs it over
    /// the link, a planner in this process (oracle dynamics, the ranking audit) from the
    /// camera's own tokens.
    #[arg(long, default_value = "on", action = clap::ArgAction::Set,
          value_parser = clap::builder::BoolishValueParser::new())]
    scan: bool,
    /// With --scan: a goal's first view whose latent cost against the goal is above this
    /// starts a scan (default 3.0).
    #[arg(long, value_name = "COST")]
    scan_trigger: Option<f32>,
    /// With --scan: a view at or below this cost is good enough; the scan turns back to it
    /// once the views got worse again (default 0.9).
    #[arg(long, value_name = "COST")]
    scan_found: Option<f32>,
    /// With --scan: a goal's first view also starts a scan when the goal locator puts the
    /// goal's heading more than this many radians from the robot's (default 2.0; `inf`: the
    /// cost alone decides). A planner without a locator (the oracle rows) scans on the cost
    /// alone.
    #[arg(long, value_name = "RAD")]
    scan_trigger_yaw: Option<f32>,
    /// With --scan: do not remember where the goal locator put the goal at the goal's first
    /// view; the locator's reading of each view decides where the plans head, as before
    /// session 33. By default the planner remembers that first reading (when a scan starts, or
    /// else at the first plan), carries it through the scan's turns and the plans' actions,
    /// and heads for it with each view's located heading until the robot stands within 0.25 m
    /// of it.
    #[arg(long)]
    no_goal_memory: bool,
    /// Print the summary as JSON on the last line.
    #[arg(long)]
    json: bool,
}

/// The closed-loop search: `CemConfig::closed_loop` with these changes.
#[derive(Args, Debug)]
struct SearchArgs {
    /// How the planner's candidates become actions: arc (every step turns its share; default),
    /// straight (the paper's protocol: the whole turn at the last step, which a loop that
    /// executes one step per plan never reaches), per-step or per-step-warm.
    #[arg(long)]
    parametrisation: Option<plan8_core::Parametrisation>,
    /// Candidates per CEM iteration (at most 320).
    #[arg(long)]
    population: Option<usize>,
    /// CEM iterations per plan.
    #[arg(long)]
    iterations: Option<usize>,
    /// Candidates kept to refit the Gaussian.
    #[arg(long)]
    elites: Option<usize>,
    /// Steps per plan, 0.25 s each (the closed-loop default 2, the NWM protocol's 8; at most
    /// 8). A jump rollout needs a world model trained for jumps at least this long.
    #[arg(long)]
    horizon: Option<usize>,
    /// World-model rollouts per candidate (model dynamics; the oracle is exact).
    #[arg(long)]
    rollouts: Option<usize>,
    /// Warm start: each plan starts from the previous tick's refitted Gaussian (on or off).
    #[arg(long, value_parser = clap::builder::BoolishValueParser::new())]
    warm_start: Option<bool>,
    /// Floor under a warm-started spread, as a fraction of the initial spread (0 to 1; 1
    /// warm-starts the mean only).
    #[arg(long)]
    warm_std_floor: Option<f32>,
    /// MaskGIT's sampling temperature at its first step, annealed to 0 at the last (1, the
    /// paper's; 0 takes every token's argmax, which with no Gumbel noise and no history
    /// masking makes every rollout of a candidate the same).
    #[arg(long)]
    temperature: Option<f32>,
    /// Scale of the Gumbel noise on MaskGIT's confidences, annealed like the temperature (1).
    #[arg(long)]
    gumbel_scale: Option<f32>,
    /// Fraction of each history frame's tokens masked at every world-model call (0.2, the
    /// paper's; 0 to 1).
    #[arg(long)]
    history_mask_ratio: Option<f32>,
    /// Which predicted frames the latent cost scores (model dynamics): final (the last of the
    /// horizon, the paper's), closest (the lowest cost over every frame of the rollout) or
    /// expected (the last frame's expected L1 cost under the world model's distribution: one
    /// call instead of MaskGIT's steps at the last step).
    #[arg(long)]
    scored_frames: Option<plan8_core::ScoredFrames>,
    /// How a rollout predicts the scored frame (model dynamics): steps (one world-model step
    /// per action, the paper's) or jump (the horizon's actions composed into one
    /// displacement and one prediction; needs a world model trained for jumps, whose file says
    /// `plan8.jump_steps`). Default: jump where the world model was trained for it, else
    /// steps.
    #[arg(long)]
    rollout: Option<plan8_core::Rollout>,
    /// Mean of the candidates' Gaussian, `DX,DY,DYAW` (m, m, rad): for an arc or a straight
    /// line the whole plan's displacement, per step otherwise (default: the search's, 1,0,0).
    #[arg(long, value_name = "DX,DY,DYAW", value_parser = parse_action, allow_hyphen_values = true)]
    init_mean: Option<plan8_core::Action>,
    /// Standard deviation of the candidates' Gaussian, `DX,DY,DYAW` (each at least 0), in the
    /// units of --init-mean (default: the search's, 1.5,1,1.5 for the closed loop and 1.5,1,0.3
    /// for the NWM protocol; the robot's bounds clip every candidate).
    #[arg(long, value_name = "DX,DY,DYAW", value_parser = parse_spread, allow_hyphen_values = true)]
    init_std: Option<plan8_core::Action>,
    /// Centre each plan's candidates on the arc that ends closest to where the goal locator
    /// (`goal_locator_<N>tok.onnx` beside the models, or --goal-locator) says the goal lies,
    /// with this standard deviation `DX,DY,DYAW` in the units of --init-std; the world model
    /// still ranks every candidate. `off`: the search's own Gaussian. Default: the search's
    /// (0.001,0.001,0.001 at any located distance for the closed loop, so the locator chooses
    /// the plan; off for the NWM protocol).
    #[arg(long, value_name = "DX,DY,DYAW|off", value_parser = parse_goal_prior,
          allow_hyphen_values = true)]
    goal_prior: Option<GoalPrior>,
    /// Apply the goal prior only while the locator puts the goal at most this many metres
    /// away; farther, the search's own Gaussian. `inf`: always.
    #[arg(long)]
    goal_prior_max_distance_m: Option<f32>,
}

impl SearchArgs {
    /// The closed-loop configuration for `tokens`-token frames with these changes.
    fn config(&self, tokens: usize) -> plan8_core::CemConfig {
        self.apply(plan8_core::CemConfig::closed_loop(tokens))
    }

    /// `c` with these changes.
    fn apply(&self, mut c: plan8_core::CemConfig) -> plan8_core::CemConfig {
        if let Some(p) = self.parametrisation {
            c.parametrisation = p;
        }
        c.population = self.population.unwrap_or(c.population);
        c.iterations = self.iterations.unwrap_or(c.iterations);
        c.elites = self.elites.unwrap_or(c.elites);
        c.rollouts = self.rollouts.unwrap_or(c.rollouts);
        c.horizon = self.horizon.unwrap_or(c.horizon);
        c.warm_start = self.warm_start.unwrap_or(c.warm_start);
        c.warm_std_floor = self.warm_std_floor.unwrap_or(c.warm_std_floor);
        c.scored_frames = self.scored_frames.unwrap_or(c.scored_frames);
        c.maskgit.temperature = self.temperature.unwrap_or(c.maskgit.temperature);
        c.maskgit.gumbel_scale = self.gumbel_scale.unwrap_or(c.maskgit.gumbel_scale);
        c.maskgit.history_mask_ratio = self
            .history_mask_ratio
            .unwrap_or(c.maskgit.history_mask_ratio);
        c.init_mean = self.init_mean.unwrap_or(c.init_mean);
        c.init_std = self.init_std.unwrap_or(c.init_std);
        if let Some(GoalPrior(p)) = self.goal_prior {
            c.goal_prior = p;
        }
        c.goal_prior_max_distance_m = self
            .goal_prior_max_distance_m
            .unwrap_or(c.goal_prior_max_distance_m);
        c
    }
}

#[derive(Args, Debug)]
struct NwmEvalArgs {
    /// What computes the world model: auto (the native forward pass for an f32 export in f32,
    /// tract otherwise), tract, or native (an error if it cannot read the file).
    #[arg(long, default_value = "auto")]
    runtime: plan8_onnx::Runtime,
    /// World seeds, an inclusive range A-B: worlds the models were not trained on (the shipped
    /// models trained on 0..500; their cards measured on 900000..900060).
    #[arg(long, default_value = "900100-900119")]
    world_seeds: String,
    /// Exploration trajectories recorded per world.
    #[arg(long, default_value_t = 1)]
    trajectories_per_world: u32,
    /// Frames per trajectory (at least 12: 4 history frames and 8 steps).
    #[arg(long, default_value_t = 64)]
    frames_per_trajectory: u32,
    /// Samples drawn from each trajectory.
    #[arg(long, default_value_t = 4)]
    samples_per_trajectory: usize,
    /// Token counts to evaluate, comma-separated (selects the shipped models).
    #[arg(long, default_value = "8,16", value_delimiter = ',')]
    tokens: Vec<u16>,
    /// Precisions to evaluate, comma-separated.
    #[arg(long, default_value = "f32,int8", value_delimiter = ',', value_parser = ["f32", "int8"])]
    precision: Vec<String>,
    /// Latent costs, comma-separated: l1 (the paper's), l2 (the reference code's).
    #[arg(long, default_value = "l1,l2", value_delimiter = ',', value_parser = ["l1", "l2"])]
    costs: Vec<String>,
    /// Folder of the models (`encoder_{N}tok[_int8].onnx`, `world_model_{N}tok[_int8].onnx`);
    /// default: $PLAN8_MODELS, else onnx/models under the working directory, else the
    /// checkout plan8-sim was built from.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Candidate parametrisation: straight (the protocol's), arc, per-step or per-step-warm.
    #[arg(long, default_value = "straight")]
    parametrisation: plan8_core::Parametrisation,
    /// World-model lanes: tract states splitting each batch, one thread each.
    #[arg(long, default_value_t = plan8_onnx::default_lanes())]
    lanes: usize,
    /// Seed of the plans (sample i plans with SEED + i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the report as JSON on the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct WorldArgs {
    /// World seed.
    #[arg(long)]
    seed: u64,
    /// Print the world as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct CameraArgs {
    /// Image width in pixels.
    #[arg(long, default_value_t = 64)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 64)]
    height: u32,
    /// Horizontal field of view in degrees (the shipped models' camera: 90). Recorded in a
    /// dataset's manifest; the closed-loop evaluations keep the shipped camera.
    #[arg(long, default_value_t = 90.0, value_name = "DEG")]
    hfov_deg: f32,
}

impl CameraArgs {
    /// The camera these flags describe (checked by `Renderer::new`).
    fn config(&self) -> CameraConfig {
        CameraConfig {
            hfov_rad: self.hfov_deg.to_radians(),
            ..CameraConfig::with_resolution(self.width, self.height)
        }
    }
}

#[derive(Args, Debug)]
struct RenderArgs {
    /// World seed.
    #[arg(long)]
    seed: u64,
    /// Camera x (east) in metres; with --y-m. Default: the world's spawn pose.
    #[arg(long, requires = "y_m", allow_negative_numbers = true)]
    x_m: Option<f32>,
    /// Camera y (north) in metres; with --x-m.
    #[arg(long, requires = "x_m", allow_negative_numbers = true)]
    y_m: Option<f32>,
    /// Camera heading in radians, counter-clockwise from east (default: spawn heading).
    #[arg(long, allow_negative_numbers = true)]
    yaw_rad: Option<f32>,
    #[command(flatten)]
    camera: CameraArgs,
    /// Enlarge the PNG this many times (nearest neighbour), for looking at it.
    #[arg(long, default_value_t = 1)]
    scale: u32,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct DatasetArgs {
    /// World seeds as START..END (end exclusive), e.g. 0..100.
    #[arg(long, value_parser = parse_range)]
    seeds: Range<u64>,
    /// Trajectories recorded per world.
    #[arg(long, default_value_t = 4)]
    trajectories_per_world: u32,
    /// Frames per trajectory (T); each trajectory has T-1 actions of 0.25 s.
    #[arg(long, default_value_t = 250)]
    frames_per_trajectory: u32,
    #[command(flatten)]
    camera: CameraArgs,
    /// Worker threads (the output does not depend on it).
    #[arg(long, default_value_t = default_threads())]
    threads: usize,
    /// How often the explorer picks each mode, in percent summing to 100, e.g.
    /// cruise=45,turn=20,stop=5,strafe=25,reverse=5 (default: the mix of the shipped models'
    /// data, cruise=55,turn=20,stop=10,strafe=10,reverse=5). A sixth mode, arc (0 unless
    /// named), moves as the closed-loop planner's candidates do: forward, sideways and turning
    /// at once, mostly at the robot's bounds. Recorded in the manifest.
    #[arg(long, default_value_t = plan8_sim_host::explore::ModeMix::default())]
    mode_mix: plan8_sim_host::explore::ModeMix,
    /// K > 0: also write each pose's goal view (goal_frames.npy, goal_poses.npy,
    /// goal_steps.npy): the camera image after an explorer of its own, of the closed-loop
    /// episodes' kind, drives 1..=K steps from that pose. For world models that are given the
    /// goal image (train_world_model --goal-view). 0: none.
    #[arg(long, default_value_t = 0)]
    goal_view_steps: u32,
    /// R > 0 (metres, needs --goal-view-steps): also write a view near each goal view
    /// (near_frames.npy, near_poses.npy), taken where the robot fits at a pose drawn uniformly
    /// within R of the goal view's position, turned up to 0.8 rad from its heading. For goal
    /// locators that must place a goal close beside the robot (goal_locator --near-views). 0:
    /// none.
    #[arg(long, default_value_t = 0.0, value_name = "R")]
    near_view_radius: f32,
    /// Output folder (created; files of the same names are overwritten).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ViewArgs {
    /// World seed (ignored with --dataset, which names its own world).
    #[arg(long, required_unless_present = "dataset")]
    seed: Option<u64>,
    /// Steps of the exploration trajectory recorded on the fly.
    #[arg(long, default_value_t = 120)]
    steps: u32,
    /// Which exploration trajectory of the world (as in a dataset).
    #[arg(long, default_value_t = 0)]
    trajectory_index: u32,
    /// Read the ground truth from this dataset folder instead of recording it.
    #[arg(long, requires = "trajectory")]
    dataset: Option<PathBuf>,
    /// Trajectory id inside --dataset, e.g. w0000042_t000.
    #[arg(long)]
    trajectory: Option<String>,
    /// JSON file with a planned trajectory: [[x_m, y_m, yaw_rad], ...].
    #[arg(long)]
    planned: Option<PathBuf>,
    /// JSON file with an executed trajectory: [[x_m, y_m, yaw_rad], ...].
    #[arg(long)]
    executed: Option<PathBuf>,
    /// Mark this ground-truth step as the goal (default: the last one).
    #[arg(long)]
    goal_step: Option<usize>,
    /// Camera frames in the strip, evenly spaced along the ground truth.
    #[arg(long, default_value_t = 5)]
    frames: usize,
    #[command(flatten)]
    camera: CameraArgs,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
}

fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn parse_range(s: &str) -> std::result::Result<Range<u64>, String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected START..END, e.g. 0..100, got {s:?}"))?;
    let a: u64 = a
        .trim()
        .parse()
        .map_err(|e| format!("bad start {a:?}: {e}"))?;
    let b: u64 = b
        .trim()
        .parse()
        .map_err(|e| format!("bad end {b:?}: {e}"))?;
    if b <= a {
        return Err(format!("expected END > START, got {a}..{b}"));
    }
    Ok(a..b)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::World(a) => cmd_world(&a),
        Command::Render(a) => cmd_render(&a),
        Command::Dataset(a) => cmd_dataset(&a),
        Command::View(a) => cmd_view(&a),
        Command::Eval(a) => cmd_eval(&a),
        Command::Compare(a) => cmd_compare(&a),
        Command::BenchPlan(a) => cmd_bench(&a),
        Command::NwmEval(a) => cmd_nwm_eval(&a),
        Command::Demo(a) => cmd_demo(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plan8-sim: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn hex(c: plan8_sim_host::world::Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0[0], c.0[1], c.0[2])
}

fn pattern_name(p: &Pattern) -> String {
    match *p {
        Pattern::Solid => "solid".to_string(),
        Pattern::HorizontalStripes { period_m } => format!("h-stripes {period_m:.2} m"),
        Pattern::VerticalStripes { period_m } => format!("v-stripes {period_m:.2} m"),
        Pattern::Checker { cell_m } => format!("checker {cell_m:.2} m"),
        Pattern::Band { bottom_m, top_m } => format!("band {bottom_m:.2}-{top_m:.2} m"),
    }
}

fn cmd_world(a: &WorldArgs) -> Result<()> {
    let world = World::generate(a.seed);
    if a.json {
        let text = serde_json::to_string_pretty(&world).map_err(|source| SimError::Json {
            path: PathBuf::from("<stdout>"),
            source,
        })?;
        println!("{text}");
        return Ok(());
    }
    println!(
        "world {}: 20 x 20 m, {} landmarks",
        world.seed(),
        world.landmarks().len()
    );
    for (side, app) in world.walls() {
        println!(
            "  wall {:<5}  {} / {}  {}",
            side.name(),
            hex(app.primary),
            hex(app.secondary),
            pattern_name(&app.pattern)
        );
    }
    println!("  #   kind    x_m    y_m   size_m             height_m  colours          pattern");
    for (i, l) in world.landmarks().iter().enumerate() {
        let size = match l.shape {
            Shape::Box {
                half_length_m,
                half_width_m,
                yaw_rad,
            } => format!(
                "{:.2}x{:.2} yaw {:+.2}",
                2.0 * half_length_m,
                2.0 * half_width_m,
                yaw_rad
            ),
            Shape::Cylinder { radius_m } => format!("r {radius_m:.2}"),
        };
        let twin = l
            .twin_of
            .map(|t| format!("  (twin of #{t})"))
            .unwrap_or_default();
        println!(
            "  {i:<3} {:<7} {:>5.2}  {:>5.2}  {size:<18} {:>5.2}    {} / {}  {}{twin}",
            l.kind.name(),
            l.x_m,
            l.y_m,
            l.height_m,
            hex(l.appearance.primary),
            hex(l.appearance.secondary),
            pattern_name(&l.appearance.pattern)
        );
    }
    let spawn = world.spawn_pose(ROBOT_RADIUS_M)?;
    println!(
        "  spawn pose: x {:.2} m, y {:.2} m, yaw {:.2} rad",
        spawn.x_m, spawn.y_m, spawn.yaw_rad
    );
    Ok(())
}

fn cmd_render(a: &RenderArgs) -> Result<()> {
    let world = World::generate(a.seed);
    let spawn = world.spawn_pose(ROBOT_RADIUS_M)?;
    let pose = Pose::new(
        a.x_m.unwrap_or(spawn.x_m),
        a.y_m.unwrap_or(spawn.y_m),
        a.yaw_rad.unwrap_or(spawn.yaw_rad),
    );
    let mut renderer = Renderer::new(a.camera.config())?;
    let frame = renderer.render(&world, pose)?;
    frame.upscaled(a.scale).write_png(&a.out)?;
    println!(
        "rendered world {} from x {:.2} y {:.2} yaw {:.2} ({}x{}) to {}",
        a.seed,
        pose.x_m,
        pose.y_m,
        pose.yaw_rad,
        a.camera.width,
        a.camera.height,
        a.out.display()
    );
    Ok(())
}

fn cmd_dataset(a: &DatasetArgs) -> Result<()> {
    let config = DatasetConfig {
        seeds: a.seeds.clone(),
        trajectories_per_world: a.trajectories_per_world,
        frames_per_trajectory: a.frames_per_trajectory,
        camera: a.camera.config(),
        threads: a.threads,
        mode_mix: a.mode_mix,
        goal_view_steps: a.goal_view_steps,
        near_view_radius_m: a.near_view_radius,
    };
    config.validate()?;
    let bar = indicatif::ProgressBar::new(config.total_frames());
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let start = std::time::Instant::now();
    let manifest = dataset::write_dataset(&config, &a.out, &|n| bar.inc(n))?;
    bar.finish();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "wrote {} trajectories, {} frames ({}x{}) to {} in {:.1} s ({:.0} frames/s)",
        manifest.trajectories.len(),
        manifest.total_frames,
        manifest.resolution.width,
        manifest.resolution.height,
        a.out.display(),
        secs,
        manifest.total_frames as f64 / secs.max(1e-9)
    );
    Ok(())
}

fn read_poses_json(path: &Path) -> Result<Vec<Pose>> {
    let text = std::fs::read_to_string(path).map_err(|e| SimError::io(path, e))?;
    let rows: Vec<[f32; 3]> = serde_json::from_str(&text).map_err(|source| SimError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    rows.into_iter()
        .map(|r| Pose::new(r[0], r[1], r[2]).check_finite())
        .collect()
}

fn cmd_view(a: &ViewArgs) -> Result<()> {
    let camera = a.camera.config();
    let mut renderer = Renderer::new(camera)?;
    let (world, truth, title) = match (&a.dataset, &a.trajectory) {
        (Some(dir), Some(id)) => {
            let manifest = dataset::read_manifest(dir)?;
            let entry = manifest
                .trajectories
                .iter()
                .find(|t| &t.id == id)
                .ok_or_else(|| {
                    SimError::InvalidConfig(format!(
                        "trajectory {id:?} is not in {}",
                        dir.display()
                    ))
                })?;
            let (poses, _) = dataset::read_trajectory_motion(dir, entry)?;
            (
                World::generate(entry.world_seed),
                poses,
                format!("TRAJECTORY {id}"),
            )
        }
        _ => {
            let seed = a.seed.unwrap_or(0);
            let world = World::generate(seed);
            let poses = dataset::record_motion(&world, a.trajectory_index, a.steps + 1)?.poses;
            let title = format!("WORLD {seed} EXPLORATION {}", a.trajectory_index);
            (world, poses, title)
        }
    };
    let planned = a.planned.as_deref().map(read_poses_json).transpose()?;
    let executed = a.executed.as_deref().map(read_poses_json).transpose()?;
    let goal = match a.goal_step {
        Some(i) => Some(*truth.get(i).ok_or_else(|| {
            SimError::InvalidConfig(format!(
                "goal step {i} is past the trajectory's {} poses",
                truth.len()
            ))
        })?),
        None => truth.last().copied(),
    };
    let n = a.frames.min(truth.len());
    let mut frames: Vec<(Frame, Pose)> = Vec::with_capacity(n);
    for k in 0..n {
        let i = if n > 1 {
            k * (truth.len() - 1) / (n - 1)
        } else {
            0
        };
        frames.push((renderer.render(&world, truth[i])?, truth[i]));
    }
    let strip: Vec<StripFrame<'_>> = frames
        .iter()
        .map(|(f, p)| StripFrame {
            frame: f,
            pose: Some(*p),
        })
        .collect();
    let layers = MapLayers {
        ground_truth: Some(&truth),
        planned: planned.as_deref(),
        executed: executed.as_deref(),
        start: truth.first().copied(),
        goal,
        title: Some(title),
        episodes: &[],
    };
    let picture = view::draw_view(&world, &layers, &strip)?;
    picture.write_png(&a.out)?;
    println!(
        "drew world {} with {} ground-truth poses and {} frames to {}",
        world.seed(),
        truth.len(),
        strip.len(),
        a.out.display()
    );
    Ok(())
}

/// The shipped model files for `tokens` and `precision` in `dir`.
/// The encoder and world-model files of `tokens` and `precision` in the models folder (the
/// given one, or the search order of `plan8_onnx::shipped`).
fn model_paths(dir: &Option<PathBuf>, tokens: u16, precision: &str) -> Result<(PathBuf, PathBuf)> {
    let dir = plan8_onnx::shipped::models_dir(dir.as_deref()).map_err(SimError::InvalidConfig)?;
    let suffix = if precision == "int8" { "_int8" } else { "" };
    Ok((
        dir.join(format!("encoder_{tokens}tok{suffix}.onnx")),
        dir.join(format!("world_model_{tokens}tok{suffix}.onnx")),
    ))
}

/// The goal locator of a search with a goal prior: `explicit` (--goal-locator), else the
/// models' folder's `goal_locator_{N}tok.onnx`. `None` without a prior, or where the default
/// search's prior finds no locator beside the models (`cem`'s prior is then turned off, and a
/// note says so); a prior asked for with --goal-prior needs the file.
fn goal_locator_path(
    explicit: &Option<PathBuf>,
    model: &ModelArgs,
    search: &SearchArgs,
    cem: &mut plan8_core::CemConfig,
) -> Result<Option<PathBuf>> {
    if cem.goal_prior.is_none() {
        return Ok(None);
    }
    if let Some(p) = explicit {
        return Ok(Some(p.clone()));
    }
    let dir = plan8_onnx::shipped::models_dir(model.models.as_deref())
        .map_err(SimError::InvalidConfig)?;
    let p = plan8_onnx::locator::path_beside(&dir, usize::from(model.tokens));
    if p.exists() {
        return Ok(Some(p));
    }
    if search.goal_prior.is_some() {
        return Err(SimError::InvalidConfig(format!(
            "--goal-prior needs a goal locator: {} does not exist (give one with --goal-locator)",
            p.display()
        )));
    }
    eprintln!(
        "note: no {} beside the models: the search runs without its goal prior",
        p.display()
    );
    cem.goal_prior = None;
    Ok(None)
}

/// The learned cost's file: `--cost-model`, else `cost_{N}tok.json` in the models' folder.
fn cost_model_path(a: &EvalArgs) -> Result<PathBuf> {
    if let Some(p) = &a.cost_model {
        return Ok(p.clone());
    }
    let dir = plan8_onnx::shipped::models_dir(a.model.models.as_deref())
        .map_err(SimError::InvalidConfig)?;
    Ok(dir.join(format!("cost_{}tok.json", a.model.tokens)))
}

fn cmd_bench(a: &BenchArgs) -> Result<()> {
    use plan8_sim_host::eval::bench::{BenchConfig, run_bench};
    if a.world_seed >= plan8_sim_host::HELD_OUT_SEED_START {
        return Err(SimError::InvalidConfig(
            "world seeds from 1000000 up are reserved for the final held-out evaluation".into(),
        ));
    }
    if a.plans == 0 || a.lanes == 0 || (a.model.tokens != 8 && a.model.tokens != 16) {
        return Err(SimError::InvalidConfig(
            "--plans and --lanes must be at least 1, --tokens 8 or 16".into(),
        ));
    }
    let (encoder, world_model) = model_paths(&a.model.models, a.model.tokens, &a.model.precision)?;
    let mut cem = a.overrides.apply(match a.search {
        BenchSearch::Nwm => plan8_core::CemConfig::nwm(usize::from(a.model.tokens)),
        BenchSearch::ClosedLoop => plan8_core::CemConfig::closed_loop(usize::from(a.model.tokens)),
    });
    let goal_locator = goal_locator_path(&a.goal_locator, &a.model, &a.overrides, &mut cem)?;
    let cfg = BenchConfig {
        encoder,
        world_model,
        world_seed: a.world_seed,
        plans: a.plans,
        warmup: a.warmup,
        goal_steps: a.goal_steps,
        lanes: a.lanes,
        arithmetic: a.arithmetic,
        runtime: a.runtime,
        peak_probe: std::time::Duration::from_secs(2),
        with_inputs: a.with_inputs,
        inputs: a.inputs.as_deref().map(read_plan_inputs).transpose()?,
        // The paper's protocol rolls out step by step unless asked otherwise.
        rollout: match a.search {
            BenchSearch::Nwm => a.overrides.rollout.or(Some(plan8_core::Rollout::Steps)),
            BenchSearch::ClosedLoop => a.overrides.rollout,
        },
        cem,
        goal_locator,
        search: match a.search {
            BenchSearch::Nwm => "nwm".into(),
            BenchSearch::ClosedLoop => "closed-loop".into(),
        },
    };
    eprintln!(
        "bench-plan: {} plans (+{} warm-up) on {} tokens {} (arithmetic {}, runtime {}), {} lane(s), world {}",
        a.plans,
        a.warmup,
        a.model.tokens,
        a.model.precision,
        a.arithmetic.name(),
        a.runtime.name(),
        a.lanes,
        a.world_seed
    );
    let r = run_bench(&cfg, |i, n| eprint!("\r  plan {i}/{n}"))?;
    eprintln!();
    println!("{r}");
    if a.json {
        println!("{}", plan8_sim_host::eval::report::json_line(&r)?);
    }
    Ok(())
}

/// The `inputs` array of a `bench-plan --json --with-inputs` report, from `path`.
fn read_plan_inputs(path: &Path) -> Result<Vec<plan8_sim_host::eval::bench::PlanInput>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SimError::InvalidConfig(format!("--inputs {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| {
        SimError::InvalidConfig(format!(
            "--inputs {}: not a JSON array of plan inputs ({{\"history\": [[...] x 4], \"goal\": [...], \"timed\": bool}}): {e}",
            path.display()
        ))
    })
}

fn cmd_nwm_eval(a: &NwmEvalArgs) -> Result<()> {
    use plan8_core::LatentCost;
    use plan8_sim_host::eval::nwm::{ModelPair, NwmEvalConfig, run_nwm_eval};
    use plan8_sim_host::eval::parse_seed_range;
    use plan8_sim_host::eval::split::EvalSplitConfig;
    let world_seeds = parse_seed_range(&a.world_seeds)?;
    if let Some(t) = a.tokens.iter().find(|t| **t != 8 && **t != 16) {
        return Err(SimError::InvalidConfig(format!(
            "--tokens: {t}; the shipped models have 8 or 16"
        )));
    }
    if a.lanes == 0 || a.trajectories_per_world == 0 || a.samples_per_trajectory == 0 {
        return Err(SimError::InvalidConfig(
            "--lanes, --trajectories-per-world and --samples-per-trajectory must be at least 1"
                .into(),
        ));
    }
    let mut models = Vec::new();
    for &t in &a.tokens {
        for p in &a.precision {
            let (encoder, world_model) = model_paths(&a.models, t, p)?;
            models.push(ModelPair {
                encoder,
                world_model,
            });
        }
    }
    let costs = a
        .costs
        .iter()
        .map(|c| {
            if c == "l2" {
                LatentCost::L2
            } else {
                LatentCost::L1
            }
        })
        .collect();
    let cfg = NwmEvalConfig {
        world_seeds,
        trajectories_per_world: a.trajectories_per_world,
        frames_per_trajectory: a.frames_per_trajectory,
        split: EvalSplitConfig {
            samples_per_trajectory: a.samples_per_trajectory,
            ..EvalSplitConfig::default()
        },
        models,
        costs,
        parametrisation: a.parametrisation,
        lanes: a.lanes,
        plan_seed: a.seed,
        runtime: a.runtime,
    };
    eprintln!(
        "nwm-eval: worlds {}, {} trajectory(ies) each, {} sample(s) per trajectory; tokens {:?}, {:?}, costs {:?}, {} parametrisation",
        a.world_seeds,
        a.trajectories_per_world,
        a.samples_per_trajectory,
        a.tokens,
        a.precision,
        a.costs,
        a.parametrisation.name()
    );
    let mut last_stage = String::new();
    let r = run_nwm_eval(&cfg, |stage, i, n| {
        if stage != last_stage {
            if !last_stage.is_empty() {
                eprintln!();
            }
            last_stage = stage.to_string();
        }
        eprint!("\r  {stage}: sample {i}/{n}");
    })?;
    eprintln!();
    println!("{r}");
    if a.json {
        println!("{}", plan8_sim_host::eval::report::json_line(&r)?);
    }
    Ok(())
}

fn cmd_compare(a: &CompareArgs) -> Result<()> {
    use plan8_sim_host::eval::compare::{Side, compare};
    let c = compare(&Side::read(&a.reports)?, &Side::read(&a.against)?)?;
    println!("{}", c.text());
    if a.json {
        println!("{}", plan8_sim_host::eval::report::json_line(&c)?);
    }
    Ok(())
}

/// `eval --locator`'s oracle as [`EvalConfig::oracle_locator`]: `Some(noise)` for the oracle,
/// `None` for the model. Refuses what only the command line can get wrong: a noise given to the
/// model's locator, and an oracle for --decompose (whose oracle-dynamics rows no node plans);
/// `run_eval` refuses the rest (the noise's range, the dynamics and timing it needs).
fn oracle_locator(a: &EvalArgs) -> Result<Option<f32>> {
    let bad = |why: &str| Err(SimError::InvalidConfig(why.into()));
    match a.locator {
        LocatorSource::Model if a.locator_noise != 0.0 => {
            bad("--locator-noise is the oracle locator's error: add --locator oracle")
        }
        LocatorSource::Model => Ok(None),
        _ if a.decompose => bad(
            "--locator oracle runs the planner node on model dynamics in lockstep, and \
             --decompose's oracle-dynamics rows run none: evaluate the model row alone",
        ),
        LocatorSource::Oracle | LocatorSource::OracleFirst | LocatorSource::OracleLater => {
            Ok(Some(a.locator_noise))
        }
    }
}

/// Which readings `eval --locator` gives the oracle.
fn oracle_readings(a: &EvalArgs) -> OracleReadings {
    match a.locator {
        LocatorSource::OracleFirst => OracleReadings::FirstView,
        LocatorSource::OracleLater => OracleReadings::LaterViews,
        LocatorSource::Model | LocatorSource::Oracle => OracleReadings::All,
    }
}

/// The scan `eval` asks for, or `None`; refuses thresholds without `--scan` and a scan that
/// cannot scan.
fn scan_config(a: &EvalArgs) -> Result<Option<plan8_core::scan::ScanConfig>> {
    let tuned = a.scan_trigger.is_some()
        || a.scan_found.is_some()
        || a.scan_trigger_yaw.is_some()
        || a.no_goal_memory;
    if !a.scan {
        if tuned {
            return Err(SimError::InvalidConfig(
                "--scan-trigger, --scan-found, --scan-trigger-yaw and --no-goal-memory need \
                 --scan on"
                    .into(),
            ));
        }
        return Ok(None);
    }
    let d = plan8_core::scan::ScanConfig::closed_loop();
    let c = plan8_core::scan::ScanConfig {
        trigger_cost: a.scan_trigger.unwrap_or(d.trigger_cost),
        found_cost: a.scan_found.unwrap_or(d.found_cost),
        trigger_located_yaw_rad: a.scan_trigger_yaw.unwrap_or(d.trigger_located_yaw_rad),
        remember_goal: !a.no_goal_memory,
        ..d
    };
    if !c.is_valid() {
        return Err(SimError::InvalidConfig(format!(
            "--scan-trigger and --scan-found must be finite numbers and --scan-trigger-yaw a \
             number or inf, got {}, {} and {}",
            c.trigger_cost, c.found_cost, c.trigger_located_yaw_rad
        )));
    }
    Ok(Some(c))
}

fn cmd_eval(a: &EvalArgs) -> Result<()> {
    use plan8_sim_host::eval::oracle::{CostKind, Dynamics};
    use plan8_sim_host::eval::report::{DECOMPOSITION, decomposition_table, json_line};
    use plan8_sim_host::eval::{EvalConfig, parse_seed_range, run_eval};
    use plan8_sim_host::link::{LinkConfig, LinkFaults};
    let world_seeds = parse_seed_range(&a.world_seeds)?;
    if *world_seeds.end() >= plan8_sim_host::HELD_OUT_SEED_START {
        eprintln!(
            "eval: note: world seeds from {} up are reserved for the final held-out evaluation",
            plan8_sim_host::HELD_OUT_SEED_START
        );
    }
    if a.model.tokens != 8 && a.model.tokens != 16 {
        return Err(SimError::InvalidConfig(format!(
            "--tokens must be 8 or 16, got {}",
            a.model.tokens
        )));
    }
    let faults: LinkFaults = a.link_faults.parse()?;
    let (encoder, world_model) = model_paths(&a.model.models, a.model.tokens, &a.model.precision)?;
    let mut cem = a.search.config(usize::from(a.model.tokens));
    let goal_locator = goal_locator_path(&a.goal_locator, &a.model, &a.search, &mut cem)?;
    let base = EvalConfig {
        world_seeds,
        episodes_per_world: a.episodes_per_world,
        goal_steps: a.goal_steps,
        encoder,
        world_model,
        ensemble: a.ensemble.clone(),
        goal_locator,
        link: LinkConfig {
            baud: a.baud,
            faults,
            ..LinkConfig::DEFAULT
        },
        pace: a.pace,
        link_seed: 0x5eed,
        loop_options: plan8_sim_host::camera::LoopOptions {
            execute: usize::from(a.execute),
            scan: scan_config(a)?,
            ..Default::default()
        },
        cem,
        dynamics: a.dynamics,
        cost: a.cost,
        cost_model: (a.cost == CostKind::Learned)
            .then(|| cost_model_path(a))
            .transpose()?,
        record_candidates: a.record_candidates.clone(),
        realtime: a.realtime,
        audit_ranking: a.audit_ranking,
        audit_candidates: a.audit_candidates.clone(),
        paired_seeds: !a.chained_seeds,
        seed_salt: a.seed_salt,
        runtime: a.runtime,
        rollout: a.search.rollout,
        trace: a.trace.clone(),
        oracle_locator: oracle_locator(a)?,
        oracle_readings: oracle_readings(a),
        pixel_locator: a.locator_pixels.clone(),
    };
    let runs: Vec<(Dynamics, CostKind)> = if a.decompose {
        DECOMPOSITION.to_vec()
    } else {
        vec![(a.dynamics, a.cost)]
    };
    let mut summaries = Vec::new();
    for (dynamics, cost) in runs {
        let cfg = EvalConfig {
            dynamics,
            cost,
            // --decompose: the ensemble predicts the model row; the oracle rows run none.
            ensemble: if dynamics == Dynamics::Model {
                base.ensemble.clone()
            } else {
                Vec::new()
            },
            ..base.clone()
        };
        eprintln!(
            "eval: worlds {}, {} episodes each, goals {} steps away, {} tokens {}, link faults {}; \
             {} dynamics, {} cost, {} plans of {} x {} (elites {}, rollouts {}, {}), {}, {} seeds",
            a.world_seeds,
            a.episodes_per_world,
            a.goal_steps,
            a.model.tokens,
            a.model.precision,
            faults,
            dynamics.name(),
            cost.name(),
            cem.parametrisation.name(),
            cem.population,
            cem.iterations,
            cem.elites,
            cem.rollouts,
            plan8_sim_host::eval::report::sampling_settings(
                &cem,
                Some(a.search.rollout.map_or("auto", plan8_core::Rollout::name))
            ),
            if a.realtime && dynamics == Dynamics::Model {
                "real time"
            } else {
                "lockstep"
            },
            if a.chained_seeds { "chained" } else { "paired" }
        );
        if let Some(scan) = cfg.loop_options.scan {
            eprintln!(
                "  scan in place first: {}",
                plan8_sim_host::eval::closed_loop::scan_name(Some(scan))
            );
        }
        let note = plan8_sim_host::eval::closed_loop::ensemble_note(&cfg);
        if !note.is_empty() {
            eprintln!("  {}", note.trim_start_matches("; "));
        }
        let summary = run_eval(&cfg, |o, i, n| {
            eprintln!(
                "  [{i}/{n}] world {} episode {}: {} in {} steps, {:.2} m / {:.2} rad from the goal, {} stops",
                o.spec.world_seed,
                o.spec.index,
                if o.success { "reached" } else { "missed" },
                o.steps,
                o.position_error_m,
                o.yaw_error_rad,
                o.stops
            );
        })?;
        println!("{summary}");
        summaries.push(summary);
    }
    if a.decompose {
        println!();
        print!("{}", decomposition_table(&summaries));
    }
    if a.json {
        for s in &summaries {
            println!("{}", json_line(s)?);
        }
    }
    Ok(())
}

fn cmd_demo(a: &DemoArgs) -> Result<()> {
    use plan8_sim_host::demo::{DemoConfig, planner_next_to_this_binary, run_demo};
    let (encoder, world_model) = model_paths(&a.models, 8, &a.precision)?;
    let cfg = DemoConfig {
        world_seed: a.world_seed,
        episodes: a.episodes,
        goal_steps: a.goal_steps,
        encoder,
        world_model,
        planner: match &a.planner {
            Some(p) => p.clone(),
            None => planner_next_to_this_binary()?,
        },
        link_faults: a.link_faults.parse()?,
        out: a.out.clone(),
    };
    run_demo(&cfg, &mut std::io::stdout()).map(|_| ())
}
