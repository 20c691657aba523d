//! `plan8-sim nwm-eval` on the shipped 8-token model: every planner scores the same samples,
//! the pose oracle (which knows the true dynamics and pose) beats standing still, and seeds
//! reserved for the final evaluation are refused.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::process::Command;

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../onnx/models")
}

#[test]
fn nwm_eval_scores_every_planner_on_the_same_samples() {
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
        .args([
            "nwm-eval",
            "--world-seeds",
            "900100-900101",
            "--samples-per-trajectory",
            "2",
        ])
        .args([
            "--tokens",
            "8",
            "--precision",
            "f32",
            "--costs",
            "l1",
            "--json",
            "--models",
        ])
        .arg(models())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(report["samples"], 4);
    let rows = report["rows"].as_array().unwrap();
    let planners: Vec<&str> = rows
        .iter()
        .map(|r| r["planner"].as_str().unwrap())
        .collect();
    assert_eq!(
        planners,
        [
            "zero action",
            "random actions",
            "pose oracle",
            "oracle, pixels",
            "world model",
            "oracle dynamics"
        ]
    );
    let ate = |name: &str| {
        let r = rows.iter().find(|r| r["planner"] == name).unwrap();
        assert_eq!(r["samples"], 4, "{name}");
        let a = r["ate_m"].as_f64().unwrap();
        assert!(
            a.is_finite() && a >= 0.0 && r["rpe_m"].as_f64().unwrap() >= 0.0,
            "{name}"
        );
        a
    };
    // Standing still misses by the ground truth's own travel, which is not nothing.
    assert!(
        ate("zero action") > 0.3,
        "zero action ATE {}",
        ate("zero action")
    );
    assert!(ate("pose oracle") < 0.5 * ate("zero action"));
    for name in [
        "random actions",
        "world model",
        "oracle dynamics",
        "oracle, pixels",
    ] {
        ate(name);
    }
    let wm = rows.iter().find(|r| r["planner"] == "world model").unwrap();
    assert_eq!(wm["plan_latency_ms"]["n"], 4);
    assert_eq!(report["comparisons"].as_array().unwrap().len(), 3);
    assert!(stdout.contains("world-model ATE / oracle-dynamics ATE"));
}

#[test]
fn nwm_eval_refuses_reserved_seeds_and_missing_models() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
            .arg("nwm-eval")
            .args(args)
            .arg("--models")
            .arg(models())
            .output()
            .unwrap()
    };
    let out = run(&["--world-seeds", "999999-1000000", "--tokens", "8"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("reserved"));
    let empty = tempfile::Builder::new()
        .prefix("plan8-nwm-empty-")
        .tempdir()
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
        .args([
            "nwm-eval",
            "--world-seeds",
            "900100-900100",
            "--tokens",
            "8",
            "--models",
        ])
        .arg(empty.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("encoder_8tok.onnx"));
}
