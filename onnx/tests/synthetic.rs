//! Small ONNX graphs that follow the model contract (`plan8_onnx::synthetic`), and broken variants:
//! they prove that loading checks every rule with an error that names the file, and that the
//! tract-backed encoder and world model plug into the core planner.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::profile::{HostScratch, NwmPlanner};

use plan8_core::{CemConfig, HistoryWindow, TokenFrame, WorldModel};
use plan8_onnx::synthetic::{
    TempFile, encoder_proto, set_meta, to_bytes, vi, world_model_proto, write_temp,
};
use plan8_onnx::{Encoder, ModelError, OnnxWorldModel, load_pair};
use tract_onnx::pb::{ModelProto, tensor_proto::DataType};

fn write(name: &str, bytes: &[u8]) -> TempFile {
    write_temp("onnx-tests", name, bytes).unwrap()
}

#[test]
fn contract_conforming_models_load_encode_and_plan() {
    let enc = write("enc.onnx", &to_bytes(&encoder_proto()));
    let wm = write("wm.onnx", &to_bytes(&world_model_proto()));
    let (mut encoder, mut world_model) = load_pair(&enc, &wm).unwrap();
    assert_eq!(encoder.info().tokenizer_id, 0x00c0_ffee_1234_5678);

    // Two different images give tokens in range, and different ones.
    let bright = vec![220u8; 2 * 64 * 64 * 3];
    let mut tokens = vec![0u16; 16];
    encoder.encode(&bright, 2, &mut tokens).unwrap();
    assert!(tokens.iter().all(|&t| t < 64_000));
    let mut dark_tokens = vec![0u16; 8];
    encoder
        .encode(&vec![10u8; 64 * 64 * 3], 1, &mut dark_tokens)
        .unwrap();
    assert_ne!(&tokens[..8], &dark_tokens[..]);

    // The world model drives a whole NWM plan through the core planner.
    let mut history = HistoryWindow::<8, 4>::new();
    for _ in 0..4 {
        history.push(tokens[..8].try_into().unwrap());
    }
    let goal = TokenFrame::new(dark_tokens.try_into().unwrap());
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), world_model.info().fsq).unwrap();
    let mut scratch = HostScratch::<8>::boxed();
    let plan = planner
        .plan(&mut world_model, &history, &goal, &mut scratch, 1)
        .unwrap();
    assert_eq!(plan.model_calls, 32);
    assert!(plan.cost.is_finite());
}

#[test]
fn wrong_sized_inputs_are_errors_not_panics() {
    let enc = write("enc2.onnx", &to_bytes(&encoder_proto()));
    let mut encoder = Encoder::load(&enc).unwrap();
    let e = encoder
        .encode(&[0u8; 100], 1, &mut [0u16; 8])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("expected 1 images of 64x64x3 bytes (12288 bytes), got 100 bytes"),
        "{e}"
    );
    let wm = write("wm2.onnx", &to_bytes(&world_model_proto()));
    let mut m = OnnxWorldModel::load(&wm).unwrap();
    assert!(
        m.predict(&[0; 8], &mut [0.0; 39])
            .unwrap_err()
            .to_string()
            .contains("before set_context")
    );
    let e = m
        .set_context(&[0; 31], &[plan8_core::Action::STOP])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("history has 31 tokens, 1 rollouts need 32"),
        "{e}"
    );
}

fn load_err(name: &str, m: &ModelProto) -> String {
    let p = write(name, &to_bytes(m));
    let e = OnnxWorldModel::load(&p).err().expect("must be refused");
    let s = e.to_string();
    assert!(s.contains(name), "error must name the file: {s}");
    s
}

