//! Camera ⇄ planner end to end with the synthetic (untrained) models of `plan8_onnx::synthetic`:
//! what is tested is the system — handshake, observations, plans, the closed loop, faults on
//! the link and real ptys — not the quality of the plans.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::profile::NWM_POPULATION;
use plan8_firmware_host::HostNode;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use plan8_core::CemConfig;
use plan8_core::maskgit::RolloutScratch;
use plan8_firmware_host::link::{Link, LinkSpec};
use plan8_firmware_host::serve::{ServeOptions, StdClock, serve};
use plan8_firmware_host::{NodeConfig, PlannerNode};
use plan8_onnx::synthetic::{encoder_proto, to_bytes, world_model_proto};
use plan8_onnx::{Encoder, OnnxWorldModel};
use plan8_sim_host::camera::{Camera, CameraLink, LoopOptions};
use plan8_sim_host::episode::EpisodeSpec;
use plan8_sim_host::eval::oracle::{CostKind, Dynamics};
use plan8_sim_host::eval::{EvalConfig, run_eval};
use plan8_sim_host::link::{LinkConfig, LinkFaults};
use plan8_sim_host::{CameraConfig, Renderer, World};

/// The synthetic encoder and world model as files in a new temporary folder: (the folder's
/// guard, which removes it when dropped, encoder, world model).
fn models(tag: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let guard = tempfile::Builder::new()
        .prefix(&format!("plan8-closed-loop-{tag}-"))
        .tempdir()
        .unwrap();
    let (e, w) = (
        guard.path().join("encoder.onnx"),
        guard.path().join("world_model.onnx"),
    );
    std::fs::write(&e, to_bytes(&encoder_proto())).unwrap();
    std::fs::write(&w, to_bytes(&world_model_proto())).unwrap();
    (guard, e, w)
}

/// Held by the tests that run on the wall clock and by the one that spawns a CPU hog, so that
/// the hog never runs beside a wall-clock test (whose planner would then answer late, with
/// stale stops, by design).
static WALL_CLOCK: Mutex<()> = Mutex::new(());

fn eval(
    faults: &str,
    tag: &str,
    reply_timeout: Duration,
    retry_after: Duration,
) -> plan8_sim_host::eval::EvalSummary {
    let cfg = eval_config(faults, tag, reply_timeout, retry_after);
    let s = run_eval(&cfg, |_, _, _| {}).unwrap();
    eprintln!("{s:?}");
    s
}

/// An [`EvalConfig`] on the synthetic models, with the guard of the temporary folder that holds
/// their files (removed when this is dropped). Dereferences to the configuration.
struct SyntheticEval {
    cfg: EvalConfig,
    _models: tempfile::TempDir,
}

impl std::ops::Deref for SyntheticEval {
    type Target = EvalConfig;
    fn deref(&self) -> &EvalConfig {
        &self.cfg
    }
}

impl std::ops::DerefMut for SyntheticEval {
    fn deref_mut(&mut self) -> &mut EvalConfig {
        &mut self.cfg
    }
}

fn eval_config(
    faults: &str,
    tag: &str,
    reply_timeout: Duration,
    retry_after: Duration,
) -> SyntheticEval {
    let (guard, encoder, world_model) = models(tag);
    let cfg = EvalConfig {
        world_seeds: 3..=3,
        episodes_per_world: 1,
        goal_steps: 8,
        encoder,
        world_model,
        ensemble: Vec::new(),
        goal_locator: None,
        oracle_locator: None,
        oracle_readings: plan8_sim_host::eval::oracle_locator::OracleReadings::All,
        pixel_locator: None,
        link: LinkConfig {
            faults: faults.parse::<LinkFaults>().unwrap(),
            ..LinkConfig::DEFAULT
        },
        pace: false,
        link_seed: 11,
        loop_options: LoopOptions {
            reply_timeout,
            retry_after,
            execute: 1,
            handshake_timeout: Duration::from_secs(20),
            scan: None,
            scan_cost: plan8_core::LatentCost::L1,
        },
        cem: CemConfig::closed_loop(8),
        dynamics: Dynamics::Model,
        cost: CostKind::Tokens,
        cost_model: None,
        record_candidates: None,
        realtime: false,
        audit_ranking: false,
        audit_candidates: None,
        paired_seeds: true,
        seed_salt: 0,
        rollout: None,
        runtime: plan8_onnx::Runtime::Auto,
        trace: None,
    };
    SyntheticEval {
        cfg,
        _models: guard,
    }
}

