//! Paired comparison of closed-loop evaluations (`plan8-sim compare`): two sets of `plan8-sim
//! eval --json` reports, matched episode by episode (world seed, index in the world), their
//! successes with 95 % Wilson intervals, the episodes only one side reaches and an exact
//! two-sided sign test on those (McNemar's exact test).
//!
//! With paired seeds (the default of `eval`) a world's episodes plan with the same seeds in
//! every run that holds them, so two planners compared on the same episodes differ only where
//! they choose otherwise; the sign test asks whether the episodes only one of them reaches
//! split more unevenly than a fair coin would.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// The normal quantile of a two-sided 95 % interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// What a comparison reads of one report (the last JSON line of `eval --json`).
#[derive(Deserialize)]
struct Report {
    goal_steps: u32,
    tokens: usize,
    paired_seeds: bool,
    /// Absent from reports older than `--seed-salt`: 0.
    #[serde(default)]
    seed_salt: u32,
    outcomes: Vec<Outcome>,
}

/// What a comparison reads of one episode.
#[derive(Deserialize)]
struct Outcome {
    world_seed: u64,
    index: u32,
    success: bool,
}

/// One side of a comparison: the episodes of its reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Side {
    /// Goal distance in steps (the same in every report of the side).
    pub goal_steps: u32,
    /// Tokens per frame (the same in every report of the side).
    pub tokens: usize,
    /// Whether every report planned on paired seeds.
    pub paired_seeds: bool,
    /// Success of each episode, by (world seed, index in the world, seed salt): a side may
    /// hold the same episodes on several salts.
    pub episodes: BTreeMap<(u64, u32, u32), bool>,
}

impl Side {
    /// The seed salts of the side's reports.
    pub fn salts(&self) -> BTreeSet<u32> {
        self.episodes.keys().map(|k| k.2).collect()
    }
}

impl Side {
    /// Reads the reports at `paths` (each a file whose last non-empty line is an `eval --json`
    /// object): an error names a file that cannot be read or parsed, an episode on a salt
    /// that two reports both hold, or reports of other goal distances or token counts.
    pub fn read(paths: &[PathBuf]) -> Result<Self> {
        let mut side: Option<Side> = None;
        for path in paths {
            let report = read_report(path)?;
            let s = side.get_or_insert_with(|| Side {
                goal_steps: report.goal_steps,
                tokens: report.tokens,
                paired_seeds: true,
                episodes: BTreeMap::new(),
            });
            if (report.goal_steps, report.tokens) != (s.goal_steps, s.tokens) {
                return Err(SimError::InvalidConfig(format!(
                    "{}: goals {} steps away on {} tokens, but the reports before it have {} on {}",
                    path.display(),
                    report.goal_steps,
                    report.tokens,
                    s.goal_steps,
                    s.tokens
                )));
            }
            s.paired_seeds &= report.paired_seeds;
            for o in report.outcomes {
                if s.episodes
                    .insert((o.world_seed, o.index, report.seed_salt), o.success)
                    .is_some()
                {
                    return Err(SimError::InvalidConfig(format!(
                        "{}: episode {} of world {} (seed salt {}) is in an earlier report of the same side too",
                        path.display(),
                        o.index,
                        o.world_seed,
                        report.seed_salt
                    )));
                }
            }
        }
        side.ok_or_else(|| SimError::InvalidConfig("no report to read".into()))
    }
}

