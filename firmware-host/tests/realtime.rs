//! The planner node in real time: the newest observation wins, ages count from arrival, a
//! fresh plan is never revoked by a stale stop, only valid frames keep the link up, and every
//! refusal is answered. The world model moves the test's clock by a fixed step per call, so a
//! plan takes a known simulated time.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_tests::camera::*;
use plan8_tests::profiles::{TestNode, analytic, test_node_with};
use plan8_tests::{Hooked, ManualClock, hooked};

use std::cell::Cell;
use std::rc::Rc;

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::wire::{
    ActionReply, Fault, FaultCode, Goal, Heartbeat, Message, PlanStatus, Role, Tokens,
};
use plan8_core::{CemConfig, Fsq, TokenFrame, selftest};
use plan8_firmware_host::node::{
    FAULT_ACTION_FROM_CAMERA, FAULT_NOT_READY, FAULT_SESSION_DROPPED, FAULT_WRONG_ROLE,
};
use plan8_firmware_host::{LinkState, NodeConfig};

/// The analytic world model, moving the shared clock by a set step per prediction.
type Timed = Hooked<AnalyticWorldModel<8, 4, 48>, Box<dyn FnMut()>>;

type Node = TestNode<Timed, ManualClock>;

struct Rig {
    node: Node,
    time: Rc<Cell<u64>>,
    /// Simulated time of one plan.
    plan_us: u64,
}

impl Rig {
    fn now(&self) -> u64 {
        self.time.get()
    }
    fn advance(&self, us: u64) {
        self.time.set(self.time.get() + us);
    }
}

/// A ready node whose plans take `plan_ms` of simulated time, with `edit` applied to its
/// configuration.
fn rig(plan_ms: u64, edit: impl FnOnce(&mut NodeConfig)) -> Rig {
    let fsq = Fsq::default_levels();
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    edit(&mut cfg);
    let time = Rc::new(Cell::new(1_000_000));
    let step_us = Rc::new(Cell::new(1));
    let cem = CemConfig {
        population: 16,
        ..CemConfig::nwm(8)
    };
    let model: Timed = {
        let (time, step_us) = (time.clone(), step_us.clone());
        hooked(
            analytic(fsq),
            Box::new(move || time.set(time.get() + step_us.get())),
        )
    };
    let mut node: Node = test_node_with(cfg, cem, model, &time);
    let mut out = Vec::new();
    node.start(&mut out).unwrap();
    let hello = exchange(&mut node, &camera_hello(8, TOKENIZER));
    assert!(matches!(&hello[..], [Message::Hello(h)] if h.role == Role::Planner));
    // Calibrate: with one microsecond per prediction, a plan's duration counts its
    // predictions; then set the step that makes a plan take `plan_ms`.
    let start = selftest::start_frame(&fsq);
    set_goal(&mut node, 1, start);
    for s in 1..=4 {
        exchange(&mut node, &obs(s, start));
    }
    assert_eq!(node.stats().plans, 1);
    let calls = u64::from(node.stats().last_plan_us);
    assert!(calls > 0);
    step_us.set((plan_ms * 1000).div_ceil(calls));
    // Start every test from a node that greeted again and has no history (goal 1 stays).
    exchange(
        &mut node,
        &Message::Fault(Fault {
            code: FaultCode::Unexpected,
            detail: 9,
        }),
    );
    exchange(&mut node, &camera_hello(8, TOKENIZER));
    assert_eq!(node.state(), LinkState::Ready);
    assert_eq!(node.history_len(), 0);
    let plan_us = calls * step_us.get();
    Rig {
        node,
        time,
        plan_us,
    }
}

fn exchange(n: &mut Node, m: &Message) -> Vec<Message> {
    let mut out = Vec::new();
    n.on_bytes(&frame(m), &mut out).unwrap();
    decode(&out)
}

/// Sets goal `id`; the node echoes it back.
fn set_goal(n: &mut Node, id: u16, tokens: [u16; 8]) {
    let g = goal(id, tokens);
    assert_eq!(exchange(n, &g), vec![g]);
}

fn actions(msgs: &[Message]) -> Vec<ActionReply> {
    msgs.iter()
        .filter_map(|m| match m {
            Message::Action(a) => Some(a.clone()),
            _ => None,
        })
        .collect()
}

fn start() -> [u16; 8] {
    selftest::start_frame(&Fsq::default_levels())
}

