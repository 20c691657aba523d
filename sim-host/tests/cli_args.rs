//! `plan8-sim`'s command line: spreads given after a space start with `-` when negative, and its
//! own parser refuses them and says why, where clap alone would take them for a flag; the oracle
//! locator's options are refused where they cannot apply; the camera's field of view reaches a
//! dataset's manifest, and one outside the renderer's range is refused.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::Command;

#[test]
fn negative_spreads_after_a_space_are_refused_by_their_own_parser() {
    for flag in ["--goal-prior", "--init-std"] {
        let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
            .args(["eval", "--world-seeds", "0-0", flag, "-1,0,0"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag}: {stderr}");
        assert!(stderr.contains("cannot be negative"), "{flag}: {stderr}");
        assert!(!stderr.contains("unexpected argument"), "{flag}: {stderr}");
    }
}

#[test]
fn the_oracle_locators_noise_and_where_it_cannot_run_are_refused_with_the_reason() {
    let cases: [(&[&str], &str); 7] = [
        (
            &["--locator-pixels", "p.onnx"],
            "answers the oracle locator's readings",
        ),
        (
            &[
                "--locator",
                "oracle",
                "--locator-noise",
                "0.3",
                "--locator-pixels",
                "p.onnx",
            ],
            "without noise",
        ),
        (&["--locator-noise", "0.3"], "add --locator oracle"),
        (
            &["--locator", "oracle", "--decompose"],
            "evaluate the model row alone",
        ),
        (
            &["--locator", "oracle", "--locator-noise", "-1"],
            "0..=10 m",
        ),
        (
            &["--locator", "oracle", "--locator-noise", "NaN"],
            "0..=10 m",
        ),
        (&["--locator", "oracle", "--realtime"], "in lockstep"),
    ];
    for (flags, why) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
            .args(["eval", "--world-seeds", "0-0"])
            .args(flags)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flags:?}: {stderr}");
        assert!(stderr.contains(why), "{flags:?}: {stderr}");
    }
}

#[test]
fn the_field_of_view_flag_reaches_the_manifest_and_a_wrong_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
        .args([
            "dataset",
            "--seeds",
            "0..1",
            "--trajectories-per-world",
            "1",
        ])
        .args(["--frames-per-trajectory", "3", "--hfov-deg", "120", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let manifest = std::fs::read_to_string(dir.path().join("manifest.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    let hfov = v["camera"]["hfov_rad"].as_f64().unwrap();
    assert!((hfov - 120f64.to_radians()).abs() < 1e-5, "{hfov}");
    for bad in ["200", "1", "NaN"] {
        let out = Command::new(env!("CARGO_BIN_EXE_plan8-sim"))
            .args(["render", "--seed", "0", "--hfov-deg", bad, "--out"])
            .arg(dir.path().join("view.png"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad}: {stderr}");
        assert!(stderr.contains("field of view"), "{bad}: {stderr}");
    }
}
