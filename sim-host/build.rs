//! Turns `seeds.json`, the one definition of plan8's world seed ranges (the Python package
//! reads the same file), into Rust constants.
// A build script reports a bad input by failing the build, which is what panicking does here.
#![allow(clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

fn range(v: &serde_json::Value, key: &str) -> (u64, u64) {
    let pair = v[key]
        .as_array()
        .and_then(|a| Some((a.first()?.as_u64()?, a.get(1)?.as_u64()?)));
    match pair {
        Some((a, b)) if a < b => (a, b),
        _ => panic!("seeds.json: `{key}` must be [start, end) with start < end"),
    }
}

fn main() {
    println!("cargo::rerun-if-changed=seeds.json");
    let text = std::fs::read_to_string("seeds.json").expect("seeds.json next to Cargo.toml");
    let v: serde_json::Value = serde_json::from_str(&text).expect("seeds.json is JSON");
    let (train_start, train_end) = range(&v, "train");
    let (dev_start, dev_end) = range(&v, "dev");
    let held_out = v["held_out_from"]
        .as_u64()
        .expect("seeds.json: `held_out_from` is an integer");
    assert!(
        train_end <= dev_start && dev_end <= held_out,
        "seeds.json: train, dev and held-out ranges must follow each other"
    );
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("seeds.rs");
    let code = format!(
        "/// Seeds at and above this value are reserved for the final held-out evaluation: never train,\n\
         /// tune, select models or write tests on them.\n\
         pub const HELD_OUT_SEED_START: u64 = {held_out};\n\n\
         /// World seeds meant for training.\n\
         pub const TRAIN_SEEDS: std::ops::Range<u64> = {train_start}..{train_end};\n\n\
         /// World seeds kept out of training for development evaluation (unseen worlds).\n\
         pub const DEV_SEEDS: std::ops::Range<u64> = {dev_start}..{dev_end};\n"
    );
    std::fs::write(out, code).expect("write seeds.rs into OUT_DIR");
}
