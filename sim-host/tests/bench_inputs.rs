//! `plan8-sim bench-plan --inputs FILE` plans from given tokens (an earlier report's
//! `inputs`) on the shipped models, times the plans the file marks timed and echoes the same
//! tokens; a file it cannot use is refused with status 1 and an error that says why.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::{Command, Output};

use plan8_onnx::synthetic::{TempFile, write_temp};

/// A small search, so that the unoptimised test build plans in moments.
const SMALL: [&str; 6] = ["--population", "8", "--rollouts", "1", "--elites", "2"];

fn bench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
        .arg("bench-plan")
        .args(SMALL)
        .args(args)
        .arg("--models")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../onnx/models"))
        .output()
        .unwrap()
}

fn last_json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

/// `text` as the file `name` in a temporary folder of its own, removed when dropped.
fn write(name: &str, text: &str) -> TempFile {
    write_temp("bench-inputs", name, text.as_bytes()).unwrap()
}

#[test]
fn plans_from_given_tokens_and_refuses_files_it_cannot_use() {
    // The inputs, made from frames of a world.
    let made = bench(&[
        "--json",
        "--with-inputs",
        "--plans",
        "2",
        "--warmup",
        "1",
        "--world-seed",
        "3",
    ]);
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let inputs = last_json(&made)["inputs"].clone();
    assert_eq!(inputs.as_array().unwrap().len(), 3);
    let file = write("inputs.json", &inputs.to_string());

    let given = bench(&[
        "--json",
        "--with-inputs",
        "--inputs",
        file.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&given.stderr);
    assert!(given.status.success(), "{stderr}");
    let report = last_json(&given);
    assert_eq!(
        report["inputs"], inputs,
        "the plans start from the file's tokens"
    );
    assert_eq!(report["plans"], 2, "the file marks 2 plans timed");
    assert_eq!(report["plan_times_ms"].as_array().unwrap().len(), 2);
    assert_eq!(report["encode_ms"]["n"], 0, "no encoder ran");
    assert_eq!(report["matmul_peak_gflop_per_s"], 0.0, "no peak probe ran");
    assert!(String::from_utf8_lossy(&given.stdout).contains("planned from given tokens"));

    // Files it cannot use.
    let frame = |t: u32| format!("[{t},1,2,3,4,5,6,7]");
    let one = |history: &str, goal: &str, timed: bool| {
        format!("[{{\"history\":{history},\"goal\":{goal},\"timed\":{timed}}}]")
    };
    let four = format!("[{0},{0},{0},{0}]", frame(1));
    let cases = [
        (
            "not_json.json",
            "plan 1".to_string(),
            "not a JSON array of plan inputs",
        ),
        (
            "three_frames.json",
            one(&format!("[{0},{0},{0}]", frame(1)), &frame(1), true),
            "3 history frames",
        ),
        (
            "short_goal.json",
            one(&four, "[1,2,3]", true),
            "the goal has 3 tokens, the model 8",
        ),
        (
            "out_of_range.json",
            one(&four, &frame(64_000), true),
            "holds token 64000; the codebook has 64000",
        ),
        (
            "untimed.json",
            one(&four, &frame(1), false),
            "marks no plan as timed",
        ),
    ];
    for (name, text, says) in cases {
        let path = write(name, &text);
        let out = bench(&["--inputs", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert!(
            stderr.contains(says),
            "{name}: expected `{says}` in: {stderr}"
        );
    }
    let missing = bench(&["--inputs", "/no/such/inputs.json"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/no/such/inputs.json"));
}
