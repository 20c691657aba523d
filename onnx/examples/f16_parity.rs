//! The f16 checks of `tests/f16.rs` as a program, for aarch64 under qemu: built like
//! `plan_fingerprint` (`cargo build --release --example`), it reuses that build of tract
//! instead of a test-profile one. Exits 1 when a bar fails.
//!
//! ```text
//! TRACT_CPU_AARCH64_KIND=a55 qemu-aarch64 -cpu max -L /usr/aarch64-linux-gnu \
//!     target/aarch64-unknown-linux-gnu/release/examples/f16_parity [FRAMES]
//! ```
#![allow(clippy::expect_used, clippy::panic)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::f16 as checks;
use plan8_onnx::Arithmetic;

fn main() {
    let frames = std::env::args().nth(1).map_or(8, |s| {
        s.parse().expect("FRAMES: a number of fixture frames")
    });
    // std's HWCAP probe, and tract's own (which reads /proc/cpuinfo; qemu-user 7 shows the
    // host's there, so scripts/test.sh names the CPU with TRACT_CPU_AARCH64_KIND=a55).
    println!(
        "native f16: {}, tract f16 kernels: {}",
        Arithmetic::native_f16(),
        tract_linalg::has_fp16()
    );
    let t = std::time::Instant::now();
    let enc = checks::encoder(frames);
    println!(
        "f16 encoder vs onnxruntime f32 ({frames} frames): {enc:?} ({:.0} s)",
        t.elapsed().as_secs_f64()
    );
    let t = std::time::Instant::now();
    let wm = checks::world_model();
    println!(
        "f16 world model vs onnxruntime f32: {wm:?} ({:.0} s)",
        t.elapsed().as_secs_f64()
    );
    let ok = enc.passes() && wm.passes();
    println!("f16 parity: {}", if ok { "ok" } else { "FAILED" });
    std::process::exit(i32::from(!ok));
}
