//! Smooth random exploration, the behaviour that records training trajectories (like the
//! RECON dataset's random exploration): cruising with slowly drifting curvature, turns on the
//! spot, stops, sideways drifts and short reversals, with a look-ahead that turns away before
//! obstacles. Commands are low-pass filtered so that consecutive actions are correlated.
//! One more mode, off in the default mix, moves as the closed-loop planner does
//! ([`Mode::Arc`]), so that a world model can be trained on the actions it is asked about
//! (session 22's such model planned no better: docs/results.md).

use plan8_core::{Action, ActionBounds, CemConfig};

use crate::robot::ROBOT_RADIUS_M;
use crate::world::Pose;
use crate::world::World;
use plan8_core::rng::SplitMix64;

/// What the explorer is currently doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Driving forward with a gently changing turn rate.
    Cruise,
    /// Turning (nearly) on the spot.
    Turn,
    /// Standing still.
    Stop,
    /// Drifting sideways while creeping forward.
    Strafe,
    /// Backing up.
    Reverse,
    /// Two to six steps of an action drawn as the closed-loop planner draws its candidates'
    /// first steps ([`CemConfig::closed_loop`]: the arc's whole displacement from its
    /// Gaussian, clamped to the bounds of its horizon, divided over the steps), unfiltered:
    /// forward, sideways and turning at once, mostly at the robot's bounds, which none of the
    /// other modes does.
    Arc,
}

/// How often the explorer picks each mode, in percent (they sum to 100). The default is the
/// mix that recorded the shipped models' training data; a dataset may ask for another (e.g.
/// more strafing) with `plan8-sim dataset --mode-mix`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModeMix {
    /// Percent of modes that are [`Mode::Cruise`].
    pub cruise: u8,
    /// Percent [`Mode::Turn`].
    pub turn: u8,
    /// Percent [`Mode::Stop`].
    pub stop: u8,
    /// Percent [`Mode::Strafe`].
    pub strafe: u8,
    /// Percent [`Mode::Reverse`].
    pub reverse: u8,
    /// Percent [`Mode::Arc`] (0 in the default mix).
    pub arc: u8,
}

impl Default for ModeMix {
    fn default() -> Self {
        Self {
            cruise: 55,
            turn: 20,
            stop: 10,
            strafe: 10,
            reverse: 5,
            arc: 0,
        }
    }
}

impl ModeMix {
    /// Whether this is the default mix.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The mode of a roll in `0..100`.
    fn mode_of(&self, roll: u64) -> Mode {
        let mut upper = 0u64;
        for (share, mode) in [
            (self.cruise, Mode::Cruise),
            (self.turn, Mode::Turn),
            (self.stop, Mode::Stop),
            (self.strafe, Mode::Strafe),
            (self.arc, Mode::Arc),
        ] {
            upper += u64::from(share);
            if roll < upper {
                return mode;
            }
        }
        Mode::Reverse
    }
}

impl std::fmt::Display for ModeMix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cruise={},turn={},stop={},strafe={},reverse={}",
            self.cruise, self.turn, self.stop, self.strafe, self.reverse
        )?;
        // Only when in use: the mixes of earlier datasets read as before.
        if self.arc > 0 {
            write!(f, ",arc={}", self.arc)?;
        }
        Ok(())
    }
}

impl std::str::FromStr for ModeMix {
    type Err = String;

    /// `cruise=45,turn=20,stop=5,strafe=25,reverse=5` (and `arc=N`): every mode named at
    /// most once, percentages summing to 100 (a mode left out gets 0).
    fn from_str(s: &str) -> Result<Self, String> {
        let mut mix = [None::<u8>; 6];
        let names = ["cruise", "turn", "stop", "strafe", "reverse", "arc"];
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| format!("mode mix `{part}`: expected MODE=PERCENT"))?;
            let i = names.iter().position(|n| *n == key.trim()).ok_or_else(|| {
                format!("mode mix: unknown mode `{key}` (cruise, turn, stop, strafe, reverse, arc)")
            })?;
            let v: u8 = value
                .trim()
                .parse()
                .map_err(|_| format!("mode mix: `{value}` for {key} is not a percentage 0..100"))?;
            if mix[i].replace(v).is_some() {
                return Err(format!("mode mix: {key} is given twice"));
            }
        }
        let [cruise, turn, stop, strafe, reverse, arc] = mix.map(|v| v.unwrap_or(0));
        let sum: u32 = [cruise, turn, stop, strafe, reverse, arc]
            .iter()
            .map(|&v| u32::from(v))
            .sum();
        if sum != 100 {
            return Err(format!(
                "mode mix `{s}`: the percentages sum to {sum}, not 100"
            ));
        }
        Ok(Self {
            cruise,
            turn,
            stop,
            strafe,
            reverse,
            arc,
        })
    }
}

