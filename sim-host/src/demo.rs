//! The demo: the planner (`plan8-planner`) as a second process, joined to a camera in this
//! process by a pty pair, runs closed-loop episodes in one world; progress goes to a writer,
//! and a picture (map, paths, goal image, last view) to a PNG.
//!
//! This is the deployment shape of plan8 on one machine: two processes that share nothing but
//! a serial line, the camera sending 16-byte token frames and the planner answering actions.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Child;

use plan8_firmware_host::link::Link;
use serialport::{SerialPort, TTYPort};

use crate::camera::{Camera, CameraLink, LoopOptions};
use crate::episode::EpisodeSpec;
use crate::error::{Result, SimError};
use crate::eval::Percentiles;
use crate::link::{LinkConfig, LinkFaults, LinkSim};
use crate::view::{self, EpisodeTrack, MapLayers, StripFrame};
use crate::{CameraConfig, Pose, Renderer, World};

/// What the demo runs.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    /// The world (a seed below [`crate::HELD_OUT_SEED_START`]).
    pub world_seed: u64,
    /// Episodes to run, at least 1.
    pub episodes: u32,
    /// Goal distance in steps of 0.25 s.
    pub goal_steps: u32,
    /// The camera's encoder.
    pub encoder: PathBuf,
    /// The world model the planner process loads.
    pub world_model: PathBuf,
    /// The `plan8-planner` binary.
    pub planner: PathBuf,
    /// Faults injected at the camera.
    pub link_faults: LinkFaults,
    /// Where the picture goes.
    pub out: PathBuf,
}

/// What the demo reached.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoSummary {
    /// Episodes that reached the goal.
    pub reached: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Peak resident memory of the planner process in kB, where `/proc` tells it.
    pub planner_peak_rss_kb: Option<u64>,
}

/// `plan8-planner` next to the running executable.
pub fn planner_next_to_this_binary() -> Result<PathBuf> {
    Ok(std::env::current_exe()
        .map_err(|e| SimError::io("the running executable", e))?
        .with_file_name("plan8-planner"))
}

/// Peak resident memory of process `pid` in kB (`VmHWM` of `/proc/PID/status`), if readable.
pub fn peak_rss_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The planner process on the slave side of a pty pair; killed when dropped.
struct PlannerProcess {
    child: Child,
    /// Held open for the planner's lifetime.
    _slave: TTYPort,
}

impl Drop for PlannerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `planner` on a fresh pty pair and returns it with the camera's end of the link.
fn spawn_planner(
    planner: &Path,
    world_model: &Path,
    log: &mut dyn Write,
) -> Result<(PlannerProcess, Link)> {
    if !planner.exists() {
        return Err(SimError::InvalidConfig(format!(
            "planner binary {} not found; build it with `cargo build --release -p plan8-firmware-host` or pass --planner",
            planner.display()
        )));
    }
    let (master, slave) =
        TTYPort::pair().map_err(|e| SimError::link_io("cannot create a pty pair", e.into()))?;
    let slave_path = slave
        .name()
        .ok_or_else(|| SimError::Link("the pty has no name".into()))?;
    say(
        log,
        format_args!(
            "camera ⇄ planner over pty {slave_path} at 115200 baud; planner: {}",
            planner.display()
        ),
    )?;
    let child = std::process::Command::new(planner)
        .args(["--link", &format!("pty:{slave_path}"), "--world-model"])
        .arg(world_model)
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
        )
        .spawn()
        .map_err(|e| SimError::link_io(format!("cannot start {}", planner.display()), e))?;
    let process = PlannerProcess {
        child,
        _slave: slave,
    };
    let reader = master
        .try_clone_native()
        .map_err(|e| SimError::link_io("cannot clone the pty", e.into()))?;
    Ok((
        process,
        Link::from_parts(Box::new(reader), Box::new(master)),
    ))
}

/// Writes one line of progress.
fn say(log: &mut dyn Write, line: std::fmt::Arguments<'_>) -> Result<()> {
    writeln!(log, "{line}").map_err(|e| SimError::io("the demo's output", e))
}

