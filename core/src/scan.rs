//! Scanning in place for a goal that the camera cannot see.
//!
//! The latent cost ranks candidates by what their final frames show, so it can only steer
//! towards a goal whose view some candidate reaches. With the closed-loop search's 2-step
//! horizon none turns more than about 1 rad, and when the goal's heading differs from the
//! start's by 1.5 rad or more, every image cost fails about half the time (docs/results.md,
//! session 25: pixels and exact tokens alike reach 28 of 48 such episodes on oracle dynamics).
//!
//! A [`Scan`] decides, from the cost of each real observation against the goal (no world
//! model), whether to plan or to turn in place first. At a goal's first observation it starts a
//! scan when that cost is above [`ScanConfig::trigger_cost`], or when a goal locator
//! ([`crate::locate`]) puts the goal's heading more than [`ScanConfig::trigger_located_yaw_rad`]
//! from the robot's ([`Scan::step_located`]): a goal behind the robot whose view still looks
//! like the start's (docs/results.md, session 31). While scanning the robot turns
//! [`ScanConfig::step_rad`] a tick and remembers the heading of the lowest cost it saw. Once
//! that lowest cost is at or below [`ScanConfig::found_cost`] and the view got worse again
//! (past a local minimum), or after a full turn, it turns back to that heading and planning
//! starts there, from a history that holds only the current frame (as at an episode's start,
//! where the robot stood still). Headings are counted from the commanded turns: a robot that
//! turns in place as told ends where the scan thinks it is.
//!
//! The planner node ([`crate::node`]) runs one when its configuration asks for it; it has no
//! clock, no buffers and no I/O, so a host's evaluation can drive the same state machine.

use core::f32::consts::PI;

/// When to scan and how.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ScanConfig {
    /// A goal's first observation whose latent cost against the goal is above this starts a
    /// scan (the cost is the planner's: mean over tokens of the normalised code distance).
    pub trigger_cost: f32,
    /// A view at or below this cost is good enough: once one was seen and the cost rose again,
    /// the scan turns back to it instead of completing the full turn.
    pub found_cost: f32,
    /// Rotation per tick while scanning, radians (positive: counter-clockwise); within the
    /// robot's bounds (0.5 rad per step for plan8's robot).
    pub step_rad: f32,
    /// A goal's first observation also starts a scan when the goal locator puts the goal's
    /// heading more than this from the robot's (radians, on `|ψ|`); infinity: the cost alone
    /// decides, as it does for a caller without a locator.
    pub trigger_located_yaw_rad: f32,
    /// Whether the planner remembers where the locator put the goal at the goal's first
    /// observation (when a scan starts, or else at the goal's first plan) and heads for that
    /// position ([`crate::memory`]); false: the locator's reading of each view decides, as
    /// before session 33. Session 33 remembered only when a scan started.
    pub remember_goal: bool,
}

/// Headings closer than this to the remembered one count as reached, radians.
const RETURN_TOLERANCE_RAD: f32 = 0.05;

impl ScanConfig {
    /// The closed-loop planner's scan (docs/experiments/scan-in-place): start above a cost of
    /// 3.0 or where the locator puts the goal's heading more than 2.0 rad away, stop at a view
    /// of 0.9 or less, turn 0.5 rad a tick, and remember the goal from its first view. The
    /// thresholds were chosen on worlds 900000–900049 with the shipped 8-token code (the
    /// located-heading one in session 31).
    pub const fn closed_loop() -> Self {
        Self {
            trigger_cost: 3.0,
            found_cost: 0.9,
            step_rad: 0.5,
            trigger_located_yaw_rad: 2.0,
            remember_goal: true,
        }
    }

    /// True when the costs and the step are finite, the located-heading trigger is not NaN
    /// (infinity turns it off) and the step turns (is not 0) by less than half a turn.
    pub fn is_valid(&self) -> bool {
        self.trigger_cost.is_finite()
            && self.found_cost.is_finite()
            && !self.trigger_located_yaw_rad.is_nan()
            && self.step_rad.is_finite()
            && self.step_rad != 0.0
            && self.step_rad.abs() < PI
    }
}

