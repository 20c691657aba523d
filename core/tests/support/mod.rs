//! What plan8-core's integration tests and benchmarks share: a world model with given logits.
//! Tests include it as `mod support;`, the benchmarks with `#[path]`. (The shared crate of the
//! other test suites, `plan8-tests`, depends on `plan8-firmware-host`, which core cannot
//! depend on even for development: the Cortex-M4 and aarch64 builds of core would pull it in.)

use plan8_core::{Action, HeadKind, WorldModel};

/// An 8-token, 4-frame factorized-head world model that fills the logits with its values,
/// repeated (NaN and infinities included, when a test asks for them). With no values it leaves
/// the logits as they are, so a planner's or sampler's own work is all that is left to time.
pub struct FixedLogits(pub Vec<f32>);

impl WorldModel for FixedLogits {
    type Error = ();
    fn tokens(&self) -> usize {
        8
    }
    fn history_len(&self) -> usize {
        4
    }
    fn head(&self) -> HeadKind {
        HeadKind::Factorized
    }
    fn set_context(&mut self, _: &[u16], _: &[Action]) -> Result<(), ()> {
        Ok(())
    }
    fn predict(&mut self, _: &[u16], logits: &mut [f32]) -> Result<(), ()> {
        for (o, v) in logits.iter_mut().zip(self.0.iter().cycle()) {
            *o = *v;
        }
        Ok(())
    }
}