/// A seeded random exploration policy.
#[derive(Clone, Debug)]
pub struct Explorer {
    rng: SplitMix64,
    mode: Mode,
    steps_left: u32,
    /// Target command of the current mode.
    target: Action,
    /// Last (filtered) command.
    last: Action,
    /// Turn rate of the current cruise, in radians per step.
    curvature: f32,
    /// How often each mode is picked.
    mix: ModeMix,
}

/// Weight of the new target in the low-pass filter of commands.
const SMOOTHING: f32 = 0.45;
/// Extra clearance the look-ahead wants around the robot, in metres.
const LOOKAHEAD_MARGIN_M: f32 = 0.15;

impl Explorer {
    /// An explorer with the default [`ModeMix`] whose choices are fully determined by `seed`.
    pub fn new(seed: u64) -> Explorer {
        Self::with_mix(seed, ModeMix::default())
    }

    /// An explorer picking its modes by `mix`, fully determined by `seed` and `mix`.
    pub fn with_mix(seed: u64, mix: ModeMix) -> Explorer {
        let mut e = Explorer {
            rng: SplitMix64::new(seed),
            mode: Mode::Stop,
            steps_left: 0,
            target: Action::STOP,
            last: Action::STOP,
            curvature: 0.0,
            mix,
        };
        e.enter(Mode::Cruise);
        e
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The next action for a robot at `pose` in `world`, inside [`ActionBounds::ROBOT`].
    pub fn next_action(&mut self, world: &World, pose: Pose) -> Action {
        if self.steps_left == 0 {
            let next = self.pick_mode();
            self.enter(next);
        }
        self.steps_left = self.steps_left.saturating_sub(1);

        if self.mode == Mode::Cruise {
            // Drift of the curvature, and a gentle pull away from things close ahead.
            // The curvature is a mean-reverting random walk, so cruising is mostly straight.
            let drift = self.rng.range_f32(-0.03, 0.03);
            self.curvature = (0.9 * self.curvature + drift).clamp(-0.12, 0.12);
            let ahead = pose.moved_by(Action::new(1.2, 0.0, 0.0));
            let pull = if world.clearance_m(ahead.x_m, ahead.y_m) < 1.0 {
                0.2 * self.open_side(world, pose)
            } else {
                0.0
            };
            self.target.dyaw_rad = self.curvature + pull;
        }

        let mut a = self.filtered(self.target);
        // Look ahead two steps of the same command; turn away if that would hit something.
        let ahead = pose.moved_by(a).moved_by(a);
        let r = ROBOT_RADIUS_M + LOOKAHEAD_MARGIN_M;
        if a.dx_m.abs() + a.dy_m.abs() > 1e-3 && !world.is_disk_free(ahead.x_m, ahead.y_m, r) {
            // Keep turning the way we already turn, so that a head-on wall cannot make the
            // explorer dither between left and right.
            let sign = if self.mode == Mode::Turn && self.target.dyaw_rad != 0.0 {
                self.target.dyaw_rad.signum()
            } else {
                self.open_side(world, pose)
            };
            self.enter(Mode::Turn);
            self.steps_left = self.steps_left.max(3);
            self.target = Action::new(0.0, 0.0, sign * self.rng.range_f32(0.3, 0.5));
            a = Action::new(0.0, 0.0, self.target.dyaw_rad);
            self.last = a;
        }
        ActionBounds::ROBOT.clamp(a)
    }

    /// +1 when there is more room to the left of `pose` than to its right, else -1 (ties go to
    /// the side the explorer last turned to).
    fn open_side(&self, world: &World, pose: Pose) -> f32 {
        let room = |angle: f32| {
            [0.6_f32, 1.2, 2.0]
                .iter()
                .map(|&d| {
                    let p = pose.moved_by(Action::new(d, 0.0, 0.0).rotated(angle));
                    world.clearance_m(p.x_m, p.y_m).min(d)
                })
                .sum::<f32>()
        };
        let left = room(0.7) + room(1.4);
        let right = room(-0.7) + room(-1.4);
        if left > right || (left == right && self.last.dyaw_rad >= 0.0) {
            1.0
        } else {
            -1.0
        }
    }

    fn filtered(&mut self, target: Action) -> Action {
        if self.mode == Mode::Arc {
            // As the planner commands: the drawn action itself.
            self.last = target;
            return target;
        }
        if self.mode == Mode::Stop {
            // Brake hard, then stand exactly still.
            let brake = |v: f32| if v.abs() < 0.05 { 0.0 } else { 0.3 * v };
            let a = Action::new(
                brake(self.last.dx_m),
                brake(self.last.dy_m),
                brake(self.last.dyaw_rad),
            );
            self.last = a;
            return a;
        }
        let mix = |old: f32, new: f32| old + SMOOTHING * (new - old);
        let noise = self.rng.range_f32(-0.02, 0.02);
        let a = Action::new(
            mix(self.last.dx_m, target.dx_m) + noise,
            mix(self.last.dy_m, target.dy_m),
            mix(self.last.dyaw_rad, target.dyaw_rad),
        );
        let a = ActionBounds::ROBOT.clamp(a);
        self.last = a;
        a
    }

    fn pick_mode(&mut self) -> Mode {
        let roll = self.rng.below(100);
        self.mix.mode_of(roll)
    }

    fn enter(&mut self, mode: Mode) {
        let rng = &mut self.rng;
        let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let (steps, target) = match mode {
            Mode::Cruise => {
                self.curvature = rng.range_f32(-0.08, 0.08);
                (
                    8 + rng.below(20) as u32,
                    Action::new(rng.range_f32(0.2, 0.45), 0.0, self.curvature),
                )
            }
            Mode::Turn => (
                2 + rng.below(6) as u32,
                Action::new(
                    rng.range_f32(0.0, 0.1),
                    0.0,
                    sign * rng.range_f32(0.25, 0.5),
                ),
            ),
            Mode::Stop => (2 + rng.below(5) as u32, Action::STOP),
            Mode::Strafe => (
                3 + rng.below(5) as u32,
                Action::new(
                    rng.range_f32(0.0, 0.15),
                    sign * rng.range_f32(0.08, 0.2),
                    0.0,
                ),
            ),
            Mode::Reverse => (
                2 + rng.below(3) as u32,
                Action::new(-rng.range_f32(0.1, 0.2), 0.0, 0.0),
            ),
            Mode::Arc => (2 + rng.below(5) as u32, planner_like_step(rng)),
        };
        self.mode = mode;
        self.steps_left = steps;
        self.target = target;
    }
}

/// Small helper: an action whose translation is turned by `angle_rad` (used for probing).
trait Rotated {
    fn rotated(self, angle_rad: f32) -> Action;
}

impl Rotated for Action {
    fn rotated(self, angle_rad: f32) -> Action {
        let (s, c) = (libm::sinf(angle_rad), libm::cosf(angle_rad));
        Action::new(
            c * self.dx_m - s * self.dy_m,
            s * self.dx_m + c * self.dy_m,
            self.dyaw_rad,
        )
    }
}

/// A first step as [`CemConfig::closed_loop`] draws it for an arc candidate (its mean, spread,
/// horizon and bounds): the whole displacement from the Gaussian, clamped to the horizon's
/// bounds, divided over the horizon's steps.
fn planner_like_step(rng: &mut SplitMix64) -> Action {
    let cfg = CemConfig::closed_loop(8);
    let h = cfg.horizon.max(1) as f32;
    let (m, sd) = (cfg.init_mean.to_array(), cfg.init_std.to_array());
    let (lo, hi) = (cfg.bounds.min.to_array(), cfg.bounds.max.to_array());
    let mut step = [0.0f32; 3];
    for c in 0..3 {
        let u = (m[c] + sd[c] * gaussian(rng)).clamp(lo[c] * h, hi[c] * h);
        step[c] = u / h;
    }
    Action::from_array(step)
}

/// A standard normal draw (Box–Muller, one of the pair).
fn gaussian(rng: &mut SplitMix64) -> f32 {
    let u1 = 1.0 - rng.unit_f32(); // in (0, 1]
    let u2 = rng.unit_f32();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Robot;

    #[test]
    fn exploration_moves_turns_stops_and_rarely_collides() {
        let world = World::generate(11);
        let mut robot = Robot::new(&world, world.spawn_pose(ROBOT_RADIUS_M).unwrap()).unwrap();
        let mut explorer = Explorer::new(5);
        let (mut collisions, mut stops, mut turns, mut path) = (0, 0, 0, 0.0);
        for _ in 0..2000 {
            let before = robot.pose();
            let a = explorer.next_action(&world, before);
            assert!(ActionBounds::ROBOT.contains(a));
            collisions += usize::from(robot.step(&world, a).collided);
            stops += usize::from(a.dx_m.abs() < 0.03 && a.dyaw_rad.abs() < 0.03);
            turns += usize::from(a.dyaw_rad.abs() > 0.25);
            let p = robot.pose();
            path += ((p.x_m - before.x_m).powi(2) + (p.y_m - before.y_m).powi(2)).sqrt();
        }
        assert!(path > 200.0, "path {path}");
        assert!(stops > 50 && turns > 100, "stops {stops} turns {turns}");
        assert!(collisions < 100, "{collisions} collisions");
    }

    #[test]
    fn the_default_mix_keeps_the_original_thresholds() {
        let mix = ModeMix::default();
        let modes: Vec<Mode> = [0, 54, 55, 74, 75, 84, 85, 94, 95, 99]
            .iter()
            .map(|&r| mix.mode_of(r))
            .collect();
        use Mode::*;
        assert_eq!(
            modes,
            [
                Cruise, Cruise, Turn, Turn, Stop, Stop, Strafe, Strafe, Reverse, Reverse
            ]
        );
        assert_eq!(mix.to_string().parse::<ModeMix>(), Ok(mix));
    }

    /// Of 2,000 steps explored in world 11 with `mix`, how many actions are `such`.
    fn count_actions(mix: ModeMix, such: impl Fn(Action) -> bool) -> usize {
        let world = World::generate(11);
        let mut robot = Robot::new(&world, world.spawn_pose(ROBOT_RADIUS_M).unwrap()).unwrap();
        let mut explorer = Explorer::with_mix(5, mix);
        (0..2000)
            .filter(|_| {
                let a = explorer.next_action(&world, robot.pose());
                assert!(ActionBounds::ROBOT.contains(a));
                robot.step(&world, a);
                such(a)
            })
            .count()
    }

    #[test]
    fn a_strafing_mix_strafes_more_and_bad_mixes_are_refused() {
        let strafing = |mix: ModeMix| count_actions(mix, |a| a.dy_m.abs() > 1e-6);
        let more: ModeMix = "cruise=45,turn=20,stop=5,strafe=25,reverse=5"
            .parse()
            .unwrap();
        assert!(strafing(more) > strafing(ModeMix::default()) * 3 / 2);
        for bad in [
            "cruise=50",
            "cruise=55,turn=20,stop=10,strafe=10,reverse=5,cruise=0",
            "walk=100",
            "cruise=x",
        ] {
            assert!(bad.parse::<ModeMix>().is_err(), "{bad} was accepted");
        }
    }

    #[test]
    fn the_arc_mode_moves_forward_sideways_and_turning_at_once_as_the_planner_does() {
        let mix: ModeMix = "cruise=20,turn=10,stop=5,strafe=5,reverse=5,arc=55"
            .parse()
            .unwrap();
        assert_eq!(mix.to_string().parse::<ModeMix>(), Ok(mix));
        assert_eq!(
            mix.to_string(),
            "cruise=20,turn=10,stop=5,strafe=5,reverse=5,arc=55"
        );
        let combined = |mix: ModeMix| {
            count_actions(mix, |a| {
                a.dx_m.abs() > 0.2 && a.dy_m.abs() > 0.1 && a.dyaw_rad.abs() > 0.2
            })
        };
        // None of the other modes combines the three; a planner's first steps mostly do.
        assert_eq!(combined(ModeMix::default()), 0);
        let n = combined(mix);
        assert!(n > 200, "{n} of 2000 steps");
        // The planner's draw, clamped per step to the robot's bounds, sits mostly on them.
        let mut rng = SplitMix64::new(3);
        let steps: Vec<Action> = (0..4000).map(|_| planner_like_step(&mut rng)).collect();
        let at_max_dx = steps.iter().filter(|a| a.dx_m >= 0.5 - 1e-6).count();
        assert!(
            (1700..2300).contains(&at_max_dx),
            "{at_max_dx} of 4000 at dx 0.5 m"
        );
        assert!(steps.iter().all(|a| ActionBounds::ROBOT.contains(*a)));
    }
}