/// The last non-empty line of the file at `path`, parsed as a report.
fn read_report(path: &Path) -> Result<Report> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let line = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .ok_or_else(|| SimError::InvalidConfig(format!("{}: empty", path.display())))?;
    serde_json::from_str(line).map_err(|source| SimError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// A success rate and its 95 % Wilson interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    /// Episodes reached.
    pub successes: usize,
    /// Episodes.
    pub episodes: usize,
    /// Lower end of the 95 % Wilson interval of the success rate (0 to 1).
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

impl Rate {
    /// `successes` of `episodes` (at least one), with its interval.
    pub fn new(successes: usize, episodes: usize) -> Self {
        let (low, high) = wilson_interval(successes, episodes, Z95);
        Self {
            successes,
            episodes,
            low,
            high,
        }
    }
}

/// The two sides on the episodes both hold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Episodes both sides hold (the others are left out).
    pub episodes: usize,
    /// Episodes only side A holds, and only side B.
    pub only_in_a: usize,
    /// See `only_in_a`.
    pub only_in_b: usize,
    /// Goal distance in steps.
    pub goal_steps: u32,
    /// Whether both sides planned on paired seeds with the same salts (else their plan seeds
    /// differ by episode and only the tasks are shared).
    pub paired_seeds: bool,
    /// Whether episodes were matched on their salt too (a side holds several salts), else on
    /// world seed and index alone (one salt each, maybe other ones: the luck of the seeds).
    pub matched_on_salt: bool,
    /// Side A's successes on the shared episodes.
    pub a: Rate,
    /// Side B's.
    pub b: Rate,
    /// Episodes only A reaches.
    pub a_only_reached: usize,
    /// Episodes only B reaches.
    pub b_only_reached: usize,
    /// Exact two-sided sign test of `a_only_reached` against `b_only_reached` (1 when both are 0).
    pub p_value: f64,
}

/// Compares `a` and `b` on the episodes both hold: an error if they share none or their goals
/// lie at other distances or on other token counts. When each side holds one salt, episodes
/// match on world seed and index (so two salts of one planner show its luck); when a side
/// holds several, on the salt too (several seedings of two planners, pooled and paired).
pub fn compare(a: &Side, b: &Side) -> Result<Comparison> {
    if (a.goal_steps, a.tokens) != (b.goal_steps, b.tokens) {
        return Err(SimError::InvalidConfig(format!(
            "side A's goals are {} steps away on {} tokens, side B's {} on {}: not the same episodes",
            a.goal_steps, a.tokens, b.goal_steps, b.tokens
        )));
    }
    let (sa_salts, sb_salts) = (a.salts(), b.salts());
    let on_salt = sa_salts.len() > 1 || sb_salts.len() > 1;
    let key = |k: &(u64, u32, u32)| if on_salt { *k } else { (k.0, k.1, 0) };
    let b_by: BTreeMap<_, bool> = b.episodes.iter().map(|(k, &v)| (key(k), v)).collect();
    let (mut sa, mut sb, mut ao, mut bo, mut n) = (0, 0, 0, 0, 0);
    for (k, &ra) in &a.episodes {
        let Some(&rb) = b_by.get(&key(k)) else {
            continue;
        };
        n += 1;
        sa += usize::from(ra);
        sb += usize::from(rb);
        ao += usize::from(ra && !rb);
        bo += usize::from(rb && !ra);
    }
    if n == 0 {
        return Err(SimError::InvalidConfig(
            "the two sides share no episode (world seed and index, and salt when a side holds several)"
                .into(),
        ));
    }
    Ok(Comparison {
        episodes: n,
        only_in_a: a.episodes.len() - n,
        only_in_b: b.episodes.len() - n,
        goal_steps: a.goal_steps,
        paired_seeds: a.paired_seeds && b.paired_seeds && (on_salt || sa_salts == sb_salts),
        matched_on_salt: on_salt,
        a: Rate::new(sa, n),
        b: Rate::new(sb, n),
        a_only_reached: ao,
        b_only_reached: bo,
        p_value: sign_test(ao, bo),
    })
}

impl Comparison {
    /// The comparison in words, a line each.
    pub fn text(&self) -> String {
        let rate = |r: &Rate| {
            format!(
                "{} / {} ({:.1} %, 95 % interval {:.1}–{:.1} %)",
                r.successes,
                r.episodes,
                100.0 * r.successes as f64 / r.episodes as f64,
                100.0 * r.low,
                100.0 * r.high
            )
        };
        let mut s = format!(
            "{} episodes in both (goals {} steps away{}",
            self.episodes,
            self.goal_steps,
            if self.paired_seeds && self.matched_on_salt {
                ", paired seeds, matched on their salts too)"
            } else if self.paired_seeds {
                ", paired seeds)"
            } else {
                "; other plan seeds on the two sides (chained or another salt): the same tasks only)"
            }
        );
        if self.only_in_a + self.only_in_b > 0 {
            s += &format!(
                "; left out: {} only in A, {} only in B",
                self.only_in_a, self.only_in_b
            );
        }
        let p = if self.p_value < 0.001 {
            format!("< 0.001 ({:.1e})", self.p_value)
        } else {
            format!("= {:.3}", self.p_value)
        };
        s += &format!(
            "\nA: {}\nB: {}\nonly A reaches {}, only B {}: sign test p {p} (exact, two-sided)",
            rate(&self.a),
            rate(&self.b),
            self.a_only_reached,
            self.b_only_reached,
        );
        s
    }
}