#[test]
fn the_rollout_is_the_world_models_choice_and_a_one_step_model_refuses_to_jump() {
    // Asked to jump, the one-step synthetic model is refused before any episode runs.
    let mut cfg = eval_config(
        "none",
        "jump-refused",
        Duration::from_secs(10),
        Duration::from_secs(10),
    );
    cfg.rollout = Some(plan8_core::Rollout::Jump);
    let e = run_eval(&cfg, |_, _, _| {}).unwrap_err().to_string();
    assert!(
        e.contains("plan8.jump_steps") && e.contains("one-step"),
        "{e}"
    );
    // By default it rolls out step by step; the same model marked as trained for jumps of 8
    // steps jumps.
    cfg.rollout = None;
    assert!(
        run_eval(&cfg, |_, _, _| {})
            .unwrap()
            .search
            .contains("rollout steps")
    );
    let mut m = world_model_proto();
    plan8_onnx::synthetic::set_meta(&mut m, "plan8.jump_steps", "8");
    std::fs::write(&cfg.world_model, to_bytes(&m)).unwrap();
    assert!(
        run_eval(&cfg, |_, _, _| {})
            .unwrap()
            .search
            .contains("rollout jump")
    );
}

#[test]
fn an_ensemble_of_copies_plans_as_the_model_and_bad_ensembles_are_refused() {
    let cfg = eval_config(
        "none",
        "ensemble",
        Duration::from_secs(10),
        Duration::from_secs(10),
    );
    let one = run_eval(&cfg, |_, _, _| {}).unwrap();
    // Three copies of the model: every rollout is predicted by a copy, so the episodes are the
    // same as with the one model, step for step.
    let mut three = cfg.clone();
    three.ensemble = vec![cfg.world_model.clone(), cfg.world_model.clone()];
    let same = run_eval(&three, |_, _, _| {}).unwrap();
    assert_eq!(same.outcomes, one.outcomes);
    assert!(
        same.search.contains("ensemble of 3 world models") && !one.search.contains("ensemble"),
        "{}",
        same.search
    );
    // Seven members divide 7 rollouts but not the planner's batch of 240 rows.
    let mut seven = cfg.clone();
    seven.ensemble = vec![cfg.world_model.clone(); 6];
    seven.cem.rollouts = 7;
    let e = run_eval(&seven, |_, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("ensemble of 7") && e.contains("240"), "{e}");
    // Two members cannot share 3 rollouts per candidate evenly.
    let mut two = cfg.clone();
    two.ensemble = vec![cfg.world_model.clone()];
    let e = run_eval(&two, |_, _, _| {}).unwrap_err().to_string();
    assert!(
        e.contains("ensemble of 2") && e.contains("--rollouts 3"),
        "{e}"
    );
    // A member of another tokenizer is refused by name.
    let mut other = world_model_proto();
    plan8_onnx::synthetic::set_meta(&mut other, "plan8.tokenizer_id", "00000000deadbeef");
    let path = cfg.world_model.with_file_name("other_world_model.onnx");
    std::fs::write(&path, to_bytes(&other)).unwrap();
    let mut bad = three.clone();
    bad.ensemble[1] = path;
    let e = run_eval(&bad, |_, _, _| {}).unwrap_err().to_string();
    assert!(
        e.contains("other_world_model.onnx") && e.contains("plan8.tokenizer_id"),
        "{e}"
    );
    // Oracle dynamics run no world model.
    three.dynamics = Dynamics::Oracle;
    three.cost = CostKind::Pose;
    let e = run_eval(&three, |_, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("oracle dynamics run no world model"), "{e}");
}

