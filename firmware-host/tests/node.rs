//! The planner node's state machine, driven by a scripted camera over an in-memory link, with
//! the analytic world model and a clock the test moves by hand.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_tests::ManualClock;
use plan8_tests::camera::*;
use plan8_tests::profiles::{TestNode, test_node};

use std::cell::Cell;
use std::rc::Rc;

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::maskgit::RolloutScratch;
use plan8_core::wire::{self, FaultCode, Goal, Message, Observation, PlanStatus, Role, Tokens};
use plan8_core::{CemConfig, Fsq, HeadKind, TokenFrame, selftest};
use plan8_firmware_host::{LinkState, NodeConfig};

type Node = TestNode<AnalyticWorldModel<8, 4, 48>, ManualClock>;

fn node() -> (Node, Rc<Cell<u64>>) {
    node_with(|_| {})
}

/// A node whose configuration `edit` adjusts.
fn node_with(edit: impl FnOnce(&mut NodeConfig)) -> (Node, Rc<Cell<u64>>) {
    let fsq = Fsq::default_levels();
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    edit(&mut cfg);
    let time = Rc::new(Cell::new(1_000_000));
    let cem = CemConfig {
        population: 16,
        ..CemConfig::nwm(8)
    };
    (test_node(cfg, cem, &time), time)
}

/// Sends `m` to the node and returns what it answered.
fn exchange<M: plan8_core::WorldModel>(
    n: &mut TestNode<M, ManualClock>,
    m: &Message,
) -> Vec<Message> {
    let mut out = Vec::new();
    n.on_bytes(&frame(m), &mut out).unwrap();
    decode(&out)
}

fn ready_node() -> (Node, Rc<Cell<u64>>) {
    ready(node())
}

fn ready<M: plan8_core::WorldModel>(
    (mut n, t): (TestNode<M, ManualClock>, Rc<Cell<u64>>),
) -> (TestNode<M, ManualClock>, Rc<Cell<u64>>) {
    let mut out = Vec::new();
    n.start(&mut out).unwrap();
    let replies = exchange(&mut n, &camera_hello(8, TOKENIZER));
    assert!(
        matches!(&replies[..], [Message::Hello(h)] if h.role == Role::Planner && h.tokenizer_id == TOKENIZER)
    );
    assert_eq!(n.state(), LinkState::Ready);
    (n, t)
}

/// Sets goal `id` of `tokens`; the node acknowledges it by echoing it back.
fn set_goal<M: plan8_core::WorldModel>(
    n: &mut TestNode<M, ManualClock>,
    id: u16,
    tokens: [u16; 8],
) {
    let goal = Message::Goal(Goal {
        goal_id: id,
        tokens: Tokens::T8(TokenFrame::new(tokens)),
    });
    assert_eq!(exchange(n, &goal), vec![goal]);
}

fn action(m: &[Message]) -> (u16, PlanStatus, usize) {
    match m {
        [Message::Action(a)] => (a.answers_seq, a.status, a.actions.len()),
        other => panic!("expected one Action, got {other:?}"),
    }
}

#[test]
fn handshake_then_history_fills_then_every_observation_is_planned() {
    let (mut n, t) = ready_node();
    let start = selftest::start_frame(&Fsq::default_levels());
    assert_eq!(
        action(&exchange(&mut n, &obs(1, start))),
        (1, PlanStatus::NoGoal, 0)
    );
    let goal = Message::Goal(Goal {
        goal_id: 9,
        tokens: Tokens::T8(TokenFrame::new(start)),
    });
    assert_eq!(
        exchange(&mut n, &goal),
        vec![goal],
        "the goal is echoed back"
    );
    // The first observation counted too: three more fill the window of four.
    assert_eq!(
        action(&exchange(&mut n, &obs(2, start))),
        (2, PlanStatus::HistoryFilling, 0)
    );
    assert_eq!(
        action(&exchange(&mut n, &obs(3, start))),
        (3, PlanStatus::HistoryFilling, 0)
    );
    t.set(t.get() + 250_000);
    let (seq, status, steps) = action(&exchange(&mut n, &obs(4, start)));
    assert_eq!((seq, status, steps), (4, PlanStatus::Planned, 8));
    assert_eq!(n.stats().plans, 1);
    assert_eq!(n.history_len(), 4);
}