/// What a scan says to do at an observation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ScanStep {
    /// Turn in place by this many radians this tick, instead of planning.
    Turn(f32),
    /// Plan. `restart_history`: the scan has just ended, and the frames of the turn should
    /// leave the history (keep only the current one, as at an episode's start).
    Plan {
        /// The scan ended at this observation.
        restart_history: bool,
    },
}

/// Where a scan stands.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// No observation of this goal judged yet.
    Start,
    /// Turning and watching: turned so far, the lowest cost seen, the turn where it was seen.
    Searching { turned: f32, best: f32, at: f32 },
    /// Turning back to `at`.
    Returning { turned: f32, at: f32 },
    /// Planning (no scan was needed, or it ended).
    Done,
}

/// The scan of one goal (see the module docs). [`Scan::reset`] at every new goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scan {
    cfg: ScanConfig,
    phase: Phase,
}

impl Scan {
    /// A scan that waits for a goal's first observation.
    pub const fn new(cfg: ScanConfig) -> Self {
        Self {
            cfg,
            phase: Phase::Start,
        }
    }

    /// Forgets the goal: the next observation is judged as a goal's first.
    pub fn reset(&mut self) {
        self.phase = Phase::Start;
    }

    /// True once the goal needs no more scanning (its first observation was in view, or the
    /// scan ended): every later [`Scan::step`] says plan, with no restart, whatever the cost,
    /// so a caller may skip computing it. False before the goal's first observation and while
    /// the scan turns.
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The configuration.
    pub fn config(&self) -> &ScanConfig {
        &self.cfg
    }

    /// True before the goal's first observation has been judged (after [`Scan::new`] or
    /// [`Scan::reset`]): the next [`Scan::step_located`] decides whether to scan.
    pub fn is_at_start(&self) -> bool {
        self.phase == Phase::Start
    }

    /// True when the next [`Scan::step_located`] would ask for the located heading: at a
    /// goal's first observation, with a finite [`ScanConfig::trigger_located_yaw_rad`].
    fn wants_located_yaw(&self) -> bool {
        self.phase == Phase::Start && self.cfg.trigger_located_yaw_rad.is_finite()
    }

    /// What to do at an observation whose latent cost against the goal is `cost`, without a
    /// locator: [`Scan::step_located`] with no located heading.
    pub fn step(&mut self, cost: f32) -> ScanStep {
        self.step_located(cost, || None)
    }

    /// What to do at an observation whose latent cost against the goal is `cost`, where
    /// `locate` says how many radians from the robot's heading a goal locator puts the goal's
    /// (`None`: no locator, or no answer). Call once per control tick, and carry out a
    /// [`ScanStep::Turn`] before the next observation. `locate` runs only at a goal's first
    /// observation and only with the located-heading trigger on, so a caller's locator runs at
    /// most once per goal. A cost or heading that is not finite never starts a scan, and such a
    /// cost never counts as the best view.
    pub fn step_located(&mut self, cost: f32, locate: impl FnOnce() -> Option<f32>) -> ScanStep {
        if self.phase == Phase::Start {
            let by_cost = cost.is_finite() && cost > self.cfg.trigger_cost;
            let located_yaw = if self.wants_located_yaw() {
                locate()
            } else {
                None
            };
            let by_heading = located_yaw.is_some_and(|y| {
                y.is_finite() && libm::fabsf(y) > self.cfg.trigger_located_yaw_rad
            });
            self.phase = if by_cost || by_heading {
                Phase::Searching {
                    turned: 0.0,
                    best: if cost.is_finite() {
                        cost
                    } else {
                        f32::INFINITY
                    },
                    at: 0.0,
                }
            } else {
                Phase::Done
            };
        }
        if let Phase::Searching {
            turned,
            mut best,
            mut at,
        } = self.phase
        {
            if cost < best {
                best = cost;
                at = turned;
            }
            let past_a_good_view = best <= self.cfg.found_cost && cost > best;
            let step = self.cfg.step_rad;
            if !past_a_good_view && (turned + step).abs() < 2.0 * PI {
                self.phase = Phase::Searching {
                    turned: turned + step,
                    best,
                    at,
                };
                return ScanStep::Turn(step);
            }
            self.phase = Phase::Returning { turned, at };
        }
        if let Phase::Returning { turned, at } = self.phase {
            let left = wrap(at - turned);
            if libm::fabsf(left) < RETURN_TOLERANCE_RAD {
                self.phase = Phase::Done;
                return ScanStep::Plan {
                    restart_history: true,
                };
            }
            // Not `f32::clamp`, which panics on a NaN bound (a step `is_valid` refuses).
            let limit = libm::fabsf(self.cfg.step_rad);
            let turn = if left > limit {
                limit
            } else if left < -limit {
                -limit
            } else {
                left
            };
            self.phase = Phase::Returning {
                turned: turned + turn,
                at,
            };
            return ScanStep::Turn(turn);
        }
        ScanStep::Plan {
            restart_history: false,
        }
    }
}

