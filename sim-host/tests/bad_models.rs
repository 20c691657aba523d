//! `plan8-sim eval` and `bench-plan` refuse bad models before any episode or plan: the exit
//! status is 1 and the error names the file and what is wrong (truncated file, missing file,
//! wrong metadata, and an encoder and a world model from different tokenizers).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;
use tempfile::TempDir;

use plan8_onnx::synthetic::{encoder_proto, set_meta, to_bytes, world_model_proto};

/// A models folder holding `encoder` and `world_model` as the 8-token f32 files, removed when
/// dropped.
fn folder(tag: &str, encoder: &[u8], world_model: &[u8]) -> TempDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("plan8-sim-bad-{tag}-"))
        .tempdir()
        .unwrap();
    std::fs::write(dir.path().join("encoder_8tok.onnx"), encoder).unwrap();
    std::fs::write(dir.path().join("world_model_8tok.onnx"), world_model).unwrap();
    dir
}

fn refuse(sub: &[&str], models: &Path, file: &str, expect: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
        .args(sub)
        .arg("--models")
        .arg(models)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{sub:?} {file}: {stderr}");
    assert!(
        stderr.contains(file) && stderr.contains(expect),
        "{sub:?}: expected `{file}` and `{expect}` in: {stderr}"
    );
}

#[test]
fn bad_models_exit_with_status_1_and_a_named_error() {
    let enc = to_bytes(&encoder_proto());
    let wm = to_bytes(&world_model_proto());
    let eval = ["eval", "--world-seeds", "0-0", "--episodes-per-world", "1"];
    let bench = ["bench-plan", "--world-seed", "0", "--plans", "1"];

    let truncated = folder("truncated", &enc[..enc.len() / 2], &wm);
    for sub in [&eval[..], &bench[..]] {
        refuse(
            sub,
            truncated.path(),
            "encoder_8tok.onnx",
            "not a valid ONNX model",
        );
    }

    let missing = folder("missing", &enc, &wm);
    std::fs::remove_file(missing.path().join("world_model_8tok.onnx")).unwrap();
    refuse(
        &eval,
        missing.path(),
        "world_model_8tok.onnx",
        "cannot read the model file",
    );

    let mut kind = world_model_proto();
    set_meta(&mut kind, "plan8.kind", "encoder");
    let wrong_kind = folder("kind", &enc, &to_bytes(&kind));
    refuse(
        &eval,
        wrong_kind.path(),
        "world_model_8tok.onnx",
        "metadata `plan8.kind`: expected `world_model`, found `encoder`",
    );

    let mut other = world_model_proto();
    set_meta(&mut other, "plan8.tokenizer_id", "00000000deadbeef");
    let mismatched = folder("tokenizer", &enc, &to_bytes(&other));
    for sub in [&eval[..], &bench[..]] {
        refuse(sub, mismatched.path(), "world_model_8tok.onnx", "tokenizer");
    }
}

#[test]
fn a_missing_models_folder_is_named_wherever_it_came_from() {
    let run = |args: &[&str], env: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_plan8-sim"));
        c.args(args).current_dir(std::env::temp_dir());
        match env {
            Some(v) => c.env(plan8_onnx::shipped::MODELS_ENV, v),
            None => c.env_remove(plan8_onnx::shipped::MODELS_ENV),
        };
        let out = c.output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let bench = ["bench-plan", "--world-seed", "0", "--plans", "1"];
    let (code, err) = run(&bench, Some("/no/such/models"));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("PLAN8_MODELS=/no/such/models: no such models folder"),
        "{err}"
    );
    let (code, err) = run(&[&bench[..], &["--models", "/no/such/dir"]].concat(), None);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("/no/such/dir: no such models folder"), "{err}");
}

#[test]
fn a_goal_prior_without_a_usable_locator_is_refused_before_any_episode() {
    let enc = to_bytes(&encoder_proto());
    let wm = to_bytes(&world_model_proto());
    let scratch = folder("no-locator", &enc, &wm);
    let dir = scratch.path();
    let eval = [
        "eval",
        "--world-seeds",
        "0-0",
        "--episodes-per-world",
        "1",
        "--goal-prior",
        "0.1,0.1,0.1",
    ];
    // Asked for, the prior needs the file.
    refuse(
        &eval,
        dir,
        "goal_locator_8tok.onnx",
        "--goal-prior needs a goal locator",
    );
    // A locator file that is not one is refused with its name.
    std::fs::write(dir.join("goal_locator_8tok.onnx"), &wm).unwrap();
    refuse(&eval, dir, "goal_locator_8tok.onnx", "plan8.kind");
    // The shipped locator belongs to another tokenizer than the synthetic world model.
    let shipped =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../onnx/models/goal_locator_8tok.onnx");
    std::fs::copy(shipped, dir.join("goal_locator_8tok.onnx")).unwrap();
    refuse(&eval, dir, "goal_locator_8tok.onnx", "plan8.tokenizer_id");
}