#[test]
fn mismatched_handshakes_are_refused_with_the_fault_that_names_them() {
    let (mut n, _) = node();
    let wrong_id = exchange(&mut n, &camera_hello(8, TOKENIZER ^ 1));
    assert!(matches!(&wrong_id[..], [Message::Fault(f)] if f.code == FaultCode::TokenizerId));
    let wrong_n = exchange(&mut n, &camera_hello(16, TOKENIZER));
    assert!(
        matches!(&wrong_n[..], [Message::Fault(f)] if f.code == FaultCode::TokenCount && f.detail == 16)
    );
    let mut other_levels = camera_hello(8, TOKENIZER);
    if let Message::Hello(h) = &mut other_levels {
        h.levels.pop();
    }
    assert!(
        matches!(&exchange(&mut n, &other_levels)[..], [Message::Fault(f)] if f.code == FaultCode::Levels)
    );
    let mut old = camera_hello(8, TOKENIZER);
    if let Message::Hello(h) = &mut old {
        h.protocol_version = 0;
    }
    assert!(
        matches!(&exchange(&mut n, &old)[..], [Message::Fault(f)] if f.code == FaultCode::ProtocolVersion)
    );
    assert_eq!(n.state(), LinkState::AwaitingHello);
    // Before a valid handshake, observations are refused.
    let refused = exchange(&mut n, &obs(1, [0; 8]));
    assert!(matches!(&refused[..], [Message::Fault(f)] if f.code == FaultCode::Unexpected));
    assert_eq!(n.history_len(), 0);
}

#[test]
fn out_of_range_and_wrong_count_tokens_are_refused_and_not_kept() {
    let (mut n, _) = ready_node();
    let bad = exchange(&mut n, &obs(1, [64_000, 0, 0, 0, 0, 0, 0, 0]));
    assert!(
        matches!(&bad[..], [Message::Fault(f)] if f.code == FaultCode::TokenOutOfRange && f.detail == 64_000)
    );
    let sixteen = Message::Observation(Observation {
        seq: 2,
        timestamp_ms: 0,
        tokens: Tokens::T16(TokenFrame::new([0; 16])),
    });
    assert!(
        matches!(&exchange(&mut n, &sixteen)[..], [Message::Fault(f)] if f.code == FaultCode::TokenCount)
    );
    assert_eq!(n.history_len(), 0);
    assert_eq!(n.stats().observations, 0);
}

/// Goes quiet for 1.2 s while heartbeats keep the link up; returns the (seq, status) of the
/// actions the node sent meanwhile.
fn quiet_for_1_2_s(n: &mut Node, t: &Cell<u64>) -> Vec<(u16, PlanStatus)> {
    t.set(t.get() + 1_200_000);
    let mut out = Vec::new();
    n.on_bytes(
        &frame(&Message::Heartbeat(wire::Heartbeat { uptime_ms: 5 })),
        &mut out,
    )
    .unwrap();
    n.poll(&mut out).unwrap();
    n.poll(&mut out).unwrap();
    decode(&out)
        .into_iter()
        .filter_map(|m| {
            if let Message::Action(a) = m {
                Some((a.answers_seq, a.status))
            } else {
                None
            }
        })
        .collect()
}

#[test]
fn stale_observations_give_one_safe_stop_and_the_next_fresh_one_is_planned() {
    let (mut n, t) = ready_node();
    let start = selftest::start_frame(&Fsq::default_levels());
    set_goal(&mut n, 1, start);
    for s in 1..=3 {
        exchange(&mut n, &obs(s, start));
    }
    // Observation 3 was answered HistoryFilling, not Planned: when it goes stale, one stop.
    assert_eq!(
        quiet_for_1_2_s(&mut n, &t),
        vec![(3, PlanStatus::StaleObservation)],
        "exactly one safe stop"
    );
    assert_eq!(
        n.history_len(),
        3,
        "the robot stood still: its history is kept"
    );
    // The next fresh observation is planned for at once.
    assert_eq!(
        action(&exchange(&mut n, &obs(4, start))).1,
        PlanStatus::Planned
    );
    assert_eq!(n.stats().plans, 1);
    // A plan answered while fresh is never revoked by a stale stop for the same observation.
    assert_eq!(quiet_for_1_2_s(&mut n, &t), vec![]);
}

