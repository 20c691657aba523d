//! `plan8-planner`: the planner node as a host process. It loads a world model (tract),
//! opens a link to the camera, handshakes, and answers the newest observation it holds with a
//! plan (a burst that queued up while it planned costs one plan, on its newest observation);
//! it reconnects when the link drops.
//!
//! ```text
//! plan8-planner --link pty:/dev/pts/3 --world-model onnx/models/world_model_8tok.onnx
//! ```

use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Parser;
use plan8_core::maskgit::RolloutScratch;
use plan8_core::profile::{
    FACTORIZED_WIDTH, HISTORY, HORIZON, HOST_BATCH, JOINT_BATCH_8, JOINT_BATCH_16, JOINT_WIDTH,
    NWM_POPULATION,
};
use plan8_core::{CemConfig, HeadKind, Parametrisation, Rollout, WorldModel};
use plan8_firmware_host::args::{GoalPrior, parse_goal_prior};
use plan8_firmware_host::link::{Link, LinkSpec};
use plan8_firmware_host::serve::{ServeOptions, StdClock, serve};
use plan8_firmware_host::{NodeConfig, PlannerNode};
use plan8_onnx::{Arithmetic, LoadOptions, OnnxGoalLocator, OnnxWorldModel, Runtime};

/// The planner node of plan8: plans robot actions from 128-bit token frames received over a
/// serial link, with a masked-generative world model and the NWM cross-entropy method.
#[derive(Parser, Debug)]
#[command(
    version,
    after_help = "Examples:\n  plan8-planner --link serial:/dev/ttyUSB0@115200\n  plan8-planner --link pty:/dev/pts/3 --world-model onnx/models/world_model_8tok_int8.onnx\n  plan8-planner --link tcp:127.0.0.1:7000"
)]
struct Args {
    /// The link to the camera: serial:PATH@BAUD, pty:PATH, tcp:HOST:PORT or stdio.
    #[arg(long)]
    link: LinkSpec,
    /// World-model ONNX file (plan8 model contract v1); default: world_model_8tok.onnx in
    /// $PLAN8_MODELS, else in onnx/models under the working directory, else in the checkout
    /// plan8-planner was built from.
    #[arg(long)]
    world_model: Option<PathBuf>,
    /// Goal locator ONNX file for the goal prior (onnx/CONTRACT.md, "Goal locator"); default:
    /// goal_locator_<N>tok.onnx beside the world model, where there is one (without one the
    /// planner runs the search without the prior, and says so).
    #[arg(long)]
    goal_locator: Option<PathBuf>,
    /// The goal prior: while the locator puts the goal at most
    /// --goal-prior-max-distance-m away, centre the candidates on the arc towards where the goal locator
    /// says the goal is, with this spread `DX,DY,DYAW`; `off`: the search's own Gaussian.
    /// Default: `CemConfig::closed_loop`'s.
    #[arg(long, value_name = "DX,DY,DYAW|off", value_parser = parse_goal_prior,
          allow_hyphen_values = true)]
    goal_prior: Option<GoalPrior>,
    /// The located distance (metres) up to which the goal prior applies (default:
    /// `CemConfig::closed_loop`'s).
    #[arg(long)]
    goal_prior_max_distance_m: Option<f32>,
    /// Plan on every k-th observation.
    #[arg(long, default_value_t = 1)]
    plan_every: u16,
    /// Staleness bound in milliseconds, counted from an observation's arrival: an observation
    /// older than this when its plan starts or ends gets a safe stop instead of the plan, and
    /// one not answered with a plan gets a safe stop once it is older than this.
    #[arg(long, default_value_t = 1000)]
    stale_ms: u32,
    /// Declare the link down after this long without a valid frame (milliseconds): only frames
    /// that decode to a message keep the link up; garbage, empty frames and frames that fail
    /// their CRC do not. The planner then greets again.
    #[arg(long, default_value_t = 3000)]
    link_timeout_ms: u32,
    /// Tract states that split each world-model batch between them, one thread each
    /// (default: one per core, at most 4).
    #[arg(long, default_value_t = plan8_onnx::default_lanes())]
    lanes: usize,
    /// What tract computes an f32 world model in: auto (f16 on an aarch64 CPU with FEAT_FP16,
    /// else f32), f32, or f16 (emulated and slow on CPUs without native f16). int8 models
    /// always run as exported.
    #[arg(long, default_value = "auto")]
    arithmetic: Arithmetic,
    /// What computes the world model: auto (plan8's native forward pass for an f32 export
    /// computed in f32, checked when loaded against the logits the file records or tract's;
    /// tract for int8 and f16), tract, or
    /// native (an error if it cannot read the file).
    #[arg(long, default_value = "auto")]
    runtime: Runtime,
    /// How a plan's candidates become actions: arc (every step turns its share; the closed-loop
    /// default), straight (the paper's protocol: translation, then the whole turn at the last
    /// step), per-step or per-step-warm.
    #[arg(long, default_value = "arc")]
    parametrisation: Parametrisation,
    /// How a rollout predicts the frame it scores: jump (the plan's actions composed into one
    /// displacement, one prediction instead of one per step) or steps (one prediction per
    /// step, the paper's). Default: jump where the world model's file says it was trained for
    /// jumps (`plan8.jump_steps`), else steps; asking a one-step model to jump is an error.
    #[arg(long)]
    rollout: Option<Rollout>,
    /// Actions of each plan sent in the reply (0 = the whole plan). The camera executes one
    /// per plan; each more costs 12 bytes on the wire, and a longer frame is lost more often
    /// on a lossy link.
    #[arg(long, default_value_t = 1)]
    reply_steps: u8,
    /// Scan in place before planning when a goal's first view is far from it (on or off): by
    /// its latent cost, or, with a goal locator, where the locator puts the goal's heading more
    /// than 2 rad away. The robot turns 0.5 rad a tick, watching the latent cost of its views
    /// against the goal's, turns back to the best one and plans from there (`plan8_core::scan`, the thresholds of
    /// `ScanConfig::closed_loop`). It counts the turns it sends as made: the camera must
    /// carry out every reply it gets.
    #[arg(long, default_value = "on", action = clap::ArgAction::Set,
          value_parser = clap::builder::BoolishValueParser::new())]
    scan: bool,
    /// With --scan on: remember where the goal locator put the goal at the goal's first view
    /// (when a scan starts, or else at the first plan), turn and move that position with the
    /// scan's turns and the plans' first actions, and head the plans for it, with each view's
    /// located heading, until the robot stands within 0.25 m of it (on, `plan8_core::memory`);
    /// or plan from each view's own reading (off, as before session 33). The memory counts
    /// every reply as carried out, as the scan does, and knows nothing of collisions.
    #[arg(long, default_value = "on", action = clap::ArgAction::Set,
          value_parser = clap::builder::BoolishValueParser::new())]
    goal_memory: bool,
    /// Exit after this many seconds (0 = run until killed).
    #[arg(long, default_value_t = 0)]
    run_seconds: u64,
    /// What to log on stderr: error, warn (link downs, dropped sessions), info (also the
    /// handshake, goals, faults sent, and the counters at exit), debug (also every plan,
    /// rejected frame and stale stop), trace, or off. The camera can read the same counters
    /// over the link at any time with a `StatsRequest` (docs/wire.md). Without it, `RUST_LOG`
    /// decides (env_logger's syntax), and info when that is unset too.
    #[arg(long)]
    log_level: Option<log::LevelFilter>,
}