/// `a` wrapped into `[-π, π)`.
pub(crate) fn wrap(a: f32) -> f32 {
    let two_pi = 2.0 * PI;
    let r = libm::fmodf(a + PI, two_pi);
    (if r < 0.0 { r + two_pi } else { r }) - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(scan: &mut Scan, costs: &[f32]) -> std::vec::Vec<ScanStep> {
        costs.iter().map(|&c| scan.step(c)).collect()
    }

    #[test]
    fn a_goal_in_view_is_planned_for_at_once() {
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(
            run(&mut s, &[2.0, 5.0]),
            [ScanStep::Plan {
                restart_history: false
            }; 2]
        );
        assert!(s.is_done());
    }

    #[test]
    fn a_scan_stops_past_a_good_view_and_turns_back_to_it() {
        let mut s = Scan::new(ScanConfig::closed_loop());
        // Start badly, find 0.5 two turns on, see it get worse: back one step, then plan.
        let steps = run(&mut s, &[4.0, 3.5, 0.5, 1.5, 0.6]);
        assert_eq!(
            steps,
            [
                ScanStep::Turn(0.5),
                ScanStep::Turn(0.5),
                ScanStep::Turn(0.5),
                ScanStep::Turn(-0.5),
                ScanStep::Plan {
                    restart_history: true
                },
            ]
        );
        assert!(s.is_done());
        // Ended: plans from now on, and a new goal is judged anew.
        assert_eq!(
            s.step(9.0),
            ScanStep::Plan {
                restart_history: false
            }
        );
        s.reset();
        assert!(!s.is_done());
        assert_eq!(s.step(9.0), ScanStep::Turn(0.5));
        assert!(!s.is_done());
    }

    #[test]
    fn without_a_good_view_it_turns_once_round_and_back_to_the_best() {
        let mut s = Scan::new(ScanConfig::closed_loop());
        // The best view (1.2, above found_cost) is at 1.0 rad; every other one is 4.
        let mut costs = [4.0f32; 13];
        costs[2] = 1.2;
        let mut turned = 0.0f32;
        let mut ticks = 0;
        let mut cost_here = costs[0];
        loop {
            match s.step(cost_here) {
                ScanStep::Turn(t) => {
                    assert!(t.abs() <= 0.5 + 1e-6);
                    turned += t;
                }
                ScanStep::Plan { restart_history } => {
                    assert!(restart_history);
                    break;
                }
            }
            ticks += 1;
            assert!(ticks < 40, "the scan never ended");
            let k = (wrap(turned).rem_euclid(2.0 * PI) / 0.5).round() as usize % 13;
            cost_here = costs[k];
        }
        // Twelve turns of 0.5 rad (to 6 rad), then the short way on to 1 rad (2π + 1): 1.28 rad
        // in three turns.
        assert_eq!(ticks, 12 + 3);
        assert!((wrap(turned - 1.0)).abs() < 1e-4, "ended at {turned}");
    }

    #[test]
    fn a_located_heading_far_off_starts_a_scan_that_a_near_one_does_not() {
        let plan = ScanStep::Plan {
            restart_history: false,
        };
        // A view that looks near (cost 2 < 3) of a goal located 2.5 rad round, either way.
        for yaw in [2.5, -2.5] {
            let mut s = Scan::new(ScanConfig::closed_loop());
            assert!(s.wants_located_yaw());
            assert_eq!(s.step_located(2.0, || Some(yaw)), ScanStep::Turn(0.5));
            assert!(
                !s.wants_located_yaw(),
                "only the first observation reads it"
            );
        }
        // Within 2 rad, not finite, no locator, or the trigger off: the cost alone decides.
        for (yaw, trigger) in [
            (Some(1.9), 2.0),
            (Some(f32::NAN), 2.0),
            (None, 2.0),
            (Some(3.0), f32::INFINITY),
        ] {
            let mut s = Scan::new(ScanConfig {
                trigger_located_yaw_rad: trigger,
                ..ScanConfig::closed_loop()
            });
            assert_eq!(s.wants_located_yaw(), trigger.is_finite());
            assert_eq!(s.step_located(2.0, || yaw), plan, "{yaw:?} {trigger}");
            assert!(s.is_done());
        }
        // Once the goal is judged, the locator is not asked, and with the trigger off never.
        let asked = core::cell::Cell::new(0);
        let locate = |yaw: f32| {
            asked.set(asked.get() + 1);
            Some(yaw)
        };
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(s.step_located(0.5, || locate(0.1)), plan);
        assert_eq!(s.step_located(0.5, || locate(3.0)), plan);
        assert_eq!(asked.get(), 1);
        let mut s = Scan::new(ScanConfig {
            trigger_located_yaw_rad: f32::INFINITY,
            ..ScanConfig::closed_loop()
        });
        assert_eq!(s.step_located(0.5, || locate(3.0)), plan);
        assert_eq!(asked.get(), 1);
        // The start's own view counts: a good one (0.5 <= 0.9) that the next view is worse
        // than is turned back to.
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(s.step_located(0.5, || Some(3.0)), ScanStep::Turn(0.5));
        assert_eq!(s.step(2.0), ScanStep::Turn(-0.5));
        assert_eq!(
            s.step(0.5),
            ScanStep::Plan {
                restart_history: true
            }
        );
        // A heading-started scan whose start cost is not finite keeps looking for a view.
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(s.step_located(f32::NAN, || Some(3.0)), ScanStep::Turn(0.5));
        assert_eq!(s.step(0.5), ScanStep::Turn(0.5));
        assert_eq!(s.step(2.0), ScanStep::Turn(-0.5));
    }

    #[test]
    fn costs_that_are_not_finite_neither_start_a_scan_nor_count_as_views() {
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(
            s.step(f32::NAN),
            ScanStep::Plan {
                restart_history: false
            }
        );
        let mut s = Scan::new(ScanConfig::closed_loop());
        assert_eq!(s.step(5.0), ScanStep::Turn(0.5));
        assert_eq!(s.step(f32::NAN), ScanStep::Turn(0.5));
        assert_eq!(s.step(f32::INFINITY), ScanStep::Turn(0.5));
        assert!(!s.is_done());
    }

    #[test]
    fn configurations_that_cannot_scan_are_invalid() {
        assert!(ScanConfig::closed_loop().is_valid());
        assert!(
            ScanConfig {
                trigger_located_yaw_rad: f32::INFINITY,
                ..ScanConfig::closed_loop()
            }
            .is_valid()
        );
        for bad in [
            ScanConfig {
                step_rad: 0.0,
                ..ScanConfig::closed_loop()
            },
            ScanConfig {
                step_rad: 4.0,
                ..ScanConfig::closed_loop()
            },
            ScanConfig {
                trigger_cost: f32::NAN,
                ..ScanConfig::closed_loop()
            },
            ScanConfig {
                trigger_located_yaw_rad: f32::NAN,
                ..ScanConfig::closed_loop()
            },
        ] {
            assert!(!bad.is_valid(), "{bad:?}");
        }
    }

    #[test]
    fn a_scan_that_cannot_turn_never_panics() {
        for step_rad in [f32::NAN, f32::INFINITY, 0.0] {
            let mut s = Scan::new(ScanConfig {
                step_rad,
                ..ScanConfig::closed_loop()
            });
            for _ in 0..40 {
                let _ = s.step(5.0);
            }
        }
    }

    #[test]
    fn wrap_keeps_angles_in_range() {
        for a in [-7.0f32, -PI, -0.1, 0.0, 3.0, PI, 9.5] {
            let w = wrap(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
            assert!(libm::fabsf(libm::sinf(w) - libm::sinf(a)) < 1e-4);
        }
    }
}