/// A ready rig with goal 1 and a full history (observations 1 to 4, the last planned).
fn planning_rig(plan_ms: u64, edit: impl FnOnce(&mut NodeConfig)) -> Rig {
    let mut r = rig(plan_ms, edit);
    set_goal(&mut r.node, 1, start());
    for s in 1..=4 {
        exchange(&mut r.node, &obs(s, start()));
    }
    assert_eq!(r.node.history_len(), 4);
    assert_eq!(
        r.node.stats().plans,
        2,
        "the calibration's plan and observation 4's"
    );
    r
}

/// The burst: observations 5 to 24 (superseded) and 25 (the fresh one).
const BURST: std::ops::RangeInclusive<u16> = 5..=24;
const FRESH: u16 = 25;

/// Checks the replies to a burst: only `planned` sequence numbers were planned, the fresh one
/// is answered Planned within 1.5 plan times of `fresh_at`, and nothing answers a superseded
/// observation.
fn check_burst(r: &Rig, replies: &[(u64, ActionReply)], fresh_at: u64, planned: &[u16]) {
    for (_, a) in replies {
        assert!(
            planned.contains(&a.answers_seq),
            "a superseded observation was answered: {a:?}"
        );
    }
    let (at, fresh) = replies
        .iter()
        .find(|(_, a)| a.answers_seq == FRESH)
        .expect("the fresh observation is answered");
    assert_eq!(fresh.status, PlanStatus::Planned);
    let latency = at - fresh_at;
    assert!(
        latency * 2 <= r.plan_us * 3,
        "the fresh observation waited {latency} µs; a plan takes {} µs",
        r.plan_us
    );
}

#[test]
fn a_burst_in_one_chunk_costs_one_plan_on_its_newest_observation() {
    let mut r = planning_rig(400, |_| {});
    let plans = r.node.stats().plans;
    let observations = r.node.stats().observations;
    let mut bytes = Vec::new();
    for s in BURST {
        bytes.extend(frame(&obs(s, start())));
    }
    bytes.extend(frame(&obs(FRESH, start())));
    let arrived = r.now();
    let mut out = Vec::new();
    r.node.on_bytes(&bytes, &mut out).unwrap();
    let replies: Vec<_> = actions(&decode(&out))
        .into_iter()
        .map(|a| (r.now(), a))
        .collect();
    assert_eq!(replies.len(), 1, "{replies:?}");
    check_burst(&r, &replies, arrived, &[FRESH]);
    let s = r.node.stats();
    assert_eq!(s.plans, plans + 1);
    assert_eq!(s.superseded, 20);
    assert_eq!(
        s.observations,
        observations + 21,
        "every observation entered the history"
    );
    assert_eq!(r.node.history_len(), 4);
}

#[test]
fn a_burst_in_separate_chunks_handed_over_before_the_plan_costs_one_plan() {
    let mut r = planning_rig(400, |_| {});
    let plans = r.node.stats().plans;
    // The chunks queued up (e.g. in serve's inbox) at 10 ms intervals; the fresh one last.
    let t0 = r.now();
    let mut out = Vec::new();
    for (i, s) in BURST.chain([FRESH]).enumerate() {
        r.node
            .on_bytes_at(&frame(&obs(s, start())), t0 + i as u64 * 10_000, &mut out)
            .unwrap();
        assert_eq!(r.node.pending_seq(), Some(s));
    }
    let fresh_at = t0 + 20 * 10_000;
    r.advance(fresh_at - t0);
    assert!(
        actions(&decode(&out)).is_empty(),
        "nothing is answered before the plan"
    );
    r.node.plan_pending(&mut out).unwrap();
    let replies: Vec<_> = actions(&decode(&out))
        .into_iter()
        .map(|a| (r.now(), a))
        .collect();
    assert_eq!(replies.len(), 1, "{replies:?}");
    check_burst(&r, &replies, fresh_at, &[FRESH]);
    assert_eq!(r.node.stats().plans, plans + 1);
    assert_eq!(r.node.stats().superseded, 20);
    assert_eq!(r.node.pending_seq(), None);
}