/// Runs the demo: handshake, `cfg.episodes` episodes with per-step progress on `log`, a
/// summary, and the picture at `cfg.out`.
pub fn run_demo(cfg: &DemoConfig, log: &mut dyn Write) -> Result<DemoSummary> {
    if cfg.world_seed >= crate::HELD_OUT_SEED_START {
        return Err(SimError::InvalidConfig(format!(
            "world seeds from {} up are reserved for the final held-out evaluation",
            crate::HELD_OUT_SEED_START
        )));
    }
    if cfg.episodes == 0 {
        return Err(SimError::InvalidConfig(
            "--episodes must be at least 1".into(),
        ));
    }
    let encoder = plan8_onnx::Encoder::load(&cfg.encoder)?;
    let (process, link) = spawn_planner(&cfg.planner, &cfg.world_model, log)?;
    let pid = process.child.id();
    let link_cfg = LinkConfig {
        faults: cfg.link_faults,
        ..LinkConfig::DEFAULT
    };
    let cam_link = CameraLink::new(
        link,
        Some(LinkSim::new(link_cfg, 1)?),
        Some(LinkSim::new(link_cfg, 2)?),
        true,
        None,
    );
    let world = World::generate(cfg.world_seed);
    let renderer = Renderer::new(CameraConfig::default())?;
    let mut camera = Camera::new(
        world.clone(),
        renderer,
        encoder,
        cam_link,
        LoopOptions::default(),
    );
    camera.handshake()?;
    say(
        log,
        format_args!("handshake done (tokenizer and world model agree)"),
    )?;
    let mut outcomes = Vec::new();
    for e in 0..cfg.episodes {
        let spec = EpisodeSpec::new(&world, e, cfg.goal_steps)?;
        say(
            log,
            format_args!(
                "episode {}: start ({:.2}, {:.2}) goal ({:.2}, {:.2}) {} steps away",
                e + 1,
                spec.start.x_m,
                spec.start.y_m,
                spec.goal.x_m,
                spec.goal.y_m,
                cfg.goal_steps
            ),
        )?;
        let mut progress = Ok(());
        let out = camera.run_episode(spec, |step, pose, reply| {
            let what = match reply {
                Some(r) => format!("{:?} cost {:.3}", r.status, r.cost),
                None => "no reply".to_string(),
            };
            let d = crate::episode::position_error_m(pose, spec.goal);
            if progress.is_ok() {
                progress = say(
                    log,
                    format_args!(
                        "  step {step:2}: at ({:.2}, {:.2}) {:.2} m from goal, {what}",
                        pose.x_m, pose.y_m, d
                    ),
                );
            }
        })?;
        progress?;
        say(
            log,
            format_args!(
                "  -> {} in {} steps, {:.2} m / {:.2} rad from the goal",
                if out.success { "reached" } else { "missed" },
                out.steps,
                out.position_error_m,
                out.yaw_error_rad
            ),
        )?;
        outcomes.push(out);
    }
    let s = camera.stats();
    let reply: Vec<f64> = outcomes
        .iter()
        .flat_map(|o| o.reply_ms.iter().copied())
        .collect();
    let lat = Percentiles::of(&reply);
    let reached = outcomes.iter().filter(|o| o.success).count();
    let rss = peak_rss_kb(pid);
    say(
        log,
        format_args!(
            "summary: {reached}/{} episodes reached the goal",
            outcomes.len()
        ),
    )?;
    say(
        log,
        format_args!(
            "  mean final distance {:.2} m",
            outcomes.iter().map(|o| o.position_error_m).sum::<f32>() / outcomes.len().max(1) as f32
        ),
    )?;
    say(
        log,
        format_args!(
            "  observation → action latency median {:.1} ms, p95 {:.1} ms ({} plans)",
            lat.median, lat.p95, lat.n
        ),
    )?;
    say(
        log,
        format_args!(
            "  wire: {:.1} bytes per observation frame (max {}), {} frames sent, {} rejected by the planner, {} rejected here",
            s.observation_bytes as f64 / s.observations_sent.max(1) as f64,
            s.max_observation_frame_bytes,
            s.frames_sent,
            s.frames_rejected_by_planner,
            s.frames_rejected
        ),
    )?;
    if let Some(kb) = rss {
        say(
            log,
            format_args!("  planner process peak RSS {:.1} MB", kb as f64 / 1024.0),
        )?;
    }
    draw_picture(cfg, &world, &outcomes, reached)?;
    say(
        log,
        format_args!(
            "wrote {} (map: executed paths in blue, goal rings in red, earlier episodes numbered E1, E2, ... at their start; frames of the last episode: 1 = goal image, 2 = last camera image)",
            cfg.out.display()
        ),
    )?;
    drop(process);
    Ok(DemoSummary {
        reached,
        episodes: outcomes.len(),
        planner_peak_rss_kb: rss,
    })
}

/// The map with every episode's path (the earlier ones numbered E1, E2, ...), the last
/// episode's goal image and its last view.
fn draw_picture(
    cfg: &DemoConfig,
    world: &World,
    outcomes: &[crate::camera::EpisodeOutcome],
    reached: usize,
) -> Result<()> {
    let Some((last, earlier)) = outcomes.split_last() else {
        return Err(SimError::InvalidConfig(
            "--episodes must be at least 1".into(),
        ));
    };
    let executed: Vec<Pose> = last.executed.clone();
    let earlier: Vec<EpisodeTrack<'_>> = earlier
        .iter()
        .map(|o| EpisodeTrack {
            executed: &o.executed,
            start: o.spec.start,
            goal: o.spec.goal,
        })
        .collect();
    let mut r = Renderer::new(CameraConfig::default())?;
    let goal_img = r.render(world, last.spec.goal)?;
    let last_img = r.render(world, last.final_pose)?;
    let layers = MapLayers {
        ground_truth: None,
        planned: None,
        executed: Some(&executed),
        start: Some(last.spec.start),
        goal: Some(last.spec.goal),
        title: Some(format!(
            "plan8 demo: world {}, {reached}/{} reached",
            cfg.world_seed,
            outcomes.len()
        )),
        episodes: &earlier,
    };
    let strip = [
        StripFrame {
            frame: &goal_img,
            pose: Some(last.spec.goal),
        },
        StripFrame {
            frame: &last_img,
            pose: Some(last.final_pose),
        },
    ];
    view::draw_view(world, &layers, &strip)?.write_png(&cfg.out)
}
