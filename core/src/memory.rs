//! Where the goal lies, read at the goal's first view and carried by dead reckoning.
//!
//! The goal locator ([`crate::locate`]) was trained on goals an explorer reached ahead of the
//! robot. After a scan ([`crate::scan`]) has turned the robot to the goal's heading, the goal
//! often lies beside or behind it (the explorer turned on its way there), and the view, which
//! matches the goal's, says little about the sideways offset: in the traces of worlds
//! 900000–900049, 950000–950049 and 960000–960049 without the memory (`plan8-sim eval
//! --no-goal-memory --trace FILE`, 8-step goals, read by `python -m plan8_models.traces`;
//! docs/results.md, session 33) the locator's position error at the first tick after a scan
//! had a median of 0.95 m, while its reading at the goal's first observation, before the
//! scan, carried through the scan's turns, was 0.50 m off; its heading was the better one
//! (0.13 against 0.44 rad).
//!
//! Close to the goal the views say little about the sideways offset either: in the traces of
//! the planner with the memory after scans only (session 33's), a robot that passed 0.6 m
//! beside its goal saw a view whose 8 tokens were the goal's own (latent cost 0), and the
//! locator put the goal 0.1 m ahead; its reading at the goal's first view, 2.4 m away, had the
//! side right. So the memory is set at the goal's first view in every episode (session 34:
//! 1,145 against 1,123 of 1,350 8-step episodes, 148 against 125 of 360 16-step ones).
//!
//! A [`GoalMemory`] holds that first reading in the robot's current frame: it is set when a
//! scan starts ([`GoalMemory::scan_turned`]), or at the goal's first plan when no scan came
//! first ([`GoalMemory::plan_goal`]; only a search with a goal prior reads the memory),
//! turned by every turn of the scan and moved by every action the robot is told to carry out
//! after it. [`GoalMemory::fused`] gives the goal the planner's prior heads for: the
//! remembered position with the fresh reading's heading, until the robot stands within
//! [`REACHED_M`] of that position; then the fresh readings decide for the rest of the goal. No
//! clock, no buffers: the planner node ([`crate::node`]) keeps one per goal.

use crate::action::Action;
use crate::scan::wrap;

/// Distance to the remembered position at which the memory empties, metres: half the closed
/// loop's success tolerance. Without it a wrong memory holds the robot where it put the goal
/// (16-step goals, session 33: 57 against 64 of 180 episodes without the memory; 67 with it).
pub const REACHED_M: f32 = 0.25;

/// The goal's pose in the robot frame, carried by the actions the robot was told to carry out
/// (see the module docs). Empty until [`GoalMemory::remember`], and after [`GoalMemory::reset`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GoalMemory {
    goal: Option<Action>,
    /// A reading was taken for this goal (it may have emptied since).
    read: bool,
}

impl GoalMemory {
    /// An empty memory.
    pub const fn new() -> Self {
        Self {
            goal: None,
            read: false,
        }
    }

    /// Forgets the goal and that it was read (a new goal).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Remembers `located`, the goal's pose in the robot's frame now (`dx_m`, `dy_m` and
    /// `dyaw_rad`, as [`crate::locate::GoalLocator::locate`] gives it). A reading that is not
    /// finite empties the memory.
    pub fn remember(&mut self, located: Action) {
        self.goal = located.is_finite().then_some(located);
        self.read = true;
    }

    /// The goal a plan about to be made heads for, from one reading of the newest view
    /// (`locate`): with `remember`, at the goal's first plan (no scan's first turn and no
    /// earlier plan read it, whether or not the memory has emptied since) the memory first
    /// remembers that reading (`None` leaves it empty); then, while it holds a goal, it gives
    /// [`GoalMemory::fused`] with the same reading. `locate` runs at most once, and not at all
    /// when the memory is empty and does not remember now.
    pub fn plan_goal(
        &mut self,
        remember: bool,
        locate: impl FnOnce() -> Option<Action>,
    ) -> Option<Action> {
        let first = remember && !self.read;
        if !first && self.goal.is_none() {
            return None;
        }
        let fresh = locate();
        if first {
            match fresh {
                Some(l) => self.remember(l),
                None => self.read = true,
            }
        }
        self.fused(fresh)
    }

