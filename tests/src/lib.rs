//! # plan8-tests
//!
//! Cross-crate integration tests (camera ⇄ planner over real ptys, bad inputs, soak) live in
//! `tests/tests/`; this library holds what every test of the planner node shares, so that the
//! node tests of `firmware-host`, the soak test and the fuzz targets build their nodes, clocks
//! and messages one way:
//!
//! - [`ManualClock`]: a clock the test moves by hand;
//! - [`profiles`]: the node capacity profiles the tests use, named once;
//! - [`Hooked`] ([`hooked`]): a world model that runs a closure on every prediction (to move a
//!   clock or sleep);
//! - [`camera`]: the camera's messages and the frame codec, as a test writes them.
#![deny(missing_docs)]
// A test-support library: a helper that fails is a failed test, so it may unwrap and panic.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::cell::Cell;
use std::rc::Rc;

use plan8_core::{Observed, Observer};
use plan8_firmware_host::Clock;

pub mod camera;
pub mod profiles;

/// A clock that reads the microseconds the test set in its shared cell; clones share the
/// reading.
#[derive(Clone, Debug, Default)]
pub struct ManualClock(pub Rc<Cell<u64>>);

impl Clock for ManualClock {
    fn now_us(&mut self) -> u64 {
        self.0.get()
    }
}

/// An [`Observer`] that calls `f` before each prediction and counts the predictions.
pub struct Hook<F> {
    /// Runs before every `predict`.
    pub f: F,
    /// Predictions so far.
    pub calls: u64,
}

impl<F: FnMut()> Observer for Hook<F> {
    fn before_predict(&mut self, _rows: usize) {
        self.calls += 1;
        (self.f)();
    }
}

/// A world model that calls a closure before each of its predictions and counts them: the
/// real-time tests move a [`ManualClock`] in it, the serve tests sleep.
pub type Hooked<M, F> = Observed<M, Hook<F>>;

/// `inner` with `f` before each prediction.
pub fn hooked<M, F: FnMut()>(inner: M, f: F) -> Hooked<M, F> {
    Observed::new(inner, Hook { f, calls: 0 })
}
