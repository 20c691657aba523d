//! ATE and RPE agree with the Python `evo` package on committed vectors
//! (`tests/data/evo_vectors.json`, made by `scripts/evo/make_vectors.py`; Python is not needed
//! to run this test).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_sim_host::eval::stats::{Position, ate_m, rpe_m};
use serde::Deserialize;

#[derive(Deserialize)]
struct Vectors {
    evo_version: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    truth: Vec<Position>,
    estimate: Vec<Position>,
    ate_m: f64,
    rpe_m: f64,
}

fn vectors() -> Vectors {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/evo_vectors.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn ate_and_rpe_agree_with_evo_to_1e_6_on_committed_vectors() {
    let v = vectors();
    assert!(v.evo_version.starts_with("v1."), "{}", v.evo_version);
    assert!(v.cases.len() >= 20);
    for c in &v.cases {
        let ate = ate_m(&c.estimate, &c.truth).unwrap();
        let rpe = rpe_m(&c.estimate, &c.truth).unwrap();
        assert!(
            (ate - c.ate_m).abs() <= 1e-6,
            "{}: ATE {ate} vs evo {}",
            c.name,
            c.ate_m
        );
        assert!(
            (rpe - c.rpe_m).abs() <= 1e-6,
            "{}: RPE {rpe} vs evo {}",
            c.name,
            c.rpe_m
        );
    }
}

#[test]
fn evo_vectors_include_the_identical_case_with_zero_errors() {
    let v = vectors();
    let c = v.cases.iter().find(|c| c.name == "identical").unwrap();
    assert_eq!(c.ate_m, 0.0);
    assert_eq!(ate_m(&c.estimate, &c.truth).unwrap(), 0.0);
    assert_eq!(rpe_m(&c.estimate, &c.truth).unwrap(), 0.0);
}
