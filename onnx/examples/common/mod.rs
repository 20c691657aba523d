//! What the plan examples share: loading a world model or exiting with its error, and the
//! fixed random history and goal they plan from.

use plan8_core::{Fsq, HistoryWindow, Rng, TokenFrame};
use plan8_onnx::{LoadOptions, OnnxWorldModel};

/// Loads `path` with `options`, or prints the error and exits with status 1.
pub fn load_or_exit(path: &str, options: LoadOptions) -> OnnxWorldModel {
    OnnxWorldModel::load_with(path.as_ref(), options).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1);
    })
}

/// A full history of four frames and a goal frame of random valid tokens, from PRNG seed 1:
/// the same on every run and every target.
pub fn random_inputs(fsq: &Fsq) -> (HistoryWindow<8, 4>, TokenFrame<8>) {
    let mut rng = Rng::new(1);
    let mut frame =
        || core::array::from_fn::<u16, 8, _>(|_| rng.below(u32::from(fsq.codebook_size())) as u16);
    let mut history = HistoryWindow::<8, 4>::new();
    for _ in 0..4 {
        history.push(frame());
    }
    let goal = TokenFrame::new(frame());
    (history, goal)
}