#[test]
fn a_burst_that_arrives_while_the_node_plans_is_answered_on_its_newest_after_that_plan() {
    let mut r = planning_rig(400, |_| {});
    let plans = r.node.stats().plans;
    // Observation 5 arrives at an idle node and is planned at once.
    let t0 = r.now();
    let mut out = Vec::new();
    r.node.on_bytes(&frame(&obs(5, start())), &mut out).unwrap();
    let mut replies: Vec<_> = actions(&decode(&out))
        .into_iter()
        .map(|a| (r.now(), a))
        .collect();
    assert_eq!(r.now() - t0, r.plan_us);
    // Meanwhile 6..=24 and the fresh 25 arrived, spread over that plan; the caller hands them
    // over with their arrival times once the plan is done.
    let mut out = Vec::new();
    let queued: Vec<u16> = (6..=24).chain([FRESH]).collect();
    let spacing = r.plan_us / (queued.len() as u64 + 1);
    let mut fresh_at = 0;
    for (i, &s) in queued.iter().enumerate() {
        let at = t0 + (i as u64 + 1) * spacing;
        fresh_at = at;
        r.node
            .on_bytes_at(&frame(&obs(s, start())), at, &mut out)
            .unwrap();
    }
    r.node.plan_pending(&mut out).unwrap();
    replies.extend(actions(&decode(&out)).into_iter().map(|a| (r.now(), a)));
    // Observation 5 was the newest when its plan started; none of 6..=24 was planned.
    assert_eq!(
        replies
            .iter()
            .map(|(_, a)| (a.answers_seq, a.status))
            .collect::<Vec<_>>(),
        vec![(5, PlanStatus::Planned), (FRESH, PlanStatus::Planned)]
    );
    check_burst(&r, &replies, fresh_at, &[5, FRESH]);
    assert_eq!(r.node.stats().plans, plans + 2);
    assert_eq!(r.node.stats().superseded, 19);
}

#[test]
fn an_observation_handed_over_late_counts_its_age_from_arrival() {
    // A caller that hands over old bytes late, with their arrival time: the age counts from
    // arrival, so an observation that waited past the bound is not planned.
    let mut r = planning_rig(400, |_| {});
    let plans = r.node.stats().plans;
    let mut out = Vec::new();
    let arrived = r.now();
    r.advance(1_500_000);
    r.node
        .on_bytes_at(&frame(&obs(5, start())), arrived, &mut out)
        .unwrap();
    r.node.plan_pending(&mut out).unwrap();
    assert_eq!(
        actions(&decode(&out))
            .iter()
            .map(|a| (a.answers_seq, a.status))
            .collect::<Vec<_>>(),
        vec![(5, PlanStatus::StaleObservation)]
    );
    assert_eq!(
        r.node.stats().plans,
        plans,
        "a stale observation is not planned"
    );
    // Its retransmission arrives fresh and is planned.
    let again = exchange(&mut r.node, &obs(5, start()));
    assert_eq!(
        actions(&again)
            .iter()
            .map(|a| (a.answers_seq, a.status))
            .collect::<Vec<_>>(),
        vec![(5, PlanStatus::Planned)]
    );
    assert_eq!(r.node.stats().plans, plans + 1);
}

#[test]
fn a_plan_that_ends_past_the_staleness_bound_is_sent_as_a_stale_stop() {
    // Plans take 1.2 s; observations go stale after 1 s.
    let mut r = planning_rig(1200, |_| {});
    let before = *r.node.stats();
    let got = exchange(&mut r.node, &obs(5, start()));
    assert_eq!(
        actions(&got)
            .iter()
            .map(|a| (a.answers_seq, a.status, a.actions.len()))
            .collect::<Vec<_>>(),
        vec![(5, PlanStatus::StaleObservation, 0)],
        "a late plan is never sent as Planned"
    );
    let s = r.node.stats();
    assert_eq!(
        (s.plans, s.late_plans),
        (before.plans + 1, before.late_plans + 1)
    );
    // No second stale stop follows for it.
    let mut out = Vec::new();
    for _ in 0..200 {
        r.advance(10_000);
        r.node.poll(&mut out).unwrap();
    }
    assert!(actions(&decode(&out)).is_empty(), "{:?}", decode(&out));
}

#[test]
fn a_fresh_planned_reply_is_never_followed_by_a_stale_stop_for_the_same_observation() {
    // A plan takes 0.9 s of the 1 s bound; the camera then goes quiet but keeps the link up.
    let mut r = planning_rig(900, |_| {});
    let mut all = Vec::new();
    for s in 5..=7 {
        let got = exchange(&mut r.node, &obs(s, start()));
        assert_eq!(
            actions(&got)
                .iter()
                .map(|a| (a.answers_seq, a.status))
                .collect::<Vec<_>>(),
            vec![(s, PlanStatus::Planned)]
        );
        // 10 ms after the plan, and on for 2.5 s (heartbeats keep the link up).
        let mut out = Vec::new();
        for i in 0..250 {
            r.advance(10_000);
            if i % 40 == 0 {
                r.node
                    .on_bytes(
                        &frame(&Message::Heartbeat(Heartbeat { uptime_ms: i })),
                        &mut out,
                    )
                    .unwrap();
            }
            r.node.poll(&mut out).unwrap();
        }
        all.extend(decode(&out));
        assert_eq!(r.node.state(), LinkState::Ready);
    }
    assert!(
        actions(&all).is_empty(),
        "stops after fresh plans: {:?}",
        actions(&all)
    );
    // A retransmission gets the plan again, and still no stale stop follows.
    let again = exchange(&mut r.node, &obs(7, start()));
    assert_eq!(actions(&again)[0].status, PlanStatus::Planned);
    let mut out = Vec::new();
    r.advance(1_500_000);
    r.node.poll(&mut out).unwrap();
    assert!(actions(&decode(&out)).is_empty());
}

