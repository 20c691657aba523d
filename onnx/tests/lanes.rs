//! Splitting a batch over lanes (parallel tract states, some with plans optimised for a fixed
//! chunk size) must not change what the world model predicts: every row's logits equal those
//! of one state with the plan for any batch, for batch sizes that split evenly and unevenly.
//! (On tract: the native runtime's lanes are tested in `native.rs`.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;

use plan8_core::{Action, Rng, WorldModel};
use plan8_onnx::{LoadOptions, OnnxWorldModel, Runtime};

const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/world_model_8tok.onnx");

fn predict(wm: &mut OnnxWorldModel, b: usize, seed: u32) -> Vec<f32> {
    let mut rng = Rng::new(seed.into());
    let history: Vec<u16> = (0..b * 32).map(|_| rng.below(64_001) as u16).collect();
    let actions: Vec<Action> = (0..b)
        .map(|_| {
            Action::new(
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
            )
        })
        .collect();
    let targets: Vec<u16> = (0..b * 8)
        .map(|i| {
            if i % 3 == 0 {
                64_000
            } else {
                rng.below(64_000) as u16
            }
        })
        .collect();
    let mut logits = vec![f32::NAN; b * 8 * 39];
    wm.set_context(&history, &actions).unwrap();
    wm.predict(&targets, &mut logits).unwrap();
    // A second call on the same context reuses the target buffers: same answer.
    let mut again = vec![f32::NAN; b * 8 * 39];
    wm.predict(&targets, &mut again).unwrap();
    assert_eq!(logits, again, "batch {b}: a repeated call differs");
    logits
}

#[test]
fn lanes_and_fixed_batch_plans_predict_what_one_state_does() {
    assert!(
        Path::new(SHIPPED).exists(),
        "{SHIPPED} is missing: the shipped models are part of the repository"
    );
    let one = LoadOptions {
        lanes: 1,
        batch: None,
        runtime: Runtime::Tract,
        ..Default::default()
    };
    let mut reference = OnnxWorldModel::load_with(SHIPPED.as_ref(), one).unwrap();
    for (lanes, batch) in [(2, Some(240)), (3, Some(240)), (2, None)] {
        let mut wm = OnnxWorldModel::load_with(
            SHIPPED.as_ref(),
            LoadOptions {
                lanes,
                batch,
                runtime: Runtime::Tract,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(wm.lanes(), lanes);
        for (b, seed) in [(240, 1), (1, 2), (7, 3), (241, 4)] {
            let want = predict(&mut reference, b, seed);
            let got = predict(&mut wm, b, seed);
            assert!(got.iter().all(|v| v.is_finite()), "batch {b}: NaN left");
            let worst = want
                .iter()
                .zip(&got)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst <= 1e-4,
                "lanes {lanes}, batch hint {batch:?}, batch {b}: logits differ by {worst}"
            );
        }
    }
}
