//! `plan8-sim`'s spreads given after a space start with `-` when negative: its own parser
//! refuses them and says why, where clap alone would take them for a flag.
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
