//! `plan8-sim`: the command line of plan8's simulated world. A thin shell over
//! `plan8_sim_host`; every subcommand's logic lives in the library.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use plan8_sim_host::dataset::{self, DatasetConfig};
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
    let mut renderer = Renderer::new(CameraConfig::with_resolution(
        a.camera.width,
        a.camera.height,
    ))?;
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
        camera: CameraConfig::with_resolution(a.camera.width, a.camera.height),
        threads: a.threads,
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
    let camera = CameraConfig::with_resolution(a.camera.width, a.camera.height);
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