    /// The remembered goal in the robot's frame now; `None` when empty.
    pub fn goal(&self) -> Option<Action> {
        self.goal
    }

    /// The robot carried out `a` (a displacement in its frame, as an [`Action`]): the goal is
    /// re-expressed in the frame the robot ends in. A non-finite `a` empties the memory.
    pub fn moved(&mut self, a: Action) {
        let Some(g) = self.goal else {
            return;
        };
        if !a.is_finite() {
            self.goal = None;
            return;
        }
        let (s, c) = (libm::sinf(a.dyaw_rad), libm::cosf(a.dyaw_rad));
        let (dx, dy) = (g.dx_m - a.dx_m, g.dy_m - a.dy_m);
        self.goal = Some(Action::new(
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap(g.dyaw_rad - a.dyaw_rad),
        ));
    }

    /// The scan turned the robot in place by `turn`. At the scan's first turn (`first`) the
    /// memory first remembers what `locate` reads at the goal's first view (`None` empties it);
    /// `locate` runs only then.
    pub fn scan_turned(
        &mut self,
        first: bool,
        locate: impl FnOnce() -> Option<Action>,
        turn: Action,
    ) {
        if first {
            match locate() {
                Some(l) => self.remember(l),
                None => self.reset(),
            }
        }
        self.moved(turn);
    }

