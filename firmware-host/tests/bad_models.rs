//! `plan8-planner` refuses a bad world model before it opens any link: the error names the
//! file and what is wrong, and the exit status is 1 (truncated file, missing file, wrong
//! metadata, wrong input shape).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;

use plan8_onnx::synthetic::{TempFile, set_meta, to_bytes, vi, world_model_proto, write_temp};
use tract_onnx::pb::tensor_proto::DataType;

fn write(name: &str, bytes: &[u8]) -> TempFile {
    write_temp("bad-models", name, bytes).unwrap()
}

/// Runs the planner on `model` with a link that would block forever if it were ever opened.
fn refuse(model: &Path, expect: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-planner"))
        .args(["--link", "stdio", "--run-seconds", "5", "--world-model"])
        .arg(model)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{}: {stderr}", model.display());
    assert!(
        stderr.contains(&*model.to_string_lossy()) && stderr.contains(expect),
        "{}: expected `{expect}` in: {stderr}",
        model.display()
    );
}

#[test]
fn bad_world_models_exit_with_status_1_and_a_named_error() {
    let good = to_bytes(&world_model_proto());
    refuse(
        &write("truncated.onnx", &good[..good.len() / 2]),
        "not a valid ONNX model",
    );
    refuse(
        &std::env::temp_dir().join("plan8-no-such-model.onnx"),
        "cannot read the model file",
    );
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.kind", "encoder");
    refuse(
        &write("kind.onnx", &to_bytes(&m)),
        "metadata `plan8.kind`: expected `world_model`, found `encoder`",
    );
    let mut m = world_model_proto();
    m.graph.as_mut().unwrap().input[0] = vi("history", DataType::Int64, &["B", "3", "8"]);
    refuse(
        &write("shape.onnx", &to_bytes(&m)),
        "tensor `history`: expected input of type int64 and shape [B, 4, 8]",
    );
}

#[test]
fn a_negative_goal_prior_after_a_space_is_refused_by_its_own_parser() {
    // Without `allow_hyphen_values` clap took `-1,0,0` for a flag and said nothing of spreads.
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-planner"))
        .args([
            "--link",
            "stdio",
            "--run-seconds",
            "1",
            "--goal-prior",
            "-1,0,0",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("cannot be negative"), "{stderr}");
    assert!(!stderr.contains("unexpected argument"), "{stderr}");
}
