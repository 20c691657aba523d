//! # plan8-tests
//!
//! Cross-crate integration tests (camera ⇄ planner over real ptys, bad inputs, soak) live in
//! `tests/tests/`; this library holds what every test of the planner node shares, so that the
//! node tests of `firmware-host`, the soak test and the fuzz targets build their nodes, clocks
//! and messages one way:
//!
//! - [`ManualClock`]: a clock the test moves by hand;
//! - [`profiles`]: the node capacity profiles the tests use, named once;
//! - [`Hooked`]: a world model that runs a closure on every prediction (to move a clock or
//!   sleep);
//! - [`camera`]: the camera's messages and the frame codec, as a test writes them.
#![deny(missing_docs)]
// A test-support library: a helper that fails is a failed test, so it may unwrap and panic.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::cell::Cell;
use std::rc::Rc;

use plan8_core::action::Action;
use plan8_core::{HeadKind, WorldModel};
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

/// A world model that calls `hook` before each of `inner`'s predictions and counts them:
/// the real-time tests move a [`ManualClock`] in it, the serve tests sleep.
pub struct Hooked<M, F> {
    /// The model that predicts.
    pub inner: M,
    /// Runs before every `predict`.
    pub hook: F,
    /// Predictions so far.
    pub calls: u64,
}

impl<M, F: FnMut()> Hooked<M, F> {
    /// `inner` with `hook` before each prediction.
    pub fn new(inner: M, hook: F) -> Self {
        Self {
            inner,
            hook,
            calls: 0,
        }
    }
}

impl<M: WorldModel, F: FnMut()> WorldModel for Hooked<M, F> {
    type Error = M::Error;
    fn tokens(&self) -> usize {
        self.inner.tokens()
    }
    fn history_len(&self) -> usize {
        self.inner.history_len()
    }
    fn head(&self) -> HeadKind {
        self.inner.head()
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), M::Error> {
        self.inner.set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), M::Error> {
        self.calls += 1;
        (self.hook)();
        self.inner.predict(targets, logits)
    }
}