#[test]
fn an_observation_not_answered_planned_gets_one_stale_stop_once_it_is_old() {
    // With plan_every = 2, odd observations only enter the history.
    let mut r = planning_rig(100, |c| c.plan_every = 2);
    let got = exchange(&mut r.node, &obs(5, start()));
    assert!(actions(&got).is_empty(), "{got:?}");
    let mut out = Vec::new();
    for _ in 0..150 {
        r.advance(10_000);
        r.node.poll(&mut out).unwrap();
    }
    assert_eq!(
        actions(&decode(&out))
            .iter()
            .map(|a| (a.answers_seq, a.status))
            .collect::<Vec<_>>(),
        vec![(5, PlanStatus::StaleObservation)]
    );
}

/// Bytes that decode to nothing: garbage that fails COBS or CRC, empty frames, a flipped frame.
fn undecodable() -> Vec<u8> {
    let mut bytes = vec![0x13, 0x37, 0xff, 0x00, 0x00, 0x00, 0x42, 0x00];
    let mut flipped = frame(&Message::Heartbeat(Heartbeat { uptime_ms: 1 }));
    flipped[2] ^= 0x08;
    bytes.extend(flipped);
    bytes
}

#[test]
fn undecodable_bytes_do_not_keep_the_link_up() {
    let mut r = rig(10, |_| {});
    let timeout_us = u64::from(NodeConfig::new(Fsq::default_levels(), 0).link_timeout_ms) * 1000;
    let mut out = Vec::new();
    exchange(&mut r.node, &Message::Heartbeat(Heartbeat { uptime_ms: 0 }));
    let last_valid = r.now();
    let rejected = r.node.stats().frames_rejected();
    // Undecodable bytes every 50 ms, and the timers run after each.
    while r.now() - last_valid <= timeout_us {
        assert_eq!(r.node.state(), LinkState::Ready);
        r.advance(50_000);
        r.node.on_bytes(&undecodable(), &mut out).unwrap();
        r.node.poll(&mut out).unwrap();
    }
    assert_eq!(
        r.node.state(),
        LinkState::AwaitingHello,
        "down after link_timeout_ms"
    );
    assert_eq!(r.node.stats().link_downs, 1);
    assert!(r.node.stats().frames_rejected() > rejected + 100);
    assert!(
        decode(&out).iter().any(|m| matches!(m, Message::Hello(_))),
        "greets again"
    );
}

#[test]
fn valid_frames_keep_the_link_up_even_when_refused() {
    let mut r = rig(10, |_| {});
    let mut out = Vec::new();
    // 10 s of heartbeats (and bad-token observations, refused but valid frames) every 2 s.
    for i in 0..5u32 {
        r.advance(2_000_000);
        let m = if i % 2 == 0 {
            Message::Heartbeat(Heartbeat { uptime_ms: i })
        } else {
            obs(i as u16, [64_000; 8])
        };
        r.node.on_bytes(&frame(&m), &mut out).unwrap();
        r.node.on_bytes(&undecodable(), &mut out).unwrap();
        r.node.poll(&mut out).unwrap();
        assert_eq!(r.node.state(), LinkState::Ready);
    }
    assert_eq!(r.node.stats().link_downs, 0);
}

fn fault_of(msgs: &[Message]) -> (FaultCode, u32) {
    match msgs {
        [Message::Fault(f)] => (f.code, f.detail),
        other => panic!("expected one Fault, got {other:?}"),
    }
}