#[test]
fn silence_past_the_link_timeout_drops_the_handshake_and_the_node_greets_again() {
    let (mut n, t) = ready_node();
    exchange(&mut n, &obs(1, [5; 8]));
    t.set(t.get() + 3_100_000);
    let mut out = Vec::new();
    n.poll(&mut out).unwrap();
    assert_eq!(n.state(), LinkState::AwaitingHello);
    assert_eq!(n.stats().link_downs, 1);
    assert_eq!(n.history_len(), 0);
    assert!(
        decode(&out).iter().any(|m| matches!(m, Message::Hello(_))),
        "greets again"
    );
    // The camera comes back.
    let back = exchange(&mut n, &camera_hello(8, TOKENIZER));
    assert!(matches!(&back[..], [Message::Hello(_)]));
    assert_eq!(n.state(), LinkState::Ready);
}

#[test]
fn corrupt_bytes_are_counted_and_the_next_good_frame_is_handled() {
    let (mut n, _) = ready_node();
    let mut out = Vec::new();
    let mut bytes = vec![0x13, 0x37, 0xff, 0x00, 0x42, 0x00];
    let mut good = frame(&obs(1, [5; 8]));
    let mut flipped = good.clone();
    flipped[3] ^= 0x10;
    bytes.append(&mut flipped);
    bytes.append(&mut good);
    n.on_bytes(&bytes, &mut out).unwrap();
    assert_eq!(n.stats().frames_rejected(), 3);
    assert_eq!(n.stats().observations, 1);
    assert_eq!(action(&decode(&out)).0, 1);
}

#[test]
fn heartbeats_are_sent_on_their_period_once_ready() {
    let (mut n, t) = ready_node();
    let mut out = Vec::new();
    n.poll(&mut out).unwrap();
    assert!(decode(&out).is_empty());
    t.set(t.get() + 600_000);
    n.poll(&mut out).unwrap();
    assert!(matches!(&decode(&out)[..], [Message::Heartbeat(_)]));
}

#[test]
fn a_model_that_does_not_fit_the_node_is_refused_at_construction() {
    let fsq = Fsq::default_levels();
    let t = ManualClock(Rc::new(Cell::new(0)));
    let joint = AnalyticWorldModel::<8, 4, 48>::new(fsq, HeadKind::Joint, 4.0);
    let r = Node::new(
        NodeConfig::new(fsq, 1),
        CemConfig {
            population: 16,
            ..CemConfig::nwm(8)
        },
        joint,
        RolloutScratch::boxed(),
        t,
    );
    let err = r.err().unwrap();
    assert_eq!(
        err.to_string(),
        "world model logits per token: the node needs 39, the model has 64000"
    );
}

#[test]
fn a_retransmitted_observation_gets_the_same_reply_and_does_not_enter_the_history_again() {
    let (mut n, t) = ready_node();
    let f = Fsq::default_levels();
    let start = selftest::start_frame(&f);
    set_goal(&mut n, 3, start);
    let first = exchange(&mut n, &obs(1, start));
    assert_eq!(action(&first), (1, PlanStatus::HistoryFilling, 0));
    // The camera lost the reply and sends observation 1 again: same answer, history unchanged.
    assert_eq!(exchange(&mut n, &obs(1, start)), first);
    assert_eq!(n.history_len(), 1);
    assert_eq!(n.stats().observations, 1);
    for s in 2..=4 {
        exchange(&mut n, &obs(s, start));
    }
    assert_eq!(n.stats().plans, 1);
    let planned = exchange(&mut n, &obs(4, start));
    assert_eq!(action(&planned), (4, PlanStatus::Planned, 8));
    // A plan is resent, not made again; no stale stop follows a plan answered while fresh,
    // and a later retransmission still gets the plan.
    assert_eq!(n.stats().plans, 1);
    assert_eq!(n.stats().replays, 2);
    t.set(t.get() + 1_500_000);
    let mut out = Vec::new();
    n.poll(&mut out).unwrap();
    assert!(
        !decode(&out)
            .iter()
            .any(|m| matches!(m, Message::Action(a) if a.status == PlanStatus::StaleObservation))
    );
    assert_eq!(exchange(&mut n, &obs(4, start)), planned);
    // A new sequence number is a new frame: it enters the history and is planned for.
    assert_eq!(
        action(&exchange(&mut n, &obs(5, start))).1,
        PlanStatus::Planned
    );
    assert_eq!(n.stats().plans, 2);
    assert_eq!(n.stats().observations, 5);
    // The goal changes (the camera resent a Goal that was lost): a retransmission of
    // observation 5 is planned anew, for the new goal, from the same history.
    set_goal(&mut n, 4, start);
    let again = exchange(&mut n, &obs(5, start));
    assert!(
        matches!(&again[..], [Message::Action(a)] if a.answers_seq == 5 && a.goal_id == 4 && a.status == PlanStatus::Planned),
        "{again:?}"
    );
    assert_eq!(n.stats().plans, 3);
    assert_eq!(n.stats().observations, 5);
    assert_eq!(n.history_len(), 4);
}

