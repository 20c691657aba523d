//! A record of what an oracle-dynamics planner compared: for every plan, the goal frame's tokens
//! and every candidate's final-frame tokens with its true pose distance to the goal
//! (`plan8-sim eval --dynamics oracle --cost tokens --record-candidates DIR`). The learned cost
//! trains on these (`python -m plan8_models.learned_cost --candidates DIR`): the comparisons
//! the planner makes, rather than frames of one exploration trajectory.
//!
//! Three `.npy` files in DIR, one row per plan: `goal_tokens.npy` `[plans, N]` u16,
//! `candidate_tokens.npy` `[plans, C, N]` u16, `candidate_pose_distance.npy` `[plans, C]` f32
//! (‖Δposition‖ + 0.5 m/rad·|Δyaw|, the pose cost), C the candidates of a plan.

use std::path::{Path, PathBuf};

use crate::dataset::npy::{f32_le_bytes, write_npy};
use crate::error::{Result, SimError};

/// Plans recorded so far, written by [`CandidateLog::write`].
pub struct CandidateLog {
    dir: PathBuf,
    tokens: usize,
    candidates: Option<usize>,
    goals: Vec<u16>,
    ends: Vec<u16>,
    distances: Vec<f32>,
}

impl CandidateLog {
    /// An empty log for frames of `tokens` tokens, to be written into `dir`.
    pub fn new(dir: &Path, tokens: usize) -> Self {
        Self {
            dir: dir.to_path_buf(),
            tokens,
            candidates: None,
            goals: Vec::new(),
            ends: Vec::new(),
            distances: Vec::new(),
        }
    }

    /// Plans recorded.
    pub fn plans(&self) -> usize {
        self.goals.len() / self.tokens.max(1)
    }

    /// Records one plan: the goal's tokens, its candidates' end tokens (`[C, N]` flat) and
    /// their pose distances. Every plan must have as many candidates as the first.
    pub fn push(&mut self, goal: &[u16], ends: &[u16], distances: &[f32]) -> Result<()> {
        let c = distances.len();
        if goal.len() != self.tokens || ends.len() != c * self.tokens {
            return Err(SimError::InvalidConfig(format!(
                "candidate record: a goal of {} tokens and {} end tokens for {c} candidates of \
                 {} tokens",
                goal.len(),
                ends.len(),
                self.tokens
            )));
        }
        match self.candidates {
            Some(k) if k != c => {
                return Err(SimError::InvalidConfig(format!(
                    "candidate record: {c} candidates in a plan, {k} in the first"
                )));
            }
            _ => self.candidates = Some(c),
        }
        self.goals.extend_from_slice(goal);
        self.ends.extend_from_slice(ends);
        self.distances.extend_from_slice(distances);
        Ok(())
    }

    /// Writes the three files into the log's folder (created if needed).
    pub fn write(&self) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| SimError::io(&self.dir, e))?;
        let (p, n, c) = (
            self.plans() as u64,
            self.tokens as u64,
            self.candidates.unwrap_or(0) as u64,
        );
        let u16_bytes = |v: &[u16]| v.iter().flat_map(|t| t.to_le_bytes()).collect::<Vec<u8>>();
        write_npy::<u16>(
            &self.dir.join("goal_tokens.npy"),
            &[p, n],
            &u16_bytes(&self.goals),
        )?;
        write_npy::<u16>(
            &self.dir.join("candidate_tokens.npy"),
            &[p, c, n],
            &u16_bytes(&self.ends),
        )?;
        write_npy::<f32>(
            &self.dir.join("candidate_pose_distance.npy"),
            &[p, c],
            &f32_le_bytes(self.distances.iter().copied()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_what_it_was_given_and_refuses_ragged_plans() {
        let scratch = tempfile::Builder::new()
            .prefix("plan8-candidates-")
            .tempdir()
            .unwrap();
        let dir = scratch.path().join("log");
        let mut log = CandidateLog::new(&dir, 2);
        log.push(&[1, 2], &[3, 4, 5, 6], &[0.5, 1.5]).unwrap();
        log.push(&[7, 8], &[9, 10, 11, 12], &[2.5, 3.5]).unwrap();
        assert!(log.push(&[1, 2], &[3, 4], &[0.5]).is_err());
        assert!(log.push(&[1], &[3, 4, 5, 6], &[0.5, 1.5]).is_err());
        assert_eq!(log.plans(), 2);
        log.write().unwrap();
        let bytes = std::fs::read(dir.join("candidate_tokens.npy")).unwrap();
        // The header names the shape; the data are the tokens in order, little-endian.
        let header = String::from_utf8_lossy(&bytes[..bytes.len() - 16]);
        assert!(header.contains("(2, 2, 2"), "{header}");
        let data: Vec<u16> = bytes[bytes.len() - 16..]
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(data, [3, 4, 5, 6, 9, 10, 11, 12]);
        let d = std::fs::read(dir.join("candidate_pose_distance.npy")).unwrap();
        let tail: Vec<f32> = d[d.len() - 16..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(tail, [0.5, 1.5, 2.5, 3.5]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
