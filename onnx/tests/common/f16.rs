//! The f16 checks of `tests/f16.rs` (host) and `examples/f16_parity.rs` (the same checks on
//! aarch64 under qemu, built like `plan_fingerprint` so that it reuses that build). Each
//! returns what it measured; the callers assert the bars.

use plan8_onnx::{Arithmetic, Encoder, LoadOptions, OnnxWorldModel};

use super::{argmax_agreement, fixture_history, fixture_logits, max_abs, npy, root, same_tokens};
/// Bar on the tokens (encoder) and per-dimension argmaxes (world model) that agree with
/// onnxruntime f32, in percent.
pub const AGREE_PERCENT: usize = 95;
/// Bar on the largest difference from onnxruntime f32, as a fraction of the largest |f32
/// value| (31.6 for the fixture's logits, 4.9 for its latents): a guard against gross errors
/// (an id rounded to a wrong embedding row, an overflowed exp), while the agreement bars above
/// check what the planner uses. f16 rounds each operation to 2^-11 ≈ 0.05 % of its magnitude;
/// 2 % of the range is ~40 such steps at the top of it. Measured on these fixtures: latents
/// 0.006 on x86_64 (tract emulates f16, accumulating in f32) and 0.037 on aarch64's native f16
/// kernels under qemu (8 frames); logits 0.034 and 0.074.
pub const MAX_DIFF_OF_RANGE: f32 = 0.02;

fn range(v: &[f32]) -> f32 {
    v.iter().map(|x| x.abs()).fold(0.0, f32::max)
}

/// What one check measured.
#[derive(Debug)]
pub struct Agreement {
    /// Largest absolute difference from onnxruntime f32.
    pub max_diff: f32,
    /// Largest |onnxruntime f32 value| compared.
    pub range: f32,
    /// Whether every f16 result was finite.
    pub finite: bool,
    /// Agreeing tokens (or argmaxes).
    pub same: usize,
    /// Compared tokens (or argmaxes).
    pub total: usize,
}

impl Agreement {
    /// Whether every result is finite, `same / total` reaches [`AGREE_PERCENT`] and
    /// `max_diff` stays within [`MAX_DIFF_OF_RANGE`] of `range`.
    pub fn passes(&self) -> bool {
        self.finite
            && self.same * 100 >= AGREE_PERCENT * self.total
            && self.max_diff <= MAX_DIFF_OF_RANGE * self.range
    }
}

/// The shipped 8-token f32 encoder in f16 on the first `frames` fixture frames.
pub fn encoder(frames: usize) -> Agreement {
    let (shape, image) = npy::<u8>("encoder_image.npy");
    let b = frames.min(shape[0] as usize);
    let image = &image[..b * 64 * 64 * 3];
    let mut enc = Encoder::load_in(&root().join("models/encoder_8tok.onnx"), Arithmetic::F16)
        .expect("load the encoder in f16");
    assert_eq!(enc.arithmetic(), Arithmetic::F16);
    let latents = enc.latents(image, b).expect("latents");
    let (_, want) = npy::<f32>("encoder_latents_f32.npy");
    let want = &want[..latents.len()];
    let max_diff = max_abs(&latents, want);
    let mut tokens = vec![0u16; b * 8];
    enc.encode(image, b, &mut tokens).expect("tokens");
    let (_, want_tok) = npy::<i64>("encoder_tokens_f32.npy");
    let same = same_tokens(&tokens, &want_tok);
    Agreement {
        max_diff,
        range: range(want),
        finite: latents.iter().all(|v| v.is_finite()),
        same,
        total: tokens.len(),
    }
}

/// The shipped 8-token f32 world model in f16 on the 4 fixture rows (whose history holds ids
/// above 2,048, which f16 cannot hold exactly).
pub fn world_model() -> Agreement {
    let options = LoadOptions {
        lanes: 1,
        arithmetic: Arithmetic::F16,
        ..Default::default()
    };
    let mut wm = OnnxWorldModel::load_with(&root().join("models/world_model_8tok.onnx"), options)
        .expect("load the world model in f16");
    assert_eq!(wm.arithmetic(), Arithmetic::F16);
    assert!(
        fixture_history().iter().any(|&t| t > 2048),
        "the fixture must hold ids above 2048"
    );
    let logits = fixture_logits(&mut wm, 4);
    let (_, all) = npy::<f32>("wm_logits_f32.npy");
    // The fixture's first 4 rows (it holds 32 since session 13; f16 is emulated on x86_64).
    let want = &all[..logits.len()];
    let max_diff = max_abs(&logits, want);
    let (same, total) = argmax_agreement(&logits, want);
    Agreement {
        max_diff,
        range: range(want),
        finite: logits.iter().all(|v| v.is_finite()),
        same,
        total,
    }
}