#[test]
fn reply_steps_bounds_the_actions_in_each_reply() {
    let (mut n, _) = ready(node_with(|c| c.reply_steps = 1));
    let start = selftest::start_frame(&Fsq::default_levels());
    set_goal(&mut n, 1, start);
    for s in 1..=3 {
        exchange(&mut n, &obs(s, start));
    }
    assert_eq!(
        action(&exchange(&mut n, &obs(4, start))),
        (4, PlanStatus::Planned, 1)
    );
}

#[test]
fn an_observation_behind_the_last_is_dropped_until_the_camera_greets_again() {
    let (mut n, _) = ready_node();
    let start = selftest::start_frame(&Fsq::default_levels());
    set_goal(&mut n, 1, start);
    for s in [65_534, 65_535, 0, 1] {
        exchange(&mut n, &obs(s, start));
    }
    assert_eq!(n.stats().observations, 4, "the numbering wraps");
    // A duplicate of 0 that the link delayed past 1: no reply, not in the history.
    assert!(exchange(&mut n, &obs(0, start)).is_empty());
    assert_eq!(n.stats().observations, 4);
    assert_eq!(n.stats().old_observations, 1);
    // A restarted camera greets and counts from 1 again: its frames are taken.
    exchange(&mut n, &camera_hello(8, TOKENIZER));
    assert_eq!(
        action(&exchange(&mut n, &obs(1, start))).1,
        PlanStatus::Planned
    );
    assert_eq!(n.stats().observations, 5);
}

/// The node's answer to a `StatsRequest`.
fn stats_over_the_wire(n: &mut Node) -> wire::NodeStats {
    match &exchange(n, &Message::StatsRequest)[..] {
        [Message::Stats(s)] => *s,
        other => panic!("expected one Stats, got {other:?}"),
    }
}

/// A frame whose CRC matches but whose payload is not a message (variant index 200).
fn malformed_frame() -> Vec<u8> {
    let payload = [200u8, 1, 2];
    let mut raw = payload.to_vec();
    raw.extend_from_slice(&wire::FRAME_CRC.checksum(&payload).to_le_bytes());
    let mut out = vec![0u8; raw.len() + 2];
    let n = cobs::encode(&raw, &mut out);
    out.truncate(n);
    out.push(0);
    out
}

#[test]
fn counters_are_readable_over_the_wire_before_and_after_the_handshake() {
    let (mut n, t) = node();
    // Before the handshake: the request itself is the one valid frame so far.
    let s = stats_over_the_wire(&mut n);
    assert_eq!(s, *n.stats());
    assert_eq!((s.frames_ok, s.crc_failures, s.decode_failures), (1, 0, 0));
    let (mut n, t) = ready((n, t));
    // One CRC failure, one frame that passes its CRC but is no message, one valid observation.
    let mut flipped = frame(&obs(1, [5; 8]));
    flipped[3] ^= 0x10;
    let mut bytes = flipped;
    bytes.extend(malformed_frame());
    bytes.extend(frame(&obs(1, [5; 8])));
    let mut out = Vec::new();
    n.on_bytes(&bytes, &mut out).unwrap();
    let s = stats_over_the_wire(&mut n);
    assert_eq!((s.crc_failures, s.decode_failures), (1, 1), "{s:?}");
    assert_eq!(s.frames_rejected(), 2);
    assert_eq!(s.observations, 1);
    assert_eq!(s.stops, 1, "no goal yet: one stop");
    // Silence past the link timeout: one timeout, one link down; a caller-reported down
    // counts as a link down but not as a timeout.
    t.set(t.get() + 3_100_000);
    n.poll(&mut Vec::new()).unwrap();
    n.on_link_down();
    let s = stats_over_the_wire(&mut n);
    assert_eq!((s.link_timeouts, s.link_downs), (1, 2), "{s:?}");
    assert_eq!(
        n.state(),
        LinkState::AwaitingHello,
        "the request does not greet"
    );
}