#[test]
fn the_realtime_planner_thread_answers_every_observation_over_a_clean_link() {
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut cfg = eval_config(
        "none",
        "realtime",
        Duration::from_secs(10),
        Duration::from_secs(10),
    );
    cfg.realtime = true;
    let s = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(s.timing, "realtime");
    // The report names the models it ran by their tokenizer id.
    assert_eq!(s.tokenizer_id, plan8_onnx::synthetic::TOKENIZER_ID);
    assert_eq!(
        (s.episodes, s.reply_timeouts, s.corrupt_frames_accepted),
        (1, 0, 0)
    );
    assert!(s.plan_latency_ms.n >= 2, "{s:?}");
}

#[test]
fn lockstep_runs_give_the_same_episodes_beside_a_cpu_hog() {
    // A faulty link makes retries, goal resends and timers part of the outcome: in lockstep
    // they run on simulated time, so a loaded machine changes nothing but the wall time.
    let faults = "drop=0.01,flip=0.002,dup=0.02,garbage=0.02";
    let cfg = eval_config(
        faults,
        "hog",
        Duration::from_secs(5),
        Duration::from_millis(600),
    );
    let quiet = run_eval(&cfg, |_, _, _| {}).unwrap();
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hogs: Vec<_> = (0..3)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 1u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                    std::hint::black_box(x);
                }
            })
        })
        .collect();
    let loaded = run_eval(&cfg, |_, _, _| {}).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for h in hogs {
        h.join().unwrap();
    }
    assert_eq!(quiet.timing, "lockstep");
    assert_eq!(quiet.outcomes, loaded.outcomes);
    assert!(quiet.frames_rejected > 0, "the faults showed: {quiet:?}");
    let counters = |s: &plan8_sim_host::eval::EvalSummary| {
        (
            s.frames_sent,
            s.frames_rejected,
            s.observation_retries,
            s.goal_resends,
            s.reply_timeouts,
            s.plan_latency_ms.n,
        )
    };
    assert_eq!(counters(&quiet), counters(&loaded));
}

