//! The shipped goal locator: the native computation against tract's run of its graph on random
//! frames, and clear errors for files that are not a goal locator, are truncated, belong to
//! another tokenizer or do not compute what they record.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use plan8_core::rng::SplitMix64;
use plan8_onnx::locator::REFERENCE_POSE_KEY;
use plan8_onnx::synthetic::{self, read_model, set_meta, to_bytes, write_temp};
use plan8_onnx::{Ensemble, LoadOptions, ModelError, OnnxGoalLocator, OnnxWorldModel};
use tract_onnx::prelude::*;

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

#[test]
fn the_native_locator_computes_what_tract_computes_of_the_shipped_graph() {
    let path = shipped("goal_locator_8tok.onnx");
    let loc = OnnxGoalLocator::load(&path).unwrap();
    let n = loc.info().tokens;
    let k = u64::from(loc.info().fsq.codebook_size());
    let rows = 64;
    let mut rng = SplitMix64::new(9);
    let ids: Vec<i64> = (0..2 * rows * n)
        .map(|_| (rng.next_u64() % k) as i64)
        .collect();
    let plan = tract_onnx::onnx()
        .model_for_path(&path)
        .unwrap()
        .with_input_fact(0, i64::fact([rows, n]).into())
        .unwrap()
        .with_input_fact(1, i64::fact([rows, n]).into())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let now = Tensor::from_shape(&[rows, n], &ids[..rows * n]).unwrap();
    let goal = Tensor::from_shape(&[rows, n], &ids[rows * n..]).unwrap();
    let out = plan.run(tvec![now.into(), goal.into()]).unwrap();
    let tract: Vec<f32> = out[0]
        .to_plain_array_view::<f32>()
        .unwrap()
        .iter()
        .copied()
        .collect();
    let mut worst = 0.0f32;
    for r in 0..rows {
        let to_u16 = |s: &[i64]| s.iter().map(|&v| v as u16).collect::<Vec<_>>();
        let a = to_u16(&ids[r * n..(r + 1) * n]);
        let b = to_u16(&ids[(rows + r) * n..(rows + r + 1) * n]);
        let native = loc.locator().outputs(&a, &b).unwrap();
        for (x, y) in native.iter().zip(&tract[r * 4..(r + 1) * 4]) {
            worst = worst.max((x - y).abs());
        }
        let pose = loc.locate(&a, &b).unwrap();
        assert!(pose.is_finite());
    }
    assert!(worst < 1e-4, "native and tract differ by {worst}");
}

#[test]
fn files_that_are_not_this_locator_are_refused_with_the_reason() {
    let path = shipped("goal_locator_8tok.onnx");
    let bytes = std::fs::read(&path).unwrap();
    // Truncated.
    let cut = write_temp(
        "locator-cut",
        "goal_locator_8tok.onnx",
        &bytes[..bytes.len() / 2],
    )
    .unwrap();
    let e = OnnxGoalLocator::load(&cut).unwrap_err();
    assert!(matches!(e, ModelError::NotOnnx { .. }), "{e}");
    // A world model is not a locator.
    let e = OnnxGoalLocator::load(&shipped("world_model_8tok.onnx")).unwrap_err();
    assert!(e.to_string().contains("plan8.kind"), "{e}");
    // A recorded reference the graph does not compute.
    let mut m = read_model(&path).unwrap();
    let reference = m
        .metadata_props
        .iter()
        .find(|p| p.key == REFERENCE_POSE_KEY)
        .unwrap()
        .value
        .clone();
    let mut values: Vec<f32> = reference.split(',').map(|v| v.parse().unwrap()).collect();
    values[6] += 0.01;
    let tampered: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    set_meta(&mut m, REFERENCE_POSE_KEY, &tampered.join(","));
    let p = write_temp("locator-ref", "goal_locator_8tok.onnx", &to_bytes(&m)).unwrap();
    let e = OnnxGoalLocator::load(&p).unwrap_err().to_string();
    assert!(e.contains("probe row 1, output 2"), "{e}");
    // No reference at all.
    m.metadata_props.retain(|p| p.key != REFERENCE_POSE_KEY);
    let p = write_temp("locator-noref", "goal_locator_8tok.onnx", &to_bytes(&m)).unwrap();
    let e = OnnxGoalLocator::load(&p).unwrap_err().to_string();
    assert!(e.contains("records no plan8.reference_pose"), "{e}");
}

#[test]
fn a_world_model_takes_only_a_locator_of_its_own_tokenizer() {
    let loc = OnnxGoalLocator::load(&shipped("goal_locator_8tok.onnx")).unwrap();
    let wm = OnnxWorldModel::load_with(&shipped("world_model_8tok.onnx"), LoadOptions::default())
        .unwrap();
    let Ok(ens) = Ensemble::new(vec![wm])
        .unwrap()
        .with_goal_locator(loc.clone())
    else {
        panic!("the shipped locator was refused beside the shipped world model");
    };
    assert!(ens.goal_locator().is_some());
    let p = write_temp(
        "locator-synthetic-wm",
        "world_model_8tok.onnx",
        &to_bytes(&synthetic::world_model_proto()),
    )
    .unwrap();
    let other = OnnxWorldModel::load_with(&p, LoadOptions::default()).unwrap();
    let Err(e) = Ensemble::new(vec![other]).unwrap().with_goal_locator(loc) else {
        panic!("a locator of another tokenizer was taken");
    };
    assert!(e.to_string().contains("plan8.tokenizer_id"), "{e}");
}