#[test]
fn stale_stops_and_faults_are_counted() {
    let (mut n, t) = ready_node();
    set_goal(&mut n, 1, [5; 8]);
    for s in 1..=4 {
        exchange(&mut n, &obs(s, [5; 8]));
    }
    // Observation 4 was answered Planned: no stale stop follows it.
    assert_eq!(quiet_for_1_2_s(&mut n, &t), vec![]);
    exchange(&mut n, &goal(2, [64_000; 8]));
    let s = stats_over_the_wire(&mut n);
    assert_eq!(s.goals, 1);
    assert_eq!(s.faults_sent, 1, "the out-of-range goal was refused: {s:?}");
    assert_eq!((s.plans, s.stale_stops), (1, 0), "{s:?}");
    // The camera drops the session (history forgotten), greets again; its first observation
    // is answered HistoryFilling and then goes stale.
    exchange(
        &mut n,
        &Message::Fault(wire::Fault {
            code: FaultCode::Unexpected,
            detail: 0,
        }),
    );
    exchange(&mut n, &camera_hello(8, TOKENIZER));
    assert_eq!(
        action(&exchange(&mut n, &obs(1, [5; 8]))).1,
        PlanStatus::HistoryFilling
    );
    assert_eq!(
        quiet_for_1_2_s(&mut n, &t),
        vec![(1, PlanStatus::StaleObservation)]
    );
    let s = stats_over_the_wire(&mut n);
    assert_eq!(
        (s.stale_stops, s.session_drops, s.faults_sent),
        (1, 1, 2),
        "{s:?}"
    );
}

/// The one action of a scan's turn: (answered seq, yaw in radians, cost in the reply).
fn turn(m: &[Message]) -> (u16, f32, f32) {
    match m {
        [Message::Action(a)] if a.status == PlanStatus::Planned && a.actions.len() == 1 => {
            let t = a.actions[0];
            assert_eq!((t.dx_m, t.dy_m), (0.0, 0.0), "a scan turns in place: {t:?}");
            (a.answers_seq, t.dyaw_rad, a.cost)
        }
        other => panic!("expected one turn in place, got {other:?}"),
    }
}

#[test]
fn a_far_goal_is_scanned_for_by_turns_in_place_and_planned_for_from_the_best_view() {
    use plan8_core::LatentCost;
    use plan8_core::scan::ScanConfig;
    let fsq = Fsq::default_levels();
    let (near, far) = ([5u16; 8], [40_000u16; 8]);
    let far_cost = LatentCost::L1.frame_distance(&fsq, &far, &near).unwrap();
    assert!(far_cost > 1.0, "{far_cost}");
    let (mut n, _) = ready(node_with(|c| {
        c.scan = Some(ScanConfig {
            trigger_cost: 1.0,
            found_cost: 0.5,
            step_rad: 0.5,
            trigger_located_yaw_rad: f32::INFINITY,
            remember_goal: true,
        })
    }));
    set_goal(&mut n, 1, near);
    for s in 1..=3 {
        assert_eq!(
            action(&exchange(&mut n, &obs(s, far))).1,
            PlanStatus::HistoryFilling
        );
    }
    // The first view is far: turn. Then again; then the goal's view (cost 0): keep turning
    // until the view gets worse, turn back one step to it, and plan from there.
    assert_eq!(turn(&exchange(&mut n, &obs(4, far))), (4, 0.5, far_cost));
    assert_eq!(turn(&exchange(&mut n, &obs(5, far))), (5, 0.5, far_cost));
    assert_eq!(turn(&exchange(&mut n, &obs(6, near))), (6, 0.5, 0.0));
    // A retransmission gets the same turn back, and the scan does not move on.
    assert_eq!(turn(&exchange(&mut n, &obs(6, near))), (6, 0.5, 0.0));
    assert_eq!(n.stats().replays, 1);
    assert_eq!(turn(&exchange(&mut n, &obs(7, far))), (7, -0.5, far_cost));
    assert_eq!(n.stats().plans, 0, "a scan's turns are not plans");
    assert_eq!(
        action(&exchange(&mut n, &obs(8, near))),
        (8, PlanStatus::Planned, 8)
    );
    assert_eq!(n.stats().plans, 1);
    // Planned on from then on, whatever the view.
    assert_eq!(
        action(&exchange(&mut n, &obs(9, far))),
        (9, PlanStatus::Planned, 8)
    );
    // A new goal is judged anew; the same goal resent is not.
    set_goal(&mut n, 1, near);
    assert_eq!(action(&exchange(&mut n, &obs(10, far))).2, 8);
    set_goal(&mut n, 2, near);
    assert_eq!(turn(&exchange(&mut n, &obs(11, far))), (11, 0.5, far_cost));
}