#[test]
fn broken_models_are_refused_with_errors_that_name_file_key_or_tensor() {
    // Truncated file.
    let bytes = to_bytes(&world_model_proto());
    let p = write("truncated.onnx", &bytes[..bytes.len() / 2]);
    let e = OnnxWorldModel::load(&p).err().unwrap();
    assert!(matches!(e, ModelError::NotOnnx { .. }), "{e}");
    assert!(e.to_string().contains("truncated.onnx"));
    // Missing file.
    let e = OnnxWorldModel::load("/nonexistent/plan8/wm.onnx".as_ref())
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("/nonexistent/plan8/wm.onnx: cannot read"),
        "{e}"
    );

    // Wrong metadata.
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.kind", "encoder");
    assert!(
        load_err("kind.onnx", &m)
            .contains("metadata `plan8.kind`: expected `world_model`, found `encoder`")
    );
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.tokenizer_id", "");
    assert!(
        load_err("noid.onnx", &m)
            .contains("metadata `plan8.tokenizer_id`: expected 16 hex digits, found missing")
    );
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.levels", "8,8,2");
    assert!(load_err("levels.onnx", &m).contains("plan8.levels"));
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.contract", "7");
    assert!(load_err("contract.onnx", &m).contains("plan8.contract"));

    // Wrong shapes and types.
    let mut m = world_model_proto();
    m.graph.as_mut().unwrap().input[0] = vi("history", DataType::Int64, &["B", "3", "8"]);
    let e = load_err("shape.onnx", &m);
    assert!(e.contains("tensor `history`: expected input of type int64 and shape [B, 4, 8], found type int64 and shape [B, 3, 8]"), "{e}");
    let mut m = world_model_proto();
    m.graph.as_mut().unwrap().input[1] = vi("action", DataType::Double, &["B", "3"]);
    assert!(load_err("dtype.onnx", &m).contains("tensor `action`"));
    let mut m = world_model_proto();
    m.graph.as_mut().unwrap().output[0].name = "scores".into();
    assert!(load_err("output.onnx", &m).contains("tensor `logits`: expected output"));
}

#[test]
fn a_goal_conditioned_world_model_says_so_in_its_metadata() {
    use plan8_core::WorldModel;
    let plain =
        OnnxWorldModel::load(&write("wm-plain.onnx", &to_bytes(&world_model_proto()))).unwrap();
    assert!(!plain.info().goal_in_history && !plain.goal_in_history());
    let mut m = world_model_proto();
    for (value, expect) in [("1", true), ("0", false)] {
        set_meta(&mut m, "plan8.goal_in_history", value);
        let wm =
            OnnxWorldModel::load(&write(&format!("wm-goal-{value}.onnx"), &to_bytes(&m))).unwrap();
        assert_eq!(
            (wm.info().goal_in_history, wm.goal_in_history()),
            (expect, expect)
        );
    }
    for bad in ["yes", "2", "10"] {
        set_meta(&mut m, "plan8.goal_in_history", bad);
        let e = load_err(&format!("wm-goal-bad{}.onnx", bad.len()), &m);
        assert!(
            e.contains("plan8.goal_in_history") && e.contains(".onnx"),
            "{e}"
        );
    }
}

#[test]
fn the_rollout_follows_the_jumps_a_world_model_was_trained_for() {
    use plan8_core::Rollout;
    let one_step = write("wm-one-step.onnx", &to_bytes(&world_model_proto()));
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.jump_steps", "8");
    let jump = write("wm-jump8.onnx", &to_bytes(&m));
    let (one, eight) = (
        OnnxWorldModel::load(&one_step).unwrap().info().clone(),
        OnnxWorldModel::load(&jump).unwrap().info().clone(),
    );
    assert_eq!((one.jump_steps, eight.jump_steps), (None, Some(8)));
    // Auto: jump where the model can, steps otherwise; a jump model also steps.
    assert_eq!(one.rollout_for(None, 8).unwrap(), Rollout::Steps);
    assert_eq!(eight.rollout_for(None, 8).unwrap(), Rollout::Jump);
    assert_eq!(eight.rollout_for(None, 9).unwrap(), Rollout::Steps);
    assert_eq!(
        eight.rollout_for(Some(Rollout::Steps), 8).unwrap(),
        Rollout::Steps
    );
    // Asked to jump further than it learnt: an error naming the file and the key.
    for (info, horizon) in [(&one, 8), (&eight, 16)] {
        let e = info
            .rollout_for(Some(Rollout::Jump), horizon)
            .unwrap_err()
            .to_string();
        assert!(e.contains("plan8.jump_steps") && e.contains(".onnx"), "{e}");
    }
    // A malformed value is refused at load.
    for bad in ["0", "eight"] {
        set_meta(&mut m, "plan8.jump_steps", bad);
        assert!(load_err(&format!("wm-jump-{bad}.onnx"), &m).contains("plan8.jump_steps"));
    }
}

#[test]
fn mismatched_tokenizer_ids_are_refused() {
    let enc = write("enc3.onnx", &to_bytes(&encoder_proto()));
    let mut m = world_model_proto();
    set_meta(&mut m, "plan8.tokenizer_id", "ffffffffffffffff");
    let wm = write("wm3.onnx", &to_bytes(&m));
    let e = load_pair(&enc, &wm).err().unwrap();
    assert!(matches!(e, ModelError::TokenizerMismatch { .. }));
    let s = e.to_string();
    assert!(
        s.contains("00c0ffee12345678") && s.contains("ffffffffffffffff"),
        "{s}"
    );
}
