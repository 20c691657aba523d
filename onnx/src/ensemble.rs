//! An ensemble of world models trained alike (same encoder, shape and head, other seeds) that
//! the planner drives as one: row `i` of every batch goes to member `i mod M`.
//!
//! The CEM planner lays a candidate's rollouts out as consecutive rows, in batches that start at
//! multiples of its batch size, so with `M` members dividing the rollouts per candidate (and the
//! batch size) each candidate is rolled out by every member equally often, and its averaged
//! cost is the ensemble's mean: a candidate that only one member's mistake makes look good is
//! outvoted by the others. With one member the ensemble is that model, call for call.
//!
//! Each member keeps its own lanes; the members run one after the other. The ensemble's own
//! per-member copies of the batch (history, actions, targets and logits) are kept between
//! calls and only grow, so after the first plan they allocate nothing (what a member's engine
//! allocates per call is its own, as without an ensemble). The caller must make `M` divide the
//! rollouts per candidate and the planner's batch size; `plan8-sim eval --ensemble` checks both.

use plan8_core::{Action, HeadKind, WorldModel};

use crate::error::{ModelError, Result};
use crate::{ModelInfo, OnnxGoalLocator, OnnxWorldModel};

/// World models that predict as one; see the module's documentation.
pub struct Ensemble {
    members: Vec<OnnxWorldModel>,
    /// Per member: its rows' history, actions, targets and logits.
    scratch: Vec<MemberScratch>,
    /// Rows of the batch last set.
    rows: usize,
}

#[derive(Default)]
struct MemberScratch {
    history: Vec<u16>,
    actions: Vec<Action>,
    targets: Vec<u16>,
    logits: Vec<f32>,
}

impl Ensemble {
    /// The ensemble of `members` (at least one), which must read the same tokens: the same
    /// tokens per frame, history, head, FSQ levels, tokenizer id, jump steps, goal slot and
    /// precision.
    pub fn new(members: Vec<OnnxWorldModel>) -> Result<Self> {
        let Some(first) = members.first() else {
            return Err(ModelError::Run {
                model: "(ensemble)".into(),
                reason: "an ensemble needs at least one world model".into(),
            });
        };
        let a = first.info();
        let opt = |v: Option<usize>| v.map_or("missing".into(), |v| v.to_string());
        // What the planner reads of a model, as each member's file states it.
        let reads = |i: &ModelInfo| {
            [
                ("plan8.tokens", i.tokens.to_string()),
                ("plan8.history", opt(i.history)),
                (
                    "plan8.head",
                    i.head
                        .map_or("missing".into(), |h| format!("{h:?}").to_lowercase()),
                ),
                (
                    "plan8.levels",
                    i.levels
                        .iter()
                        .map(u8::to_string)
                        .collect::<Vec<_>>()
                        .join(","),
                ),
                ("plan8.tokenizer_id", format!("{:016x}", i.tokenizer_id)),
                ("plan8.jump_steps", opt(i.jump_steps)),
                (
                    "plan8.goal_in_history",
                    u8::from(i.goal_in_history).to_string(),
                ),
                ("plan8.precision", i.precision.clone()),
            ]
        };
        let want = reads(a);
        for m in &members[1..] {
            let b = m.info();
            for ((key, x), (_, y)) in want.iter().zip(reads(b)) {
                if *x != y {
                    return Err(ModelError::Metadata {
                        path: b.path.clone(),
                        key,
                        expected: format!(
                            "{x}, as the ensemble's first member {} has",
                            a.path.display()
                        ),
                        found: y,
                    });
                }
            }
        }
        let scratch = members.iter().map(|_| MemberScratch::default()).collect();
        Ok(Self {
            members,
            scratch,
            rows: 0,
        })
    }

    /// The ensemble with `locator` answering [`WorldModel::locate_goal`] (its first member
    /// carries it: [`OnnxWorldModel::with_goal_locator`]).
    pub fn with_goal_locator(mut self, locator: OnnxGoalLocator) -> Result<Self> {
        let first = self.members.remove(0);
        self.members.insert(0, first.with_goal_locator(locator)?);
        Ok(self)
    }