/// The analytic world model with a goal locator that gives `readings` in turn (the last one
/// from then on) and counts how often it is asked.
struct LocatedAt {
    inner: plan8_core::analytic::AnalyticWorldModel<8, 4, { plan8_tests::profiles::TEST_BATCH }>,
    readings: Vec<plan8_core::Action>,
    asked: Rc<Cell<usize>>,
}

impl plan8_core::WorldModel for LocatedAt {
    type Error = plan8_core::analytic::AnalyticError;
    fn tokens(&self) -> usize {
        self.inner.tokens()
    }
    fn history_len(&self) -> usize {
        self.inner.history_len()
    }
    fn head(&self) -> HeadKind {
        self.inner.head()
    }
    fn locate_goal(&self, _now: &[u16], _goal: &[u16]) -> Option<plan8_core::Action> {
        let i = self.asked.get();
        self.asked.set(i + 1);
        self.readings.get(i).or(self.readings.last()).copied()
    }
    fn set_context(
        &mut self,
        history: &[u16],
        actions: &[plan8_core::Action],
    ) -> Result<(), Self::Error> {
        self.inner.set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.inner.predict(targets, logits)
    }
}

#[test]
fn a_goal_the_locator_puts_behind_is_scanned_for_though_its_view_looks_near() {
    use plan8_core::scan::ScanConfig;
    let fsq = Fsq::default_levels();
    // The NWM search has no goal prior, so only the scan asks the locator.
    for (yaw, scans) in [(2.5f32, true), (-2.5, true), (1.5, false)] {
        let mut cfg = NodeConfig::new(fsq, TOKENIZER);
        cfg.scan = Some(ScanConfig::closed_loop());
        let time = Rc::new(Cell::new(1_000_000));
        let asked = Rc::new(Cell::new(0));
        let model = LocatedAt {
            inner: plan8_tests::profiles::analytic(fsq),
            readings: vec![plan8_core::Action::new(0.0, 0.0, yaw)],
            asked: asked.clone(),
        };
        let cem = CemConfig {
            population: 16,
            ..CemConfig::nwm(8)
        };
        let mut n = ready((
            plan8_tests::profiles::test_node_with(cfg, cem, model, &time),
            time,
        ))
        .0;
        set_goal(&mut n, 1, [5; 8]);
        for s in 1..=3 {
            exchange(&mut n, &obs(s, [5; 8]));
        }
        // The goal's own view (cost 0, far below the cost trigger).
        let first = exchange(&mut n, &obs(4, [5; 8]));
        if scans {
            assert_eq!(turn(&first), (4, 0.5, 0.0), "located {yaw} rad round");
        } else {
            assert_eq!(
                action(&first),
                (4, PlanStatus::Planned, 8),
                "located {yaw} rad round"
            );
        }
        assert_eq!(
            asked.get(),
            1,
            "the scan asks the locator once, at the goal's first view"
        );
    }
}

