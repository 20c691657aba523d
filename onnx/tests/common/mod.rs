//! Fixture helpers shared by the parity tests (`parity.rs`, `f16.rs`) and
//! `examples/f16_parity.rs` (which includes this module by path).
#![allow(dead_code)] // each includer uses its own part

pub mod f16;

use std::path::{Path, PathBuf};

use plan8_core::{Action, WorldModel};
use plan8_onnx::OnnxWorldModel;

/// FSQ levels of the shipped models (a factorized head's 39 logits per token).
pub const LEVELS: [usize; 6] = [8, 8, 8, 5, 5, 5];

/// `onnx/` of this crate.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A committed fixture (`onnx/tests/fixtures/NAME`): its shape and values.
pub fn npy<T: npyz::Deserialize>(name: &str) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(root().join("tests/fixtures").join(name)).expect("fixture");
    let f = npyz::NpyFile::new(&bytes[..]).expect("npy header");
    let shape = f.shape().to_vec();
    (shape, f.into_vec().expect("npy data"))
}

/// Largest |a − b| (NaN-blind: check finiteness apart).
pub fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// How many of `tokens` equal the fixture's `want` at the same position.
pub fn same_tokens(tokens: &[u16], want: &[i64]) -> usize {
    tokens
        .iter()
        .zip(want)
        .filter(|(a, b)| i64::from(**a) == **b)
        .count()
}

/// (agreeing, compared) FSQ digits of `tokens` and the fixture's `want` at the same positions
/// (levels 8,8,8,5,5,5): a token differs when any of its six digits does.
pub fn same_digits(tokens: &[u16], want: &[i64]) -> (usize, usize) {
    let fsq = plan8_core::Fsq::default_levels();
    let (mut same, mut total) = (0, 0);
    for (&a, &b) in tokens.iter().zip(want) {
        let da = fsq.digits(a).expect("a token id of the encoder");
        let db = fsq
            .digits(u16::try_from(b).expect("a fixture token id"))
            .expect("a fixture token id");
        same += (0..fsq.dims()).filter(|&d| da[d] == db[d]).count();
        total += fsq.dims();
    }
    (same, total)
}

/// (agreeing, compared) per-(token, FSQ dimension) argmaxes of two factorized-head logit sets.
pub fn argmax_agreement(got: &[f32], want: &[f32]) -> (usize, usize) {
    let width: usize = LEVELS.iter().sum();
    let argmax = |v: &[f32]| {
        v.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
    };
    let (mut same, mut total) = (0, 0);
    for (g, w) in got.chunks(width).zip(want.chunks(width)) {
        let mut o = 0;
        for l in LEVELS {
            same += usize::from(argmax(&g[o..o + l]) == argmax(&w[o..o + l]));
            total += 1;
            o += l;
        }
    }
    (same, total)
}

/// Runs `wm` (8 tokens, 4 history frames) on the first `rows` world-model fixture rows and
/// returns the logits.
pub fn fixture_logits(wm: &mut OnnxWorldModel, rows: usize) -> Vec<f32> {
    let (_, hist) = npy::<i64>("wm_history.npy");
    let (_, act) = npy::<f32>("wm_action.npy");
    let (_, targ) = npy::<i64>("wm_targets.npy");
    let width = wm.head().width(&wm.info().fsq);
    let h: Vec<u16> = hist[..rows * 32].iter().map(|&t| t as u16).collect();
    let a: Vec<Action> = act[..rows * 3]
        .chunks(3)
        .map(|c| Action::new(c[0], c[1], c[2]))
        .collect();
    let t: Vec<u16> = targ[..rows * 8].iter().map(|&t| t as u16).collect();
    wm.set_context(&h, &a).expect("context");
    let mut logits = vec![0.0f32; rows * 8 * width];
    wm.predict(&t, &mut logits).expect("predict");
    logits
}

/// The ids of the world-model fixture's history (rows × 4 × 8).
pub fn fixture_history() -> Vec<i64> {
    npy::<i64>("wm_history.npy").1
}
