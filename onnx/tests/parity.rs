//! tract vs onnxruntime on the committed parity fixtures (`onnx/tests/fixtures/README.md`):
//! the shipped encoder and world model, f32 and int8, and the tiny joint-head export.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use plan8_core::{Action, WorldModel};
use plan8_onnx::{Encoder, OnnxWorldModel};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn npy<T: npyz::Deserialize>(name: &str) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(root().join("tests/fixtures").join(name)).unwrap();
    let f = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = f.shape().to_vec();
    (shape, f.into_vec().unwrap())
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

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
fn encoder_int8_tokens_agree_with_onnxruntime_on_95_percent() {
    let (shape, image) = npy::<u8>("encoder_image.npy");
    let b = shape[0] as usize;
    let mut enc = Encoder::load(&root().join("models/encoder_8tok_int8.onnx")).unwrap();
    let mut tokens = vec![0u16; b * 8];
    enc.encode(&image, b, &mut tokens).unwrap();
    let (_, want) = npy::<i64>("encoder_tokens_int8.npy");
    let same = tokens
        .iter()
        .zip(&want)
        .filter(|(a, b)| i64::from(**a) == **b)
        .count();
    eprintln!(
        "tract vs onnxruntime, int8 encoder: {same}/{} tokens agree",
        want.len()
    );
    assert!(
        same * 100 >= 95 * want.len(),
        "{same}/{} tokens agree",
        want.len()
    );
}

fn run_wm(file: &Path, rows: usize) -> (Vec<f32>, usize) {
    let (_, hist) = npy::<i64>("wm_history.npy");
    let (_, act) = npy::<f32>("wm_action.npy");
    let (_, targ) = npy::<i64>("wm_targets.npy");
    let mut wm = OnnxWorldModel::load(file).unwrap();
    let width = wm.head().width(&wm.info().fsq);
    let h: Vec<u16> = hist[..rows * 32].iter().map(|&t| t as u16).collect();
    let a: Vec<Action> = act[..rows * 3]
        .chunks(3)
        .map(|c| Action::new(c[0], c[1], c[2]))
        .collect();
    let t: Vec<u16> = targ[..rows * 8].iter().map(|&t| t as u16).collect();
    wm.set_context(&h, &a).unwrap();
    let mut logits = vec![0.0f32; rows * 8 * width];
    wm.predict(&t, &mut logits).unwrap();
    (logits, width)
}

#[test]
fn world_model_f32_logits_match_onnxruntime_within_1e_4() {
    let (logits, _) = run_wm(&root().join("models/world_model_8tok.onnx"), 4);
    let (_, want) = npy::<f32>("wm_logits_f32.npy");
    let err = max_abs(&logits, &want);
    assert!(err <= 1e-4, "max |tract − onnxruntime| = {err}");
}

#[test]
fn world_model_int8_argmax_agrees_with_onnxruntime_on_95_percent() {
    let (logits, _) = run_wm(&root().join("models/world_model_8tok_int8.onnx"), 4);
    let (_, want) = npy::<f32>("wm_logits_int8.npy");
    let levels = [8usize, 8, 8, 5, 5, 5];
    let argmax = |v: &[f32]| {
        v.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
    };
    let (mut same, mut total) = (0, 0);
    for (g, w) in logits.chunks(39).zip(want.chunks(39)) {
        let mut o = 0;
        for l in levels {
            same += usize::from(argmax(&g[o..o + l]) == argmax(&w[o..o + l]));
            total += 1;
            o += l;
        }
    }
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