/// The 95 % (for `z` = 1.96) Wilson score interval of `successes` in `n` trials; `(0, 1)`
/// for no trials.
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Exact two-sided sign test: the probability under a fair coin of a split of `a + b` tosses
/// at least as uneven as `a` against `b` (1 when there are none).
pub fn sign_test(a: usize, b: usize) -> f64 {
    let n = a + b;
    let m = a.min(b);
    if n == 0 {
        return 1.0;
    }
    // Σ_{i ≤ m} C(n, i) / 2^n in logarithms, so that large n neither overflows nor underflows.
    let ln2n = n as f64 * std::f64::consts::LN_2;
    let mut ln_c = 0.0; // ln C(n, 0)
    let mut tail = 0.0;
    for i in 0..=m {
        if i > 0 {
            ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_c - ln2n).exp();
    }
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn side(goal_steps: u32, episodes: &[((u64, u32), bool)]) -> Side {
        salted(goal_steps, 0, episodes)
    }

    fn salted(goal_steps: u32, salt: u32, episodes: &[((u64, u32), bool)]) -> Side {
        Side {
            goal_steps,
            tokens: 8,
            paired_seeds: true,
            episodes: episodes
                .iter()
                .map(|&((w, i), r)| ((w, i, salt), r))
                .collect(),
        }
    }

    #[test]
    fn the_sign_test_matches_the_binomial_tail() {
        assert_eq!(sign_test(0, 0), 1.0);
        // 0 against 5: 2 / 32.
        assert!((sign_test(0, 5) - 0.0625).abs() < 1e-12);
        assert!((sign_test(5, 0) - 0.0625).abs() < 1e-12);
        // 3 against 3: every split is at least as uneven.
        assert_eq!(sign_test(3, 3), 1.0);
        // 13 against 25: 2 Σ_{i ≤ 13} C(38, i) / 2^38 = 0.072951 (exact integers).
        assert!(
            (sign_test(13, 25) - 0.072_951).abs() < 1e-6,
            "{}",
            sign_test(13, 25)
        );
        // Thousands of tosses stay finite: 2,400 against 2,600 is 0.0048836.
        let p = sign_test(2_400, 2_600);
        assert!((p - 0.004_883_6).abs() < 1e-6, "{p}");
    }

    #[test]
    fn the_wilson_interval_brackets_the_rate() {
        // 99 / 150: the Wilson formula evaluated by hand, (0.58104, 0.73097).
        let (lo, hi) = wilson_interval(99, 150, Z95);
        assert!(
            (lo - 0.581_04).abs() < 1e-5 && (hi - 0.730_97).abs() < 1e-5,
            "{lo} {hi}"
        );
        // 0 / 10 and 10 / 10: (0, 0.27753) and (0.72247, 1).
        let (lo, hi) = wilson_interval(0, 10, Z95);
        assert!(lo == 0.0 && (hi - 0.277_53).abs() < 1e-5, "{hi}");
        let (lo, hi) = wilson_interval(10, 10, Z95);
        assert!(hi > 0.999_999 && (lo - 0.722_47).abs() < 1e-5, "{lo}");
        assert_eq!(wilson_interval(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn a_comparison_counts_the_shared_episodes_only() {
        let a = side(
            8,
            &[
                ((1, 0), true),
                ((1, 1), true),
                ((2, 0), false),
                ((3, 0), true),
            ],
        );
        let b = side(
            8,
            &[
                ((1, 0), true),
                ((1, 1), false),
                ((2, 0), true),
                ((2, 1), true),
            ],
        );
        let c = compare(&a, &b).unwrap();
        assert_eq!((c.episodes, c.only_in_a, c.only_in_b), (3, 1, 1));
        assert_eq!((c.a.successes, c.b.successes), (2, 2));
        assert_eq!((c.a_only_reached, c.b_only_reached), (1, 1));
        assert_eq!(c.p_value, 1.0);
        assert!(
            c.text().contains("only A reaches 1, only B 1"),
            "{}",
            c.text()
        );
    }

    #[test]
    fn one_salt_a_side_matches_on_the_episode_several_on_the_salt_too() {
        // One planner on salts 0 and 1: the same episodes, other seeds.
        let s0 = salted(8, 0, &[((1, 0), true), ((1, 1), false)]);
        let s1 = salted(8, 1, &[((1, 0), false), ((1, 1), false)]);
        let c = compare(&s0, &s1).unwrap();
        assert_eq!((c.episodes, c.a_only_reached), (2, 1));
        assert!(!c.paired_seeds && !c.matched_on_salt);
        assert!(c.text().contains("other plan seeds"), "{}", c.text());
        // Two planners, each on both salts: pooled, every episode against its own salt.
        let mut a = s0.clone();
        a.episodes.extend(s1.episodes.clone());
        let mut b = salted(8, 0, &[((1, 0), true), ((1, 1), true)]);
        b.episodes
            .extend(salted(8, 1, &[((1, 0), false), ((1, 1), false)]).episodes);
        let c = compare(&a, &b).unwrap();
        assert_eq!((c.episodes, c.a.successes, c.b.successes), (4, 1, 2));
        assert_eq!((c.a_only_reached, c.b_only_reached), (0, 1));
        assert!(c.paired_seeds && c.matched_on_salt);
        // A salt only one side holds is left out.
        let c = compare(&a, &salted(8, 1, &[((1, 0), true)])).unwrap();
        assert_eq!((c.episodes, c.only_in_a), (1, 3));
    }

    #[test]
    fn other_goals_or_no_shared_episode_are_refused() {
        let a = side(8, &[((1, 0), true)]);
        let e = compare(&a, &side(16, &[((1, 0), true)])).unwrap_err();
        assert!(e.to_string().contains("not the same episodes"), "{e}");
        let e = compare(&a, &side(8, &[((2, 0), true)])).unwrap_err();
        assert!(e.to_string().contains("share no episode"), "{e}");
    }

    #[test]
    fn reports_are_read_from_their_last_line_and_bad_ones_named() {
        let scratch = tempfile::Builder::new()
            .prefix("plan8-compare-")
            .tempdir()
            .unwrap();
        let dir = scratch.path().to_path_buf();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let line = |seed: u64, steps: u32| {
            format!(
                "{{\"goal_steps\":{steps},\"tokens\":8,\"paired_seeds\":true,\"outcomes\":[\
                 {{\"world_seed\":{seed},\"index\":0,\"success\":true,\"steps\":3}}]}}"
            )
        };
        let one = write("one.json", &format!("text before\n{}\n\n", line(1, 8)));
        let two = write("two.json", &line(2, 8));
        let side = Side::read(&[one.clone(), two]).unwrap();
        assert_eq!(side.episodes.len(), 2);
        // The same episode on another salt is another seeding, not a duplicate.
        let salted = write(
            "salted.json",
            &line(1, 8).replace("\"outcomes\"", "\"seed_salt\":1,\"outcomes\""),
        );
        let side = Side::read(&[one.clone(), salted]).unwrap();
        assert_eq!(side.salts().into_iter().collect::<Vec<_>>(), [0, 1]);
        let e = Side::read(&[one.clone(), one.clone()]).unwrap_err();
        assert!(e.to_string().contains("earlier report"), "{e}");
        let far = write("far.json", &line(3, 16));
        let e = Side::read(&[one.clone(), far]).unwrap_err();
        assert!(
            e.to_string().contains("16 on 8") || e.to_string().contains("16 steps"),
            "{e}"
        );
        let bad = write("bad.json", "{\"outcomes\": 3}");
        let e = Side::read(&[bad]).unwrap_err();
        assert!(e.to_string().contains("bad.json"), "{e}");
        let empty = write("empty.json", "\n");
        assert!(
            Side::read(&[empty])
                .unwrap_err()
                .to_string()
                .contains("empty")
        );
        let missing = dir.join("missing.json");
        assert!(
            Side::read(&[missing])
                .unwrap_err()
                .to_string()
                .contains("missing.json")
        );
        assert!(Side::read(&[]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
