//! `serve` on an in-memory link with a world model whose plans take a known wall time: a burst
//! that arrives while the node plans is handed over with its arrival times before the next
//! plan, so it costs one plan, on its newest observation, answered within 1.5 plan times.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_tests::camera::*;
use plan8_tests::profiles::TestNode;
use plan8_tests::{Hooked, hooked};

use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::maskgit::RolloutScratch;
use plan8_core::wire::{FrameDecoder, MAX_FRAME_LEN, Message, PlanStatus};
use plan8_core::{CemConfig, Fsq, HeadKind, selftest};
use plan8_firmware_host::NodeConfig;
use plan8_firmware_host::link::Link;
use plan8_firmware_host::serve::{ServeOptions, StdClock, serve};

/// The analytic world model, sleeping a set step per prediction.
type Slow = Hooked<AnalyticWorldModel<8, 4, 48>, Box<dyn FnMut() + Send>>;

/// Plays `script` (bytes at times after the first read), then ends the link after `tail`.
struct Script {
    start: Option<Instant>,
    script: Vec<(Duration, Vec<u8>)>,
    next: usize,
    tail: Duration,
    sent_at: Arc<Mutex<Vec<Instant>>>,
}

impl Read for Script {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let start = *self.start.get_or_insert_with(Instant::now);
        let Some((at, bytes)) = self.script.get(self.next) else {
            std::thread::sleep(self.tail);
            return Ok(0);
        };
        if let Some(wait) = (start + *at).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        assert!(bytes.len() <= buf.len());
        buf[..bytes.len()].copy_from_slice(bytes);
        self.sent_at.lock().unwrap().push(Instant::now());
        self.next += 1;
        Ok(bytes.len())
    }
}

/// Keeps every write with its time.
#[derive(Clone, Default)]
struct Recorder(Arc<Mutex<Vec<Written>>>);

/// Bytes the node wrote, and when.
type Written = (Instant, Vec<u8>);

impl Write for Recorder {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().push((Instant::now(), buf.to_vec()));
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

type Node = TestNode<Slow, StdClock>;

fn node(step: Duration) -> Node {
    let fsq = Fsq::default_levels();
    let cem = CemConfig {
        population: 16,
        ..CemConfig::nwm(8)
    };
    let model: Slow = hooked(
        AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0),
        Box::new(move || {
            if !step.is_zero() {
                std::thread::sleep(step);
            }
        }),
    );
    // Staleness and the link timeout are tested on a simulated clock (tests/realtime.rs); here,
    // on the wall clock of a possibly loaded machine, a slow plan must not turn into a stale
    // stop or a dropped link.
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    cfg.stale_after_ms = 30_000;
    cfg.link_timeout_ms = 30_000;
    Node::new(cfg, cem, model, RolloutScratch::boxed(), StdClock::new()).unwrap()
}

/// Predictions one plan makes.
fn predictions_per_plan() -> u64 {
    let mut n = node(Duration::ZERO);
    let start = selftest::start_frame(&Fsq::default_levels());
    let mut out = Vec::new();
    let mut feed = |n: &mut Node, m: &Message| n.on_bytes(&frame(m), &mut out).unwrap();
    feed(&mut n, &camera_hello(8, TOKENIZER));
    feed(&mut n, &goal(1, start));
    for s in 1..=4 {
        feed(&mut n, &obs(s, start));
    }
    assert_eq!(n.stats().plans, 1);
    n.model().observer.calls
}

#[test]
fn serve_collapses_a_burst_that_arrives_while_the_node_plans_into_one_plan_on_its_newest() {
    // Long plans and a wide margin before the fresh frame, so that a loaded machine (a late
    // reader thread) does not move it past the end of the plan.
    let plan = Duration::from_millis(600);
    let calls = predictions_per_plan();
    let step = plan / u32::try_from(calls).unwrap();
    let start = selftest::start_frame(&Fsq::default_levels());
    // 0: handshake, goal and a full history (observation 4 is planned: 0 to 1 plan time).
    let mut first = frame(&camera_hello(8, TOKENIZER));
    first.extend(frame(&goal(1, start)));
    for s in 1..=4 {
        first.extend(frame(&obs(s, start)));
    }
    let ms = Duration::from_millis;
    let mut script = vec![(ms(0), first)];
    // 1.5 plan times: observation 5 reaches an idle node and is planned.
    let t5 = plan * 3 / 2;
    script.push((t5, frame(&obs(5, start))));
    // During that plan: 6..=24, then the fresh 25 just before it ends.
    for (i, s) in (6..=24u16).enumerate() {
        script.push((t5 + ms(10) + ms(10) * i as u32, frame(&obs(s, start))));
    }
    let fresh_index = script.len();
    script.push((t5 + plan - ms(150), frame(&obs(25, start))));
    let sent_at = Arc::new(Mutex::new(Vec::new()));
    let reader = Script {
        start: None,
        script,
        next: 0,
        tail: plan * 3,
        sent_at: sent_at.clone(),
    };
    let written = Recorder::default();
    let mut link = Some(Link::from_parts(
        Box::new(reader),
        Box::new(written.clone()),
    ));
    let mut n = node(step);
    let stats = serve(
        &mut n,
        || link.take().ok_or_else(|| "no second link".to_string()),
        ServeOptions {
            deadline: Some(Instant::now() + Duration::from_secs(20)),
            reconnect: false,
        },
        |_| {},
    );
    let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
    let mut replies = Vec::new();
    for (at, bytes) in written.0.lock().unwrap().iter() {
        for &b in bytes {
            if let Some(Ok(Message::Action(a))) = dec.feed(b) {
                replies.push((*at, a));
            }
        }
    }
    let answered: Vec<_> = replies
        .iter()
        .map(|(_, a)| (a.answers_seq, a.status))
        .collect();
    assert_eq!(
        answered,
        vec![
            (4, PlanStatus::Planned),
            (5, PlanStatus::Planned),
            (25, PlanStatus::Planned)
        ],
        "{stats:?}"
    );
    assert_eq!(stats.plans, 3);
    assert_eq!(stats.superseded, 3 + 19, "1..=3 in the first chunk, 6..=24");
    assert_eq!(stats.observations, 25);
    let fresh_sent = sent_at.lock().unwrap()[fresh_index];
    let latency = replies[2].0.duration_since(fresh_sent);
    let plan_time = Duration::from_micros(u64::from(stats.last_plan_us));
    assert!(
        latency <= plan_time * 3 / 2,
        "the fresh observation waited {latency:?}; a plan takes {plan_time:?}"
    );
}