#[test]
fn a_fault_from_the_camera_while_ready_is_answered_then_the_session_is_dropped() {
    let mut r = planning_rig(10, |_| {});
    let got = exchange(
        &mut r.node,
        &Message::Fault(Fault {
            code: FaultCode::TokenizerId,
            detail: 7,
        }),
    );
    assert_eq!(
        fault_of(&got),
        (FaultCode::Unexpected, FAULT_SESSION_DROPPED)
    );
    assert_eq!(r.node.state(), LinkState::AwaitingHello);
    assert_eq!(r.node.history_len(), 0);
    assert_eq!(r.node.stats().session_drops, 2, "the rig dropped one too");
    let mut out = Vec::new();
    r.node.poll(&mut out).unwrap();
    assert!(
        matches!(&decode(&out)[..], [Message::Hello(_)]),
        "greets at once"
    );
    // While greeting, a camera's fault gets no reply of its own (no fault ping-pong).
    let again = exchange(
        &mut r.node,
        &Message::Fault(Fault {
            code: FaultCode::TokenizerId,
            detail: 7,
        }),
    );
    assert!(again.is_empty(), "{again:?}");
}

#[test]
fn a_mismatched_hello_while_ready_is_refused_then_the_session_is_dropped() {
    let mut r = planning_rig(10, |_| {});
    let got = exchange(&mut r.node, &camera_hello(8, TOKENIZER ^ 1));
    assert!(matches!(fault_of(&got), (FaultCode::TokenizerId, _)));
    assert_eq!(r.node.state(), LinkState::AwaitingHello);
    assert_eq!(r.node.history_len(), 0);
    // Observations are refused until a matching camera greets.
    assert_eq!(
        fault_of(&exchange(&mut r.node, &obs(9, start()))),
        (FaultCode::Unexpected, FAULT_NOT_READY)
    );
    assert!(matches!(
        &exchange(&mut r.node, &camera_hello(8, TOKENIZER))[..],
        [Message::Hello(_)]
    ));
    assert_eq!(r.node.state(), LinkState::Ready);
}

#[test]
fn a_refused_hello_names_the_mismatch_and_the_node_keeps_greeting() {
    let mut r = rig(10, |_| {});
    exchange(
        &mut r.node,
        &Message::Fault(Fault {
            code: FaultCode::Levels,
            detail: 0,
        }),
    );
    assert_eq!(r.node.state(), LinkState::AwaitingHello);
    assert_eq!(
        fault_of(&exchange(&mut r.node, &camera_hello(16, TOKENIZER))),
        (FaultCode::TokenCount, 16)
    );
    let mut planner = camera_hello(8, TOKENIZER);
    if let Message::Hello(h) = &mut planner {
        h.role = Role::Planner;
    }
    assert_eq!(
        fault_of(&exchange(&mut r.node, &planner)),
        (FaultCode::Unexpected, FAULT_WRONG_ROLE)
    );
    assert_eq!(r.node.state(), LinkState::AwaitingHello);
}

#[test]
fn goals_are_echoed_when_accepted_and_refused_with_a_fault_otherwise() {
    let mut r = rig(10, |_| {});
    // Accepted: echoed back.
    let g = goal(3, start());
    assert_eq!(exchange(&mut r.node, &g), vec![g]);
    assert_eq!(r.node.stats().goals, 2, "the rig set one too");
    // Out-of-range tokens: refused, and goal 3 stays.
    let mut bad = start();
    bad[0] = 64_000;
    assert_eq!(
        fault_of(&exchange(&mut r.node, &goal(4, bad))),
        (FaultCode::TokenOutOfRange, 64_000)
    );
    let sixteen = Message::Goal(Goal {
        goal_id: 5,
        tokens: Tokens::T16(TokenFrame::new([0; 16])),
    });
    assert_eq!(
        fault_of(&exchange(&mut r.node, &sixteen)),
        (FaultCode::TokenCount, 16)
    );
    for s in 1..=4 {
        exchange(&mut r.node, &obs(s, start()));
    }
    let planned = actions(&exchange(&mut r.node, &obs(5, start())));
    assert_eq!(
        (planned[0].goal_id, planned[0].status),
        (3, PlanStatus::Planned)
    );
    // Before the handshake: refused.
    r.node.on_link_down();
    assert_eq!(
        fault_of(&exchange(&mut r.node, &goal(6, start()))),
        (FaultCode::Unexpected, FAULT_NOT_READY)
    );
    // An Action from the camera is refused too.
    exchange(&mut r.node, &camera_hello(8, TOKENIZER));
    let action = Message::Action(ActionReply {
        answers_seq: 1,
        goal_id: 1,
        status: PlanStatus::Planned,
        cost: 0.0,
        actions: heapless::Vec::new(),
    });
    assert_eq!(
        fault_of(&exchange(&mut r.node, &action)),
        (FaultCode::Unexpected, FAULT_ACTION_FROM_CAMERA)
    );
}
