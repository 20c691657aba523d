//! `plan8_onnx::Ensemble` deals row `i` of every batch to member `i mod M`: each row's logits
//! are what its member predicts for that row on its own, a one-member ensemble is the model,
//! and members that disagree on what they read are refused with the key that differs.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::{Action, WorldModel};
use plan8_onnx::synthetic::{set_meta, to_bytes, world_model_proto, write_temp};
use plan8_onnx::{Ensemble, ModelError, OnnxWorldModel};
use tract_onnx::pb::ModelProto;

const W: usize = 8 * 39;

/// The synthetic world model with its action weights scaled by `scale` (so members differ).
fn proto(scale: f32) -> ModelProto {
    let mut m = world_model_proto();
    let g = m.graph.as_mut().unwrap();
    let v = g.initializer.iter_mut().find(|t| t.name == "v").unwrap();
    v.float_data.iter_mut().for_each(|x| *x *= scale);
    m
}

fn load(name: &str, m: &ModelProto) -> OnnxWorldModel {
    let path = write_temp("ensemble-tests", name, &to_bytes(m)).unwrap();
    OnnxWorldModel::load(&path).unwrap()
}

fn batch(b: usize) -> (Vec<u16>, Vec<Action>, Vec<u16>) {
    let history = (0..b * 32).map(|i| (i * 7 % 64_000) as u16).collect();
    let actions = (0..b)
        .map(|i| Action::new(0.1 * i as f32, -0.05 * i as f32, 0.2 - 0.03 * i as f32))
        .collect();
    let targets = (0..b * 8)
        .map(|i| {
            if i % 3 == 0 {
                64_000
            } else {
                (i * 131 % 64_000) as u16
            }
        })
        .collect();
    (history, actions, targets)
}

fn predict(wm: &mut impl WorldModel<Error = ModelError>, b: usize) -> Vec<f32> {
    let (history, actions, targets) = batch(b);
    let mut logits = vec![f32::NAN; b * W];
    wm.set_context(&history, &actions).unwrap();
    wm.predict(&targets, &mut logits).unwrap();
    logits
}

/// What `wm` predicts for row `row` of the batch of `b` rows, given that row alone.
fn alone(wm: &mut OnnxWorldModel, b: usize, row: usize) -> Vec<f32> {
    let (history, actions, targets) = batch(b);
    let mut logits = vec![f32::NAN; W];
    wm.set_context(&history[row * 32..(row + 1) * 32], &actions[row..=row])
        .unwrap();
    wm.predict(&targets[row * 8..(row + 1) * 8], &mut logits)
        .unwrap();
    logits
}

#[test]
fn each_row_is_predicted_by_its_member() {
    let scales = [1.0, -2.0, 0.5];
    let mut singles: Vec<OnnxWorldModel> = scales
        .iter()
        .enumerate()
        .map(|(k, &s)| load(&format!("m{k}.onnx"), &proto(s)))
        .collect();
    let members = scales
        .iter()
        .enumerate()
        .map(|(k, &s)| load(&format!("e{k}.onnx"), &proto(s)))
        .collect();
    let mut ensemble = Ensemble::new(members).unwrap();
    // 7 rows: the members get 3, 2 and 2 of them; 3 and 1 rows: one or none each.
    for b in [7, 3, 1] {
        let got = predict(&mut ensemble, b);
        for row in 0..b {
            let want = alone(&mut singles[row % 3], b, row);
            assert_eq!(
                &got[row * W..(row + 1) * W],
                &want[..],
                "batch {b}, row {row}"
            );
        }
    }
    // The members differ on the same row, so a row dealt to another member would have shown.
    assert_ne!(alone(&mut singles[0], 7, 1), alone(&mut singles[1], 7, 1));
    // predict_masked writes the masked positions as predict does.
    let (history, actions, targets) = batch(5);
    let mut full = vec![0.0; 5 * W];
    let mut masked = vec![0.0; 5 * W];
    ensemble.set_context(&history, &actions).unwrap();
    ensemble.predict(&targets, &mut full).unwrap();
    ensemble.predict_masked(&targets, &mut masked).unwrap();
    for (i, &t) in targets.iter().enumerate() {
        if t == 64_000 {
            assert_eq!(full[i * 39..(i + 1) * 39], masked[i * 39..(i + 1) * 39]);
        }
    }
}