    /// The goal locator, if one was given.
    pub fn goal_locator(&self) -> Option<&OnnxGoalLocator> {
        self.members[0].goal_locator()
    }

    /// The members, in the order rows are dealt to them.
    pub fn members(&self) -> &[OnnxWorldModel] {
        &self.members
    }

    /// The first member's description (every member agrees on what the planner reads).
    pub fn info(&self) -> &ModelInfo {
        self.members[0].info()
    }

    fn width(&self) -> usize {
        self.head().width(&self.info().fsq)
    }

    fn run(&mut self, targets: &[u16], logits: &mut [f32], masked: bool) -> Result<()> {
        let (n, w, m) = (self.tokens(), self.width(), self.members.len());
        if m == 1 {
            let model = &mut self.members[0];
            return if masked {
                model.predict_masked(targets, logits)
            } else {
                model.predict(targets, logits)
            };
        }
        if self.rows == 0 || targets.len() != self.rows * n || logits.len() != self.rows * n * w {
            return Err(ModelError::Run {
                model: "(ensemble)".into(),
                reason: format!(
                    "{} targets and {} logits for {} rows of {n} tokens (0 rows: no context set)",
                    targets.len(),
                    logits.len(),
                    self.rows
                ),
            });
        }
        for (k, (model, s)) in self.members.iter_mut().zip(&mut self.scratch).enumerate() {
            s.targets.clear();
            for row in (k..self.rows).step_by(m) {
                s.targets
                    .extend_from_slice(&targets[row * n..(row + 1) * n]);
            }
            let mine = s.targets.len() / n;
            s.logits.resize(mine * n * w, 0.0);
            if mine == 0 {
                continue;
            }
            if masked {
                model.predict_masked(&s.targets, &mut s.logits)?;
            } else {
                model.predict(&s.targets, &mut s.logits)?;
            }
            for (j, row) in (k..self.rows).step_by(m).enumerate() {
                logits[row * n * w..(row + 1) * n * w]
                    .copy_from_slice(&s.logits[j * n * w..(j + 1) * n * w]);
            }
        }
        Ok(())
    }
}

impl WorldModel for Ensemble {
    type Error = ModelError;

    fn tokens(&self) -> usize {
        self.members[0].tokens()
    }

    fn history_len(&self) -> usize {
        self.members[0].history_len()
    }

    fn head(&self) -> HeadKind {
        self.members[0].head()
    }

    fn goal_in_history(&self) -> bool {
        self.members[0].goal_in_history()
    }

    fn locate_goal(&self, now: &[u16], goal: &[u16]) -> Option<Action> {
        self.members[0].locate_goal(now, goal)
    }

    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<()> {
        let m = self.members.len();
        // Until every member has its context, no batch is set: a failed call leaves none.
        self.rows = 0;
        if m == 1 {
            self.members[0].set_context(history, actions)?;
            self.rows = actions.len();
            return Ok(());
        }
        let per = self.history_len() * self.tokens();
        let b = actions.len();
        if b == 0 || history.len() != b * per {
            return Err(ModelError::Run {
                model: "(ensemble)".into(),
                reason: format!(
                    "history has {} tokens, {b} rollouts need {}",
                    history.len(),
                    b * per
                ),
            });
        }
        for (k, (model, s)) in self.members.iter_mut().zip(&mut self.scratch).enumerate() {
            s.history.clear();
            s.actions.clear();
            for row in (k..b).step_by(m) {
                s.history
                    .extend_from_slice(&history[row * per..(row + 1) * per]);
                s.actions.push(actions[row]);
            }
            if !s.actions.is_empty() {
                model.set_context(&s.history, &s.actions)?;
            }
        }
        self.rows = b;
        Ok(())
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        self.run(targets, logits, false)
    }

    fn predict_masked(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<()> {
        self.run(targets, logits, true)
    }

    fn for_each_chunk<R: Send>(&mut self, rows: &mut [R], work: &(dyn Fn(&mut [R]) + Sync)) {
        self.members[0].for_each_chunk(rows, work)
    }
}