#[test]
fn the_pose_oracle_reaches_its_goals_and_model_dynamics_refuse_image_costs() {
    let mut cfg = eval_config(
        "none",
        "oracle",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    cfg.world_seeds = 3..=4;
    cfg.episodes_per_world = 2;
    cfg.dynamics = Dynamics::Oracle;
    cfg.cost = CostKind::Pose;
    let s = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!((s.dynamics, s.cost, s.episodes), ("oracle", "pose", 4));
    // The search sees the true outcome of every candidate: only the parametrisation can miss.
    assert!(s.successes >= 3, "{s:?}");
    assert!(s.frames_sent == 0, "no link is used: {s:?}");
    cfg.dynamics = Dynamics::Model;
    cfg.cost = CostKind::Pixels;
    let e = run_eval(&cfg, |_, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("model dynamics score tokens"), "{e}");
}

#[test]
fn an_exact_oracle_locator_steers_the_node_to_its_goals_and_a_wrong_one_away() {
    let mut cfg = eval_config(
        "none",
        "oracle-locator",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    cfg.world_seeds = 3..=4;
    cfg.episodes_per_world = 2;
    // The synthetic world model ranks at random: the search follows its goal prior, centred
    // where the oracle says the goal is.
    cfg.oracle_locator = Some(0.0);
    let exact = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!((exact.locator.as_str(), exact.episodes), ("oracle", 4));
    cfg.oracle_locator = Some(3.0);
    let wrong = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(wrong.locator, "oracle, noise 3 m");
    // Without the oracle the synthetic models have no locator, and the search no prior.
    cfg.oracle_locator = None;
    let blind = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(blind.locator, "model");
    let err = |s: &plan8_sim_host::eval::EvalSummary| s.mean_final_position_error_m;
    eprintln!(
        "exact {} of 4, {:.3} m; noise 3 m {} of 4, {:.3} m; blind {} of 4, {:.3} m",
        exact.successes,
        err(&exact),
        wrong.successes,
        err(&wrong),
        blind.successes,
        err(&blind)
    );
    assert_eq!(exact.successes, 4, "{exact:?}");
    assert!(err(&exact) < err(&wrong), "{exact:?}\n{wrong:?}");
    assert!(err(&exact) < err(&blind), "{exact:?}\n{blind:?}");
    cfg.oracle_locator = Some(0.0);
    for (dynamics, realtime) in [(Dynamics::Oracle, false), (Dynamics::Model, true)] {
        cfg.dynamics = dynamics;
        cfg.cost = CostKind::Tokens;
        cfg.realtime = realtime;
        let e = run_eval(&cfg, |_, _, _| {}).unwrap_err().to_string();
        assert!(e.contains("oracle locator"), "{e}");
    }
}

#[test]
fn a_trace_holds_every_tick_of_every_episode_and_changes_none() {
    let mut cfg = eval_config(
        "none",
        "trace",
        Duration::from_secs(10),
        Duration::from_secs(10),
    );
    cfg.world_seeds = 3..=4;
    cfg.episodes_per_world = 2;
    let plain = run_eval(&cfg, |_, _, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trace.jsonl");
    cfg.trace = Some(path.clone());
    let traced = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(
        traced.outcomes, plain.outcomes,
        "the trace changes no episode"
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let ticks: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // One line per pose: the start and one after every step.
    let expected: u32 = plain.outcomes.iter().map(|o| o.steps + 1).sum();
    assert_eq!(ticks.len(), expected as usize);
    let mut at = 0;
    for o in &plain.outcomes {
        let world = World::generate(o.world_seed);
        let spec = EpisodeSpec::new(&world, o.index, cfg.goal_steps).unwrap();
        let start_goal = spec.goal.relative_to(spec.start).to_array();
        for step in 0..=o.steps {
            let t = &ticks[at];
            at += 1;
            assert_eq!(t["world_seed"], o.world_seed);
            assert_eq!(t["index"], o.index);
            assert_eq!(t["step"], step);
            assert_eq!(t["success"], o.success);
            // No locator in this run; a move from every pose but the last.
            assert!(t["located"].is_null(), "{t}");
            assert_eq!(t["moved"].is_null(), step == o.steps, "{t}");
            assert!(t["cost"].as_f64().unwrap() >= 0.0, "{t}");
            // The view's and the goal's tokens: the cost was taken between them (zero exactly
            // when they are equal), and the goal's are the same at every tick of an episode.
            let n = t["tokens"].as_array().unwrap().len();
            assert!(n == 8 || n == 16, "{t}");
            assert_eq!(t["goal_tokens"].as_array().unwrap().len(), n, "{t}");
            assert_eq!(
                t["cost"].as_f64().unwrap() == 0.0,
                t["tokens"] == t["goal_tokens"],
                "{t}"
            );
            if step > 0 {
                assert_eq!(t["goal_tokens"], ticks[at - 2]["goal_tokens"], "{t}");
            }
            if step == 0 {
                let goal: Vec<f32> = serde_json::from_value(t["goal"].clone()).unwrap();
                for (a, b) in goal.iter().zip(start_goal) {
                    assert!((a - b).abs() < 1e-4, "{goal:?} against {start_goal:?}");
                }
            }
        }
    }
}

#[test]
fn closed_loop_over_a_clean_link_runs_every_episode_and_every_observation_is_answered() {
    let s = eval(
        "none",
        "clean",
        Duration::from_secs(10),
        Duration::from_secs(10),
    );
    assert_eq!(s.episodes, 1);
    assert_eq!(s.corrupt_frames_accepted, 0);
    assert_eq!(s.frames_rejected, 0);
    assert_eq!(s.reply_timeouts, 0);
    assert!(
        s.max_observation_frame_bytes <= 32,
        "{}",
        s.max_observation_frame_bytes
    );
    assert!(
        s.plan_latency_ms.n >= 2,
        "plans were made: {:?}",
        s.plan_latency_ms
    );
}

#[test]
fn every_fault_kind_at_high_rates_accepts_no_corrupt_frame_and_the_loop_goes_on() {
    // A lost observation or reply costs a retry (or, when every retry is lost, a reply
    // timeout): keep both short.
    let s = eval(
        "drop=0.003,flip=0.003,dup=0.05,truncate=0.05,garbage=0.05",
        "faulty",
        Duration::from_millis(1500),
        Duration::from_millis(300),
    );
    assert_eq!(s.episodes, 1, "the loop survives the faults");
    assert_eq!(s.corrupt_frames_accepted, 0, "{s:?}");
    assert!(s.frames_rejected > 0, "faults must show: {s:?}");
    assert!(
        s.observation_retries > 0,
        "lost frames are retransmitted: {s:?}"
    );
    assert!(
        s.plan_latency_ms.n >= 5,
        "plans go on despite the faults: {s:?}"
    );
}

#[test]
fn camera_and_planner_talk_over_a_real_pty_pair() {
    use serialport::SerialPort;
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    let (_models, enc_path, wm_path) = models("pty");
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let slave_path = slave.name().unwrap();
    let wm = OnnxWorldModel::load(&wm_path).unwrap();
    let info = wm.info().clone();
    let planner = std::thread::spawn(move || {
        let mut node: HostNode<_, _, 8, NWM_POPULATION> = PlannerNode::new(
            NodeConfig::new(info.fsq, info.tokenizer_id),
            CemConfig::nwm(8),
            wm,
            RolloutScratch::boxed(),
            StdClock::new(),
        )
        .unwrap();
        let spec = LinkSpec::Pty { path: slave_path };
        let deadline = Instant::now() + Duration::from_secs(60);
        serve(
            &mut node,
            || Link::open(&spec),
            ServeOptions {
                deadline: Some(deadline),
                reconnect: false,
            },
            |_| {},
        )
    });
    let reader = master.try_clone_native().unwrap();
    let link = Link::from_parts(Box::new(reader), Box::new(master));
    let cam_link = CameraLink::new(link, None, None, false, None);
    let world = World::generate(5);
    let encoder = Encoder::load(&enc_path).unwrap();
    let mut camera = Camera::new(
        world.clone(),
        Renderer::new(CameraConfig::default()).unwrap(),
        encoder,
        cam_link,
        LoopOptions {
            reply_timeout: Duration::from_secs(10),
            execute: 1,
            handshake_timeout: Duration::from_secs(20),
            ..LoopOptions::default()
        },
    );
    camera.handshake().unwrap();
    let spec = EpisodeSpec::new(&world, 0, 8).unwrap();
    let out = camera.run_episode(spec, |_, _, _| {}).unwrap();
    assert!(out.steps >= 1 && out.executed.len() == out.steps as usize + 1);
    assert!(!out.reply_ms.is_empty(), "plans came back over the pty");
    assert_eq!(camera.stats().corrupt_frames_accepted, 0);
    drop(camera); // hang up: the planner sees the link go down and returns
    drop(slave);
    let stats = planner.join().unwrap();
    assert!(
        stats.plans >= 1 && stats.frames_rejected() == 0,
        "{stats:?}"
    );
}

/// Records every plan seed it is given and plans a stop.
struct SeedLog(Vec<u64>);

impl plan8_sim_host::camera::LocalPlanner for SeedLog {
    fn set_goal(&mut self, _: &World, _: plan8_sim_host::Pose) -> plan8_sim_host::Result<()> {
        Ok(())
    }
    fn plan(
        &mut self,
        _: &World,
        _: plan8_sim_host::Pose,
        seed: u64,
    ) -> plan8_sim_host::Result<Vec<plan8_core::Action>> {
        self.0.push(seed);
        Ok(vec![plan8_core::Action::STOP])
    }
}

#[test]
fn paired_seeds_keep_an_episodes_plan_seeds_whatever_the_episode_before_took() {
    let (_models, enc_path, _) = models("paired");
    // Episode 1's plan seeds after an episode 0 of `first_steps` goal steps (its budget: 3×).
    let seeds_of_episode_1 = |first_steps: u32, paired: bool| {
        let link = CameraLink::with_transport(
            Box::<plan8_sim_host::eval::lockstep::Unconnected>::default(),
            None,
            None,
            false,
            None,
        );
        let world = World::generate(5);
        let mut camera = Camera::new(
            world.clone(),
            Renderer::new(CameraConfig::default()).unwrap(),
            Encoder::load(&enc_path).unwrap(),
            link,
            LoopOptions::default(),
        );
        let mut log = SeedLog(Vec::new());
        for (index, steps) in [(0, first_steps), (1, 8)] {
            if paired {
                camera.start_episode_at(index);
            }
            log.0.clear();
            let spec = EpisodeSpec::new(&world, index, steps).unwrap();
            let out = camera
                .run_episode_local(spec, &mut log, |_, _, _| {})
                .unwrap();
            assert_eq!(
                out.steps,
                3 * steps,
                "a planner that stops uses the whole budget"
            );
        }
        log.0
    };
    let (short, long) = (seeds_of_episode_1(4, true), seeds_of_episode_1(8, true));
    assert_eq!(short.len(), 24);
    assert_eq!(short, long, "paired: episode 1 plans with the same seeds");
    // Without pairing the 12 ticks episode 0 did not take move every later seed.
    let (short, long) = (seeds_of_episode_1(4, false), seeds_of_episode_1(8, false));
    assert!(short.iter().zip(&long).all(|(a, b)| a != b));
}

#[test]
fn a_worlds_episodes_do_not_depend_on_the_worlds_run_before_it() {
    let mut cfg = eval_config(
        "none",
        "by-world",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    cfg.episodes_per_world = 2;
    // World 4's two episodes: after world 3's, and alone.
    let run = |cfg: &mut EvalConfig, worlds: std::ops::RangeInclusive<u64>| {
        cfg.world_seeds = worlds;
        run_eval(cfg, |_, _, _| {}).unwrap().outcomes
    };
    let after = run(&mut cfg, 3..=4);
    let alone = run(&mut cfg, 4..=4);
    assert_eq!(after.len(), 4);
    assert_eq!(
        after[2..],
        alone[..],
        "paired: world 4 plans alike in both runs"
    );
    // Another salt plans the same episodes with other seeds, as independent of world 3.
    cfg.seed_salt = 1;
    let salted_after = run(&mut cfg, 3..=4);
    let salted_alone = run(&mut cfg, 4..=4);
    assert_eq!(salted_after[2..], salted_alone[..], "salted: world 4 alike");
    assert_ne!(salted_alone, alone, "another salt, other seeds");
    // Chained seeds carry the ticks of world 3's episodes over: the same episodes differ,
    // so the comparison above can see a difference.
    cfg.seed_salt = 0;
    cfg.paired_seeds = false;
    let after = run(&mut cfg, 3..=4);
    let alone = run(&mut cfg, 4..=4);
    assert_ne!(
        after[2..],
        alone[..],
        "chained: world 4 plans otherwise after world 3"
    );
}

#[test]
fn the_ranking_audit_plans_as_the_lockstep_node_and_audits_every_iteration() {
    let mut cfg = eval_config(
        "none",
        "audit",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    cfg.episodes_per_world = 2;
    let deployed = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert!(deployed.ranking.is_none());
    let scratch = tempfile::Builder::new()
        .prefix("plan8-audit-")
        .tempdir()
        .unwrap();
    let lines = scratch.path().join("audit.jsonl");
    cfg.audit_ranking = true;
    cfg.audit_candidates = Some(lines.clone());
    let audited = run_eval(&cfg, |_, _, _| {}).unwrap();
    // The same search on the same world model and history: the same episodes.
    assert_eq!(deployed.outcomes, audited.outcomes);
    let r = audited.ranking.as_ref().expect("the audit's summary");
    // One row per iteration of every plan (one plan per executed tick).
    let plans = audited.plan_latency_ms.n;
    assert!(plans >= 2, "{audited:?}");
    assert_eq!(r.all.n, plans * cfg.cem.iterations);
    assert_eq!(r.by_iteration.len(), cfg.cem.iterations);
    assert_eq!(r.reached.n + r.missed.n, r.all.n);
    assert_eq!(r.near.n + r.far.n, r.all.n);
    for m in [r.all, r.reached, r.missed] {
        for rho in [m.rho_model_tokens, m.rho_model_pose, m.rho_tokens_pose] {
            assert!((-1.0..=1.0).contains(&rho), "{m:?}");
        }
        assert!(m.regret_model >= 0.0 && m.regret_tokens >= 0.0, "{m:?}");
        assert!((0.0..=1.0).contains(&m.elite_overlap), "{m:?}");
    }
    // Every iteration's candidates, one JSON line each.
    let text = std::fs::read_to_string(&lines).unwrap();
    assert_eq!(text.lines().count(), r.all.n);
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(first["model"].as_array().unwrap().len(), cfg.cem.population);
    assert_eq!(first["jump"].as_array().unwrap().len(), cfg.cem.population);
    // The audit runs on a clean link, in lockstep, with model dynamics only.
    let mut faulty = eval_config(
        "drop=0.01",
        "audit-faulty",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    faulty.audit_ranking = true;
    let e = run_eval(&faulty, |_, _, _| {}).unwrap_err().to_string();
    assert!(
        e.contains("ranking audit") && e.contains("clean link"),
        "{e}"
    );
    let mut lonely = cfg.clone();
    lonely.audit_ranking = false;
    let e = run_eval(&lonely, |_, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("--audit-ranking"), "{e}");
}

#[test]
fn a_scan_turns_alike_through_the_node_and_in_process_and_whatever_ran_before() {
    let mut cfg = eval_config(
        "none",
        "scan",
        Duration::from_secs(5),
        Duration::from_secs(5),
    );
    cfg.episodes_per_world = 2;
    cfg.world_seeds = 3..=4;
    let plain = run_eval(&cfg, |_, _, _| {}).unwrap().outcomes;
    // Every start view scans (its cost is above 0); any view is good enough, so each scan
    // stops at the first local minimum of the cost and turns back to it.
    cfg.loop_options.scan = Some(plan8_core::scan::ScanConfig {
        trigger_cost: 0.0,
        found_cost: 100.0,
        step_rad: 0.5,
        trigger_located_yaw_rad: f32::INFINITY,
        remember_goal: true,
    });
    let scanned = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(
        scanned.scan,
        "trigger 0, found 100, step 0.5 rad, goal remembered"
    );
    assert_ne!(scanned.outcomes, plain, "the scans changed the episodes");
    // The node's scan over the link and the camera's in this process make the same turns and
    // restart the same histories: the ranking audit plans as the lockstep node.
    cfg.audit_ranking = true;
    let audited = run_eval(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(audited.outcomes, scanned.outcomes);
    // The answers to the camera's standing observations at an episode's start are not
    // carried out, and the scan does not count them: world 4 scans alike after world 3's
    // episodes and alone (it did not, while the goal came before those observations).
    cfg.audit_ranking = false;
    cfg.world_seeds = 4..=4;
    let alone = run_eval(&cfg, |_, _, _| {}).unwrap().outcomes;
    assert_eq!(scanned.outcomes[2..], alone[..]);
}
