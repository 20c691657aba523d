//! tract vs onnxruntime on the committed parity fixtures (`onnx/tests/fixtures/README.md`):
//! the shipped encoder and world model, f32 and int8, and the tiny joint-head export; the f32
//! world model also on the native runtime.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::path::Path;

use common::{argmax_agreement, fixture_logits, max_abs, npy, root, same_digits, same_tokens};
use plan8_core::WorldModel;
use plan8_onnx::{Encoder, LoadOptions, OnnxWorldModel, Runtime};

#[test]
fn encoder_f32_latents_match_onnxruntime_within_1e_4_and_tokens_exactly() {
    let (shape, image) = npy::<u8>("encoder_image.npy");
    let b = shape[0] as usize;
    let mut enc = Encoder::load(&root().join("models/encoder_8tok.onnx")).unwrap();
    let latents = enc.latents(&image, b).unwrap();
    let (_, want) = npy::<f32>("encoder_latents_f32.npy");
    let err = max_abs(&latents, &want);
    assert!(err <= 1e-4, "max |tract − onnxruntime| = {err}");
    let mut tokens = vec![0u16; b * 8];
    enc.encode(&image, b, &mut tokens).unwrap();
    let (_, want_tok) = npy::<i64>("encoder_tokens_f32.npy");
    let got: Vec<i64> = tokens.iter().map(|&t| i64::from(t)).collect();
    assert_eq!(got, want_tok);
}

#[test]
fn encoder_int8_digits_agree_with_onnxruntime_on_95_percent_and_latents_within_0_1() {
    // tract's int8 kernels round differently from onnxruntime's: the latents differ by a few
    // thousandths, and a token flips when any of its six digits crosses an FSQ boundary, so the
    // share of whole tokens that agree depends on how near the model's latents sit to the
    // boundaries (session 23's pixel-ranked encoder: 233 / 256 whole tokens, 98.3 % of digits;
    // the encoder before it: 245 / 256, 99.2 %). The bar is on digits, as the world model's
    // int8 test has it on per-dimension argmaxes (onnx/tests/fixtures/README.md).
    let (shape, image) = npy::<u8>("encoder_image.npy");
    let b = shape[0] as usize;
    let mut enc = Encoder::load(&root().join("models/encoder_8tok_int8.onnx")).unwrap();
    let latents = enc.latents(&image, b).unwrap();
    let (_, want_latents) = npy::<f32>("encoder_latents_int8.npy");
    let err = max_abs(&latents, &want_latents);
    let mut tokens = vec![0u16; b * 8];
    enc.encode(&image, b, &mut tokens).unwrap();
    let (_, want) = npy::<i64>("encoder_tokens_int8.npy");
    let (same, total) = same_digits(&tokens, &want);
    eprintln!(
        "tract vs onnxruntime, int8 encoder: {same}/{total} digits, {}/{} whole tokens agree, \
         latents within {err}",
        same_tokens(&tokens, &want),
        want.len()
    );
    assert!(latents.iter().all(|v| v.is_finite()));
    assert!(err <= 0.1, "max |tract − onnxruntime| = {err}");
    assert!(same * 100 >= 95 * total, "{same}/{total} digits agree");
}

/// Rows of the world-model fixture (`wm_history.npy` is `[rows, 4, 8]`).
fn fixture_rows() -> usize {
    usize::try_from(npy::<i64>("wm_history.npy").0[0]).unwrap()
}

fn run_wm(file: &Path, rows: usize) -> (Vec<f32>, usize) {
    run_wm_on(file, rows, Runtime::Auto)
}

fn run_wm_on(file: &Path, rows: usize, runtime: Runtime) -> (Vec<f32>, usize) {
    let options = LoadOptions {
        runtime,
        ..Default::default()
    };
    let mut wm = OnnxWorldModel::load_with(file, options).unwrap();
    let width = wm.head().width(&wm.info().fsq);
    (fixture_logits(&mut wm, rows), width)
}

#[test]
fn world_model_f32_logits_match_onnxruntime_within_1e_4() {
    for runtime in [Runtime::Tract, Runtime::Native] {
        let (logits, _) = run_wm_on(
            &root().join("models/world_model_8tok.onnx"),
            fixture_rows(),
            runtime,
        );
        let (_, want) = npy::<f32>("wm_logits_f32.npy");
        let err = max_abs(&logits, &want);
        assert!(
            err <= 1e-4,
            "max |{} − onnxruntime| = {err}",
            runtime.name()
        );
    }
}

#[test]
fn world_model_int8_argmax_agrees_with_onnxruntime_on_95_percent() {
    let (logits, _) = run_wm(
        &root().join("models/world_model_8tok_int8.onnx"),
        fixture_rows(),
    );
    let (_, want) = npy::<f32>("wm_logits_int8.npy");
    let (same, total) = argmax_agreement(&logits, &want);
    eprintln!(
        "tract vs onnxruntime, int8 world model: {same}/{total} (token, dimension) argmaxes agree"
    );
    assert!(
        same * 100 >= 95 * total,
        "{same}/{total} (token, dimension) argmaxes agree"
    );
}

#[test]
fn joint_head_export_matches_onnxruntime_within_1e_4() {
    let (logits, width) = run_wm(
        &root().join("tests/fixtures/world_model_joint_tiny.onnx"),
        1,
    );
    assert_eq!(width, 64_000);
    let (_, want) = npy::<f32>("joint_logits_f32.npy");
    let err = max_abs(&logits, &want);
    assert!(err <= 1e-4, "max |tract − onnxruntime| = {err}");
}