#[test]
fn plans_head_for_the_goal_remembered_from_its_first_view_with_or_without_a_scan() {
    use plan8_core::Action;
    use plan8_core::scan::ScanConfig;
    let fsq = Fsq::default_levels();
    // The locator's readings of the goal's first view put it 1.5 m ahead, 2.5 rad round (a
    // scan starts) or 0.5 rad round (none does); every later reading says it is where the
    // robot stands. Without a scan the first view is read twice (the scan's trigger, then the
    // plan), as the node reads it.
    for (scans, remember) in [(true, true), (true, false), (false, true), (false, false)] {
        let mut cfg = NodeConfig::new(fsq, TOKENIZER);
        cfg.scan = Some(ScanConfig {
            remember_goal: remember,
            ..ScanConfig::closed_loop()
        });
        let time = Rc::new(Cell::new(1_000_000));
        let first_yaw = if scans { 2.5 } else { 0.5 };
        let model = LocatedAt {
            inner: plan8_tests::profiles::analytic(fsq),
            readings: if scans {
                vec![Action::new(1.5, 0.0, first_yaw), Action::new(0.0, 0.0, 0.1)]
            } else {
                vec![
                    Action::new(1.5, 0.0, first_yaw),
                    Action::new(1.5, 0.0, first_yaw),
                    Action::new(0.0, 0.0, 0.1),
                ]
            },
            asked: Rc::new(Cell::new(0)),
        };
        // The closed-loop search: the arc towards the located goal, within a millimetre.
        let cem = CemConfig {
            population: 16,
            ..CemConfig::closed_loop(8)
        };
        let mut n = ready((
            plan8_tests::profiles::test_node_with(cfg, cem, model, &time),
            time,
        ))
        .0;
        let (goal, far) = ([5; 8], [900; 8]);
        set_goal(&mut n, 1, goal);
        for s in 1..=3 {
            exchange(&mut n, &obs(s, goal));
        }
        let forward = |m: &[Message]| match m {
            [Message::Action(a)] if a.status == PlanStatus::Planned => a.actions[0].dx_m,
            other => panic!("expected a plan, got {other:?}"),
        };
        if scans {
            // The goal's view, then a worse one: the scan turns there and back, then plans.
            assert_eq!(turn(&exchange(&mut n, &obs(4, goal))).1, 0.5);
            assert_eq!(turn(&exchange(&mut n, &obs(5, far))).1, -0.5);
            // Towards the goal remembered 1.5 m ahead, not where the locator now puts it, and
            // still after the first step's 0.5 m.
            let first = forward(&exchange(&mut n, &obs(6, goal)));
            let second = forward(&exchange(&mut n, &obs(7, goal)));
            if remember {
                assert!(first > 0.4 && second > 0.4, "{first} then {second} m");
            } else {
                // Without the memory the locator's "here" decides.
                assert!(
                    first.abs() < 0.1 && second.abs() < 0.1,
                    "{first} then {second} m"
                );
            }
        } else {
            // No scan: the first plan heads for the first view's reading either way; then the
            // remembered goal, still 1 m ahead, or without the memory the locator's "here".
            let first = forward(&exchange(&mut n, &obs(4, goal)));
            let second = forward(&exchange(&mut n, &obs(5, goal)));
            assert!(first > 0.4, "{first} m");
            if remember {
                assert!(second > 0.4, "{second} m");
            } else {
                assert!(second.abs() < 0.1, "{second} m");
            }
        }
    }
}

#[test]
fn a_near_goal_is_planned_for_at_once_and_a_scan_that_cannot_turn_is_refused() {
    use plan8_core::scan::ScanConfig;
    let (mut n, _) = ready(node_with(|c| c.scan = Some(ScanConfig::closed_loop())));
    set_goal(&mut n, 1, [5; 8]);
    for s in 1..=3 {
        exchange(&mut n, &obs(s, [5; 8]));
    }
    assert_eq!(
        action(&exchange(&mut n, &obs(4, [5; 8]))),
        (4, PlanStatus::Planned, 8)
    );
    let fsq = Fsq::default_levels();
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    cfg.scan = Some(ScanConfig {
        step_rad: 0.0,
        ..ScanConfig::closed_loop()
    });
    let refused = plan8_firmware_host::node::PlannerNode::<
        _,
        _,
        _,
        8,
        4,
        { plan8_tests::profiles::TEST_BATCH },
        39,
        { plan8_tests::profiles::TEST_POPULATION },
        8,
    >::new(
        cfg,
        CemConfig::nwm(8),
        plan8_tests::profiles::analytic::<{ plan8_tests::profiles::TEST_BATCH }>(fsq),
        RolloutScratch::<8, 4, { plan8_tests::profiles::TEST_BATCH }, 39>::boxed(),
        plan8_tests::ManualClock(Rc::new(Cell::new(0))),
    );
    assert!(matches!(
        refused.err(),
        Some(plan8_core::node::NodeSetupError::InvalidScan)
    ));
}
