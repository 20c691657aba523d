//! f16 arithmetic (`Arithmetic::F16`: tract's f32→f16 translation of an f32 export) against
//! onnxruntime's f32 results on the committed parity fixtures. f16 keeps ~3 significant
//! digits, so the bars are agreement bars, not the 1e-4 of f32: tokens (the encoder's output
//! after FSQ) and per-dimension argmaxes (what MaskGIT samples greedily) on ≥ 95 %, and the
//! raw values finite and within 2 % of their range (`common/f16.rs`). On x86_64 tract emulates f16 (slow, same
//! graph); `scripts/test.sh` runs the same checks on aarch64 with FEAT_FP16 under
//! `qemu-aarch64 -cpu max` (`examples/f16_parity.rs`), where tract's native f16 kernels run.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::f16 as checks;
use common::root;
use plan8_onnx::{Arithmetic, Encoder, ModelError};

#[test]
fn f16_encoder_tokens_agree_with_onnxruntime_f32() {
    let r = checks::encoder(32);
    eprintln!("f16 encoder vs onnxruntime f32: {r:?}");
    assert!(r.passes(), "{r:?}");
}

#[test]
fn f16_world_model_argmax_agrees_with_onnxruntime_f32() {
    let r = checks::world_model();
    eprintln!("f16 world model vs onnxruntime f32: {r:?}");
    assert!(r.passes(), "{r:?}");
}

#[test]
fn f16_arithmetic_is_refused_for_an_int8_export() {
    let path = root().join("models/encoder_8tok_int8.onnx");
    match Encoder::load_in(&path, Arithmetic::F16) {
        Err(
            e @ ModelError::Metadata {
                key: "plan8.precision",
                ..
            },
        ) => {
            let msg = e.to_string();
            assert!(
                msg.contains("encoder_8tok_int8.onnx") && msg.contains("int8"),
                "{msg}"
            );
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("an int8 export was accepted for f16 arithmetic"),
    }
}
