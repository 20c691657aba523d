//! The planner node logs through plan8-core's shim: with `plan8-core/std` (as on the host) its
//! events reach the `log` facade that `plan8-planner --log-level` filters.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use plan8_tests::camera::*;
use plan8_tests::profiles::tiny_node;

use std::cell::Cell;
use std::rc::Rc;
use std::sync::Mutex;

use log::{Level, LevelFilter, Log, Metadata, Record};
use plan8_core::{CemConfig, Fsq};
use plan8_firmware_host::NodeConfig;

/// Keeps every record it is given.
struct Capture(Mutex<Vec<(Level, String)>>);

impl Log for Capture {
    fn enabled(&self, _: &Metadata) -> bool {
        true
    }
    fn log(&self, r: &Record) {
        self.0
            .lock()
            .unwrap()
            .push((r.level(), r.args().to_string()));
    }
    fn flush(&self) {}
}

static LOGS: Capture = Capture(Mutex::new(Vec::new()));

#[test]
fn handshake_faults_rejected_frames_and_link_timeouts_are_logged() {
    log::set_logger(&LOGS).unwrap();
    log::set_max_level(LevelFilter::Debug);
    let fsq = Fsq::default_levels();
    let time = Rc::new(Cell::new(1_000_000));
    let cem = CemConfig {
        population: 4,
        elites: 2,
        ..CemConfig::closed_loop(8)
    };
    let mut node = tiny_node(NodeConfig::new(fsq, TOKENIZER), cem, &time);
    let mut out = Vec::new();
    node.start(&mut out).unwrap();
    node.on_bytes(&frame(&camera_hello(16, TOKENIZER)), &mut out)
        .unwrap();
    node.on_bytes(&frame(&camera_hello(8, TOKENIZER)), &mut out)
        .unwrap();
    node.on_bytes(&[0x13, 0x37, 0x00], &mut out).unwrap();
    time.set(time.get() + 3_100_000);
    node.poll(&mut out).unwrap();
    let logs = LOGS.0.lock().unwrap().clone();
    let has = |level: Level, text: &str| logs.iter().any(|(l, m)| *l == level && m.contains(text));
    assert!(
        has(Level::Info, "fault sent: TokenCount detail 16"),
        "{logs:?}"
    );
    assert!(has(Level::Info, "handshake done"), "{logs:?}");
    assert!(has(Level::Debug, "frame rejected"), "{logs:?}");
    assert!(has(Level::Warn, "link down"), "{logs:?}");
}