/// The synthetic model ignores the history; the shipped one reads it: two copies of it, each
/// row given its own history, predict every row as the model alone does, so each member got
/// its rows' history frames.
#[test]
fn each_member_gets_its_rows_history() {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/models/world_model_8tok.onnx");
    let load = || OnnxWorldModel::load(shipped.as_ref()).unwrap();
    let mut single = load();
    let mut ensemble = Ensemble::new(vec![load(), load()]).unwrap();
    let b = 5;
    // Every row's history differs; the actions and targets are the same in every row.
    let history: Vec<u16> = (0..b * 32).map(|i| (i * 7919 % 64_000) as u16).collect();
    let actions = vec![Action::new(0.2, 0.0, 0.1); b];
    let targets = vec![64_000u16; b * 8];
    let mut got = vec![f32::NAN; b * W];
    ensemble.set_context(&history, &actions).unwrap();
    ensemble.predict(&targets, &mut got).unwrap();
    let mut want = vec![f32::NAN; b * W];
    single.set_context(&history, &actions).unwrap();
    single.predict(&targets, &mut want).unwrap();
    for row in 0..b {
        let (g, w) = (&got[row * W..(row + 1) * W], &want[row * W..(row + 1) * W]);
        let worst = g
            .iter()
            .zip(w)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-4, "row {row}: {worst}");
    }
    // The histories matter: rows 0 and 1 differ.
    assert_ne!(want[..W], want[W..2 * W]);
}

#[test]
fn one_member_is_the_model() {
    let mut single = load("one.onnx", &proto(1.0));
    let mut ensemble = Ensemble::new(vec![load("one-e.onnx", &proto(1.0))]).unwrap();
    assert_eq!(predict(&mut ensemble, 6), predict(&mut single, 6));
}

#[test]
fn bad_batches_and_disagreeing_members_are_errors() {
    let a = || load("a.onnx", &proto(1.0));
    assert!(matches!(
        Ensemble::new(Vec::new()),
        Err(ModelError::Run { .. })
    ));

    let mut other_id = proto(1.0);
    set_meta(&mut other_id, "plan8.tokenizer_id", "00000000deadbeef");
    let err = Ensemble::new(vec![a(), load("b.onnx", &other_id)])
        .err()
        .expect("a member of another tokenizer must be refused");
    match &err {
        ModelError::Metadata { path, key, .. } => {
            assert_eq!(*key, "plan8.tokenizer_id");
            assert!(path.ends_with("b.onnx"), "{err}");
        }
        e => panic!("expected a metadata error, got {e}"),
    }

    // A member that jumps, or reads the goal in its history, where the first does not.
    for (key, value, file) in [
        ("plan8.jump_steps", "8", "j.onnx"),
        ("plan8.goal_in_history", "1", "g.onnx"),
    ] {
        let mut other = proto(1.0);
        set_meta(&mut other, key, value);
        let err = Ensemble::new(vec![a(), load(file, &other)]).err().unwrap();
        assert!(
            matches!(err, ModelError::Metadata { key: k, .. } if k == key),
            "{err}"
        );
    }

    let mut ensemble = Ensemble::new(vec![a(), a()]).unwrap();
    let (history, actions, targets) = batch(4);
    let mut logits = vec![0.0; 4 * W];
    // No context yet, an empty batch, a short history: errors, and no batch is left set.
    assert!(ensemble.predict(&targets, &mut logits).is_err());
    assert!(ensemble.set_context(&[], &[]).is_err());
    ensemble.set_context(&history, &actions).unwrap();
    assert!(ensemble.set_context(&history[..40], &actions).is_err());
    assert!(ensemble.predict(&targets, &mut logits).is_err());
    ensemble.set_context(&history, &actions).unwrap();
    ensemble.predict(&targets, &mut logits).unwrap();
    let mut short = vec![0.0; 3 * W];
    assert!(ensemble.predict(&targets, &mut short).is_err());
}