fn fail(msg: impl std::fmt::Display) -> ! {
    eprintln!("plan8-planner: {msg}");
    std::process::exit(1);
}

fn main() {
    let args = Args::parse();
    let mut logger = match args.log_level {
        Some(level) => {
            let mut b = env_logger::Builder::new();
            b.filter_level(level);
            b
        }
        None => env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")),
    };
    logger.format_timestamp_millis().init();
    if args.lanes == 0 {
        fail("--lanes must be at least 1");
    }
    // The factorized head's batch (below) gets plans optimised for its chunks.
    let options = LoadOptions {
        lanes: args.lanes,
        batch: Some(240),
        arithmetic: args.arithmetic,
        runtime: args.runtime,
    };
    let path = match &args.world_model {
        Some(p) => p.clone(),
        None => plan8_onnx::shipped::models_dir(None)
            .unwrap_or_else(|e| fail(e))
            .join("world_model_8tok.onnx"),
    };
    let wm = OnnxWorldModel::load_with(&path, options).unwrap_or_else(|e| fail(e));
    if wm.arithmetic() == Arithmetic::F16 && !Arithmetic::native_f16() {
        log::warn!(
            "f16 arithmetic on a CPU without native f16: tract emulates it, plans will be slow"
        );
    }
    if let Some(why) = wm.fallback() {
        log::info!("world model runs on {why}");
    }
    let info = wm.info().clone();
    log::info!(
        "world model {} ({} tokens, {:?} head, {}, computed in {} by {}, tokenizer {:016x}), {} lane(s)",
        info.path.display(),
        info.tokens,
        wm.head(),
        info.precision,
        wm.arithmetic().name(),
        wm.runtime().name(),
        info.tokenizer_id,
        wm.lanes()
    );
    let mut cfg = NodeConfig::new(info.fsq, info.tokenizer_id);
    cfg.plan_every = args.plan_every;
    cfg.stale_after_ms = args.stale_ms;
    cfg.link_timeout_ms = args.link_timeout_ms;
    cfg.reply_steps = args.reply_steps;
    cfg.scan = args.scan.then(|| plan8_core::scan::ScanConfig {
        remember_goal: args.goal_memory,
        ..plan8_core::scan::ScanConfig::closed_loop()
    });
    match (info.tokens, wm.head()) {
        (8, HeadKind::Factorized) => run::<8, HOST_BATCH, FACTORIZED_WIDTH>(&args, cfg, wm),
        (16, HeadKind::Factorized) => run::<16, HOST_BATCH, FACTORIZED_WIDTH>(&args, cfg, wm),
        // The joint head has 64,000 logits per token: small batches bound the memory.
        (8, HeadKind::Joint) => run::<8, JOINT_BATCH_8, JOINT_WIDTH>(&args, cfg, wm),
        (16, HeadKind::Joint) => run::<16, JOINT_BATCH_16, JOINT_WIDTH>(&args, cfg, wm),
        (n, _) => fail(format!(
            "{}: {n} tokens per frame; this planner is built for 8 or 16",
            info.path.display()
        )),
    }
}