    /// The goal the planner heads for: the remembered position with the heading of `fresh`
    /// (a locator's reading of the newest view, when it gave a finite one), else the
    /// remembered heading; `None` when the memory is empty. Once the robot stands within
    /// [`REACHED_M`] of the remembered position the memory has done its work (the goal was
    /// not there, or the episode would have ended): it empties, and the fresh readings decide.
    pub fn fused(&mut self, fresh: Option<Action>) -> Option<Action> {
        let g = self.goal?;
        if libm::hypotf(g.dx_m, g.dy_m) <= REACHED_M {
            self.goal = None;
            return None;
        }
        let yaw = match fresh {
            Some(f) if f.dyaw_rad.is_finite() => f.dyaw_rad,
            _ => g.dyaw_rad,
        };
        Some(Action::new(g.dx_m, g.dy_m, yaw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Action, b: Action) -> bool {
        (a.dx_m - b.dx_m).abs() < 1e-5
            && (a.dy_m - b.dy_m).abs() < 1e-5
            && (a.dyaw_rad - b.dyaw_rad).abs() < 1e-5
    }

    #[test]
    fn a_scans_first_turn_remembers_the_reading_and_later_turns_only_turn_it() {
        let turn = Action::new(0.0, 0.0, 0.5);
        let mut m = GoalMemory::new();
        m.scan_turned(true, || Some(Action::new(2.0, 0.0, 1.0)), turn);
        let after_one = m.goal().unwrap();
        assert!((after_one.dyaw_rad - 0.5).abs() < 1e-6, "{after_one:?}");
        m.scan_turned(false, || panic!("read only at the first turn"), turn);
        assert!(m.goal().unwrap().dyaw_rad.abs() < 1e-6);
        // A first turn without a reading empties the memory.
        m.scan_turned(true, || None, turn);
        assert_eq!(m.goal(), None);
    }

    #[test]
    fn the_first_plan_remembers_once_per_goal_and_not_over_a_scans_reading() {
        let mut m = GoalMemory::new();
        let first = Action::new(2.0, -0.8, 0.1);
        let reads = core::cell::Cell::new(0);
        let read = |a: Action| {
            let reads = &reads;
            move || {
                reads.set(reads.get() + 1);
                Some(a)
            }
        };
        assert_eq!(m.plan_goal(true, read(first)), Some(first));
        assert_eq!(m.goal(), Some(first));
        // Later plans keep the first position and take each reading's heading.
        let later = m.plan_goal(true, read(Action::new(1.0, 0.0, -0.4)));
        assert_eq!(later, Some(Action::new(2.0, -0.8, -0.4)));
        assert_eq!(m.goal(), Some(first));
        // Once it has emptied at the remembered position, it stays empty for this goal and
        // reads nothing more.
        m.moved(Action::new(2.0, -0.8, 0.0));
        assert_eq!(m.plan_goal(true, read(Action::new(1.0, 0.0, 0.0))), None);
        assert_eq!(
            m.plan_goal(true, || panic!("an empty memory does not read")),
            None
        );
        assert_eq!(m.goal(), None);
        assert_eq!(reads.get(), 3, "one reading a plan, none once empty");
        // A new goal reads again; a scan's reading comes first and stays.
        m.reset();
        m.scan_turned(true, || Some(Action::new(0.0, 1.5, 0.0)), Action::STOP);
        let after_scan = m.plan_goal(true, || Some(Action::new(1.0, 0.0, 0.2)));
        assert_eq!(after_scan, Some(Action::new(0.0, 1.5, 0.2)));
        // A first plan without a reading leaves the memory empty and does not read again.
        m.reset();
        assert_eq!(m.plan_goal(true, || None), None);
        assert_eq!(m.plan_goal(true, || panic!("read once")), None);
        // Without `remember` an empty memory stays empty and reads nothing.
        m.reset();
        assert_eq!(m.plan_goal(false, || panic!("not remembering")), None);
        assert_eq!(m.goal(), None);
    }

    #[test]
    fn a_turn_in_place_rotates_the_goal_the_other_way() {
        use core::f32::consts::FRAC_PI_2;
        let mut m = GoalMemory::new();
        m.remember(Action::new(2.0, 0.0, 0.0));
        // Turning a quarter left puts a goal that was ahead on the right.
        m.moved(Action::new(0.0, 0.0, FRAC_PI_2));
        assert!(close(m.goal().unwrap(), Action::new(0.0, -2.0, -FRAC_PI_2)));
    }

    #[test]
    fn moving_by_an_action_undoes_that_action() {
        let start = Action::new(1.2, -0.4, 0.9);
        for a in [
            Action::new(0.5, 0.1, -0.3),
            Action::new(-0.25, 0.25, 0.5),
            Action::new(0.0, 0.0, 0.0),
        ] {
            let mut m = GoalMemory::new();
            m.remember(start);
            m.moved(a);
            // Where the goal is from the new pose, composed back with the move, is the start.
            let back = a.then(m.goal().unwrap());
            assert!(close(back, start), "{a:?}: {back:?}");
        }
    }

    #[test]
    fn the_fused_goal_keeps_the_position_and_takes_the_fresh_heading() {
        let mut m = GoalMemory::new();
        assert_eq!(m.fused(Some(Action::new(1.0, 1.0, 1.0))), None);
        m.remember(Action::new(1.0, -0.5, 0.2));
        let fresh = Action::new(3.0, 3.0, -0.7);
        assert_eq!(m.fused(Some(fresh)), Some(Action::new(1.0, -0.5, -0.7)));
        assert_eq!(m.fused(None), Some(Action::new(1.0, -0.5, 0.2)));
        let nan = Action::new(0.0, 0.0, f32::NAN);
        assert_eq!(m.fused(Some(nan)), Some(Action::new(1.0, -0.5, 0.2)));
    }

    #[test]
    fn the_memory_empties_once_the_robot_stands_where_it_put_the_goal() {
        let mut m = GoalMemory::new();
        m.remember(Action::new(0.6, 0.0, 0.3));
        assert!(m.fused(None).is_some());
        m.moved(Action::new(0.4, 0.0, 0.0));
        // 0.2 m from the remembered position: the fresh readings decide from now on.
        assert_eq!(m.fused(Some(Action::new(1.0, 0.0, 0.0))), None);
        assert_eq!(m.goal(), None);
    }

    #[test]
    fn non_finite_readings_and_moves_empty_the_memory() {
        let mut m = GoalMemory::new();
        m.remember(Action::new(f32::NAN, 0.0, 0.0));
        assert_eq!(m.goal(), None);
        m.remember(Action::new(1.0, 0.0, 0.0));
        m.moved(Action::new(f32::INFINITY, 0.0, 0.0));
        assert_eq!(m.goal(), None);
        m.remember(Action::new(1.0, 0.0, 0.0));
        m.reset();
        assert_eq!(m.goal(), None);
        // An empty memory stays empty when moved.
        m.moved(Action::new(0.5, 0.0, 0.0));
        assert_eq!(m.goal(), None);
    }
}
