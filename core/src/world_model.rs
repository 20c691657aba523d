//! The world-model interface that the MaskGIT sampler and the CEM planner drive.
//!
//! A world model predicts the tokens of the next frame from a history window of `τ` frames and
//! one action, for a batch of `B` independent rollouts at once. It is called in two phases, so
//! that an implementation can encode the history once and reuse it for every MaskGIT step:
//! [`WorldModel::set_context`] (history and actions of the batch), then
//! [`WorldModel::predict`] one or more times (partially masked targets → logits).
//!
//! Layouts (all row-major, batch first):
//! - history: `B × τ × N` token ids, oldest frame first; a masked history token is the mask id;
//! - actions: `B` actions, each the step from the newest history frame to the predicted one;
//! - targets: `B × N` token ids, the mask id where the token is still unknown;
//! - logits: `B × N × W`, where `W` is [`HeadKind::width`]: for a factorized head the
//!   logits of dimension 0's `L_0` digits, then dimension 1's, …; for a joint head one logit
//!   per codebook entry.
//!
//! The mask id is the codebook size (64,000 for the default FSQ levels).

use crate::action::Action;
use crate::fsq::Fsq;

/// The shape of a world model's classifier head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum HeadKind {
    /// One softmax per FSQ dimension (`Σ L_i` logits per token, 39 for the default levels).
    Factorized,
    /// One softmax over the whole codebook (64,000 logits per token), as in the paper.
    Joint,
}

impl HeadKind {
    /// Logits per token for this head with the quantizer `fsq`.
    pub fn width(self, fsq: &Fsq) -> usize {
        match self {
            HeadKind::Factorized => fsq.factorized_width(),
            HeadKind::Joint => usize::from(fsq.codebook_size()),
        }
    }
}

/// An action-conditioned, masked-generative predictor of the next token frame.
pub trait WorldModel {
    /// What can go wrong inside the model (an inference engine's error, a bad shape).
    type Error;

    /// Tokens per frame `N` the model was trained for.
    fn tokens(&self) -> usize;

    /// History frames `τ` the model conditions on.
    fn history_len(&self) -> usize;

    /// The classifier head.
    fn head(&self) -> HeadKind;

    /// Whether the oldest history slot holds the goal's tokens instead of a past frame (a
    /// goal-conditioned model, trained with goal views there): the planner then writes its
    /// goal into slot 0 of every row and slides only slots `1..τ`. Needs `τ ≥ 2`. The default
    /// is a plain history.
    fn goal_in_history(&self) -> bool {
        false
    }

    /// Where the goal lies from the newest frame `now`, `(dx_m, dy_m, dyaw_rad)` in the robot
    /// frame, for a model that carries a goal locator ([`crate::locate`]): the planner centres
    /// its first candidates on it when [`CemConfig::goal_prior`](crate::cem::CemConfig::goal_prior)
    /// asks. `None` (the default): no locator, or none for these frames.
    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        let _ = (now, goal);
        None
    }

    /// Sets the conditioning for the following [`WorldModel::predict`] calls: `history` is
    /// `B × τ × N` tokens and `actions` has `B` entries, which fixes the batch size `B`.
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error>;

    /// Writes the logits for `targets` (`B × N`, the mask id where unknown) into `logits`
    /// (`B × N × W`), for the context last set.
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error>;

    /// [`WorldModel::predict`] for a caller that reads only the logits of the positions whose
    /// target is the mask id, as the MaskGIT sampler does: a model may leave the logits of the
    /// other positions unspecified and skip the work that only they need. The logits it does
    /// write are the ones `predict` writes. The default predicts every position.
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.predict(targets, logits)
    }

    /// Runs `work` over `rows` in consecutive chunks, which an implementation with threads may
    /// run at once (the MaskGIT sampler hands it the per-rollout sampling after each
    /// [`WorldModel::predict`]: every row has its own random stream, so the result does not
    /// depend on the split). The default runs one chunk on the caller's thread.
    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        work(rows)
    }
}

impl<T: WorldModel + ?Sized> WorldModel for &mut T {
    type Error = T::Error;
    fn tokens(&self) -> usize {
        (**self).tokens()
    }
    fn history_len(&self) -> usize {
        (**self).history_len()
    }
    fn head(&self) -> HeadKind {
        (**self).head()
    }
    fn goal_in_history(&self) -> bool {
        (**self).goal_in_history()
    }
    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        (**self).locate_goal(now, goal)
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error> {
        (**self).set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        (**self).predict(targets, logits)
    }
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        (**self).predict_masked(targets, logits)
    }
    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        (**self).for_each_chunk(rows, work)
    }
}

/// What an [`Observed`] world model tells its observer around each call of the model inside.
/// Every method does nothing unless the observer overrides it.
pub trait Observer {
    /// Before [`WorldModel::set_context`].
    fn before_context(&mut self) {}
    /// After [`WorldModel::set_context`].
    fn after_context(&mut self) {}
    /// Before [`WorldModel::predict`] (or [`WorldModel::predict_masked`]) of `rows` rollouts.
    fn before_predict(&mut self, rows: usize) {
        let _ = rows;
    }
    /// After [`WorldModel::predict`] (or [`WorldModel::predict_masked`]).
    fn after_predict(&mut self) {}
}

/// A world model that lets an [`Observer`] see every call of the model inside — to time a
/// plan's stages, count calls, or move a test's clock — and predicts exactly what `inner`
/// predicts.
#[derive(Clone, Debug, Default)]
pub struct Observed<M, O> {
    /// The model that predicts.
    pub inner: M,
    /// Told about every call.
    pub observer: O,
}

impl<M, O> Observed<M, O> {
    /// `inner`, watched by `observer`.
    pub fn new(inner: M, observer: O) -> Self {
        Self { inner, observer }
    }
}

impl<M: WorldModel, O: Observer> WorldModel for Observed<M, O> {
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
    fn goal_in_history(&self) -> bool {
        self.inner.goal_in_history()
    }
    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        self.inner.locate_goal(now, goal)
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error> {
        self.observer.before_context();
        let r = self.inner.set_context(history, actions);
        self.observer.after_context();
        r
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.observer
            .before_predict(targets.len() / self.inner.tokens().max(1));
        let r = self.inner.predict(targets, logits);
        self.observer.after_predict();
        r
    }
    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.observer
            .before_predict(targets.len() / self.inner.tokens().max(1));
        let r = self.inner.predict_masked(targets, logits);
        self.observer.after_predict();
        r
    }
    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        self.inner.for_each_chunk(rows, work)
    }
}