/// The closed-loop search with the command line's changes, and the world model with the goal
/// locator its prior reads.
fn search_and_model<const N: usize>(
    args: &Args,
    wm: OnnxWorldModel,
) -> (CemConfig, OnnxWorldModel) {
    let mut cem = CemConfig::closed_loop(N);
    cem.parametrisation = args.parametrisation;
    cem.rollout = wm
        .info()
        .rollout_for(args.rollout, cem.horizon)
        .unwrap_or_else(|e| fail(e));
    if let Some(GoalPrior(p)) = args.goal_prior {
        cem.goal_prior = p;
    }
    cem.goal_prior_max_distance_m = args
        .goal_prior_max_distance_m
        .unwrap_or(cem.goal_prior_max_distance_m);
    let beside = wm
        .info()
        .path
        .parent()
        .map(|d| plan8_onnx::locator::path_beside(d, N))
        .filter(|p| p.exists());
    let mut model = wm;
    if cem.goal_prior.is_some() {
        match args.goal_locator.clone().or(beside) {
            Some(path) => {
                let loc = OnnxGoalLocator::load(&path).unwrap_or_else(|e| fail(e));
                model = model.with_goal_locator(loc).unwrap_or_else(|e| fail(e));
                log::info!(
                    "goal prior: the locator {}{}",
                    path.display(),
                    if cem.goal_prior_max_distance_m.is_finite() {
                        format!(
                            " for goals located within {} m",
                            cem.goal_prior_max_distance_m
                        )
                    } else {
                        String::new()
                    }
                );
            }
            None => {
                log::warn!(
                    "goal prior off: no goal_locator_{N}tok.onnx beside the world model and no --goal-locator"
                );
                cem.goal_prior = None;
            }
        }
    }
    if cem.goal_prior.is_none() && args.goal_locator.is_some() {
        log::warn!("--goal-locator is not read: the goal prior is off");
    }
    (cem, model)
}

fn run<const N: usize, const B: usize, const W: usize>(
    args: &Args,
    cfg: NodeConfig,
    wm: OnnxWorldModel,
) {
    if W == FACTORIZED_WIDTH && cfg.fsq.factorized_width() != FACTORIZED_WIDTH {
        fail(format!(
            "{}: FSQ levels {:?} are not the default; this planner is built for 8,8,8,5,5,5",
            wm.info().path.display(),
            cfg.fsq.levels()
        ));
    }
    let (cem, wm) = search_and_model::<N>(args, wm);
    log::info!("rollout {}", cem.rollout.name());
    let scratch = RolloutScratch::<N, HISTORY, B, W>::boxed();
    let clock = StdClock::new();
    let mut node: PlannerNode<_, _, _, N, HISTORY, B, W, NWM_POPULATION, HORIZON> =
        PlannerNode::new(cfg, cem, wm, scratch, clock).unwrap_or_else(|e| fail(e));
    let deadline =
        (args.run_seconds > 0).then(|| Instant::now() + Duration::from_secs(args.run_seconds));
    let spec = args.link.clone();
    log::info!("opening {spec:?}");
    let s = serve(
        &mut node,
        || Link::open(&spec),
        ServeOptions {
            deadline,
            reconnect: true,
        },
        // serve logs every plan at debug.
        |_| {},
    );
    log::info!("exiting; counters: {s:?}");
}
