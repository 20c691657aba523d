//! The native world-model runtime against tract: the same logits (within 1e-4) on the shipped
//! 8- and 16-token models for batch sizes that split over lanes evenly and unevenly, across
//! repeated and changed contexts; which runtime `auto` picks; and clear errors for files and
//! inputs it does not take.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use plan8_core::{Action, Rng, WorldModel};
use plan8_onnx::synthetic::{self, to_bytes, write_temp};
use plan8_onnx::{
    Arithmetic, LoadOptions, ModelError, NativeWorldModel, OnnxWorldModel, ParityReference,
    REFERENCE_LOGITS_KEY, Runtime,
};

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

fn load(path: &Path, runtime: Runtime, lanes: usize) -> OnnxWorldModel {
    let options = LoadOptions {
        lanes,
        batch: Some(240),
        runtime,
        ..Default::default()
    };
    OnnxWorldModel::load_with(path, options).unwrap()
}

/// Random history, actions and (partly masked) targets for `b` rows.
fn inputs(wm: &OnnxWorldModel, b: usize, seed: u64) -> (Vec<u16>, Vec<Action>, Vec<u16>) {
    let (n, tau) = (wm.tokens(), wm.history_len());
    let mask = wm.info().fsq.codebook_size();
    let mut rng = Rng::new(seed);
    let history = (0..b * tau * n)
        .map(|_| rng.below(u32::from(mask) + 1) as u16)
        .collect();
    let actions = (0..b)
        .map(|_| {
            Action::new(
                rng.uniform() * 2.0 - 1.0,
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
            )
        })
        .collect();
    let targets = (0..b * n)
        .map(|i| {
            if i % 3 == 0 {
                mask
            } else {
                rng.below(u32::from(mask)) as u16
            }
        })
        .collect();
    (history, actions, targets)
}

fn logits(wm: &mut OnnxWorldModel, h: &[u16], a: &[Action], t: &[u16]) -> Vec<f32> {
    let width = wm.head().width(&wm.info().fsq);
    let mut out = vec![f32::NAN; t.len() * width];
    wm.set_context(h, a).unwrap();
    wm.predict(t, &mut out).unwrap();
    out
}

/// Whether `a` and `b` hold the same floats bit for bit.
fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn worst(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn native_logits_match_tract_on_the_shipped_models() {
    for name in ["world_model_8tok.onnx", "world_model_16tok.onnx"] {
        let path = shipped(name);
        let mut tract = load(&path, Runtime::Tract, 1);
        for lanes in [1, 2] {
            let mut native = load(&path, Runtime::Native, lanes);
            assert_eq!(native.runtime(), Runtime::Native);
            assert_eq!(native.lanes(), lanes);
            for (b, seed) in [(240, 1), (1, 2), (7, 3), (241, 4)] {
                let (h, a, t) = inputs(&tract, b, seed);
                let want = logits(&mut tract, &h, &a, &t);
                let got = logits(&mut native, &h, &a, &t);
                assert!(
                    got.iter().all(|v| v.is_finite()),
                    "{name}, batch {b}: NaN left"
                );
                let err = worst(&want, &got);
                assert!(
                    err <= 1e-4,
                    "{name}, {lanes} lane(s), batch {b}: logits differ by {err}"
                );
                // The same actions with another history (the action part is kept), then other
                // actions with the same history (it is recomputed); then a few history ids
                // changed, as MaskGIT's redrawn mask does (only their keys are recomputed), and
                // back.
                let (h2, a2, _) = inputs(&tract, b, seed + 100);
                let mask = tract.info().fsq.codebook_size();
                let h3: Vec<u16> = h2
                    .iter()
                    .enumerate()
                    .map(|(i, &id)| match i % 7 {
                        0 => mask,
                        3 => (id + 1) % mask,
                        _ => id,
                    })
                    .collect();
                for (h, a) in [(&h2, &a), (&h2, &a2), (&h3, &a2), (&h2, &a2)] {
                    let want = logits(&mut tract, h, a, &t);
                    let got = logits(&mut native, h, a, &t);
                    let err = worst(&want, &got);
                    assert!(
                        err <= 1e-4,
                        "{name}, batch {b}, new context: logits differ by {err}"
                    );
                }
            }
        }
    }
}

#[test]
fn kept_history_keys_give_the_logits_of_a_fresh_context_bit_for_bit() {
    let path = shipped("world_model_8tok.onnx");
    let mut warm = load(&path, Runtime::Native, 2);
    let mask = warm.info().fsq.codebook_size();
    let (h, a, t) = inputs(&warm, 240, 7);
    let _ = logits(&mut warm, &h, &a, &t);
    // One history id in five changed (masked, or moved to another id), then some changed back.
    let changed: Vec<u16> = h
        .iter()
        .enumerate()
        .map(|(i, &id)| {
            if i % 5 == 0 {
                (id + 13) % (mask + 1)
            } else {
                id
            }
        })
        .collect();
    let back: Vec<u16> = changed
        .iter()
        .zip(&h)
        .enumerate()
        .map(|(i, (&c, &o))| if i % 10 == 0 { o } else { c })
        .collect();
    for hist in [&changed, &back] {
        let kept = logits(&mut warm, hist, &a, &t);
        let mut fresh = load(&path, Runtime::Native, 2);
        let new = logits(&mut fresh, hist, &a, &t);
        assert!(
            same_bits(&kept, &new),
            "logits after a partly changed history differ from a fresh model's"
        );
    }
}

#[test]
fn auto_picks_native_for_f32_and_tract_for_int8_and_f16() {
    let f32_model = load(&shipped("world_model_8tok.onnx"), Runtime::Auto, 1);
    assert_eq!(f32_model.runtime(), Runtime::Native);
    assert_eq!(f32_model.fallback(), None);
    let int8 = load(&shipped("world_model_8tok_int8.onnx"), Runtime::Auto, 1);
    assert_eq!(int8.runtime(), Runtime::Tract);
    assert!(
        int8.fallback().unwrap().contains("int8"),
        "{:?}",
        int8.fallback()
    );
    let f16 = OnnxWorldModel::load_with(
        &shipped("world_model_8tok.onnx"),
        LoadOptions {
            lanes: 1,
            arithmetic: Arithmetic::F16,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(f16.runtime(), Runtime::Tract);
    // Asked for by name, the native pass refuses f16 arithmetic rather than ignore it.
    let err = OnnxWorldModel::load_with(
        &shipped("world_model_8tok.onnx"),
        LoadOptions {
            lanes: 1,
            arithmetic: Arithmetic::F16,
            runtime: Runtime::Native,
            ..Default::default()
        },
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("f16"), "{err}");
}

#[test]
fn native_refuses_int8_and_graphs_it_does_not_read_with_a_clear_error() {
    let err = NativeWorldModel::load_with(
        &shipped("world_model_8tok_int8.onnx"),
        LoadOptions::default(),
    )
    .err()
    .unwrap();
    assert!(matches!(err, ModelError::Native { .. }), "{err}");
    assert!(err.to_string().contains("f32 exports only"), "{err}");

    // The synthetic world model meets the contract but is not plan8's export form.
    let file = write_temp(
        "native",
        "synthetic_wm.onnx",
        &to_bytes(&synthetic::world_model_proto()),
    )
    .unwrap();
    let options = LoadOptions {
        lanes: 1,
        runtime: Runtime::Native,
        ..Default::default()
    };
    let err = OnnxWorldModel::load_with(&file, options).err().unwrap();
    assert!(matches!(err, ModelError::Native { .. }), "{err}");
    let auto = OnnxWorldModel::load_with(
        &file,
        LoadOptions {
            runtime: Runtime::Auto,
            ..options
        },
    )
    .unwrap();
    assert_eq!(auto.runtime(), Runtime::Tract);
    assert!(
        auto.fallback().unwrap().contains("native"),
        "{:?}",
        auto.fallback()
    );
}

#[test]
fn masked_only_logits_are_the_full_pass_logits_bit_for_bit() {
    for (name, lanes) in [("world_model_8tok.onnx", 2), ("world_model_16tok.onnx", 1)] {
        let mut wm = load(&shipped(name), Runtime::Native, lanes);
        let (n, width) = (wm.tokens(), wm.head().width(&wm.info().fsq));
        let mask = wm.info().fsq.codebook_size();
        let b = 13;
        let (h, a, mut t) = inputs(&wm, b, 11);
        let full_of = |wm: &mut OnnxWorldModel, t: &[u16]| {
            let mut out = vec![0.0; t.len() * width];
            wm.predict(t, &mut out).unwrap();
            out
        };
        wm.set_context(&h, &a).unwrap();
        // Every row with k masked positions, at different places in each row (k = n: all).
        let mut rng = Rng::new(5);
        for k in [1, 3, n - 1, n] {
            for row in t.chunks_exact_mut(n) {
                for v in row.iter_mut() {
                    *v = rng.below(u32::from(mask)) as u16;
                }
                let mut placed = 0;
                while placed < k {
                    let p = rng.below(n as u32) as usize;
                    if row[p] != mask {
                        row[p] = mask;
                        placed += 1;
                    }
                }
            }
            let full = full_of(&mut wm, &t);
            let mut masked = vec![0.0; t.len() * width];
            wm.predict_masked(&t, &mut masked).unwrap();
            for (i, &id) in t.iter().enumerate() {
                let (f, m) = (
                    &full[i * width..(i + 1) * width],
                    &masked[i * width..(i + 1) * width],
                );
                if id == mask {
                    assert!(same_bits(f, m), "{name}, k = {k}: position {i} differs");
                } else {
                    assert!(
                        m.iter().all(|v| v.is_nan()),
                        "{name}, k = {k}: position {i}"
                    );
                }
            }
        }
        // Rows with different numbers of masked positions: every position, as `predict`.
        t[0] = mask;
        t[1] = 7;
        t[n] = 9;
        let full = full_of(&mut wm, &t);
        let mut masked = vec![0.0; t.len() * width];
        wm.predict_masked(&t, &mut masked).unwrap();
        assert!(same_bits(&full, &masked), "{name}: uneven rows");
    }
}

#[test]
fn native_checks_against_the_recorded_reference_and_refuses_a_wrong_one() {
    let options = LoadOptions {
        lanes: 2,
        runtime: Runtime::Native,
        ..Default::default()
    };
    // The shipped f32 world models record onnxruntime's logits on the probe batch: no tract at
    // load.
    for name in ["world_model_8tok.onnx", "world_model_16tok.onnx"] {
        let m = NativeWorldModel::load_with(&shipped(name), options).unwrap();
        assert_eq!(m.parity_reference(), ParityReference::Recorded, "{name}");
    }
    let proto = synthetic::read_model(&shipped("world_model_8tok.onnx")).unwrap();
    let value = proto
        .metadata_props
        .iter()
        .find(|p| p.key == REFERENCE_LOGITS_KEY)
        .map(|p| p.value.clone())
        .unwrap();
    let load_with_value = |v: &str, file: &str| {
        let mut p = proto.clone();
        synthetic::set_meta(&mut p, REFERENCE_LOGITS_KEY, v);
        let path = write_temp("native-reference", file, &to_bytes(&p)).unwrap();
        NativeWorldModel::load_with(&path, options)
    };
    // Without the key, tract is the reference.
    let m = load_with_value("", "none.onnx").unwrap();
    assert_eq!(m.parity_reference(), ParityReference::Tract);
    // One recorded logit 0.05 off (the tolerance: 1e-4 of the largest, ~21) is refused.
    let (prefix, hex) = value.split_at(value.find(':').unwrap() + 1);
    let first = f32::from_bits(u32::from_str_radix(&hex[..8], 16).unwrap());
    let moved = format!("{prefix}{:08x}{}", (first + 0.05).to_bits(), &hex[8..]);
    let err = load_with_value(&moved, "moved.onnx").err().unwrap();
    assert!(matches!(err, ModelError::Native { .. }), "{err}");
    assert!(err.to_string().contains("recorded"), "{err}");
    // Malformed values are errors that say what is wrong.
    let short = &value[..value.len() - 8];
    let not_hex = format!("{prefix}zzzzzzzz{}", &hex[8..]);
    let other_probe = value.replacen("probe1", "probe9", 1);
    for (v, says) in [
        (short, "hexadecimal digits"),
        (not_hex.as_str(), "logit 0"),
        (other_probe.as_str(), "probe batch"),
    ] {
        let err = load_with_value(v, "bad.onnx").err().unwrap();
        assert!(err.to_string().contains(says), "{says}: {err}");
    }
}

#[test]
fn native_reports_bad_inputs_as_errors() {
    let mut wm = load(&shipped("world_model_8tok.onnx"), Runtime::Native, 2);
    let mut out = vec![0.0; 2 * 8 * 39];
    // predict before any context
    assert!(wm.predict(&[0; 16], &mut out).is_err());
    // an id above the mask id, in the history and in the targets
    wm.set_context(&[5; 64], &[Action::STOP; 2]).unwrap();
    let mut h = vec![5u16; 2 * 32];
    h[7] = 64_001;
    let err = wm.set_context(&h, &[Action::STOP; 2]).err().unwrap();
    assert!(err.to_string().contains("64001"), "{err}");
    // A failed context leaves none: predicting now is an error, not the previous context.
    assert!(wm.predict(&[0; 16], &mut out).is_err());
    wm.set_context(&[5; 64], &[Action::STOP; 2]).unwrap();
    let mut t = vec![64_000u16; 16];
    t[3] = 64_001;
    let err = wm.predict(&t, &mut out).err().unwrap();
    assert!(err.to_string().contains("64001"), "{err}");
    // wrong sizes
    assert!(wm.set_context(&[5; 63], &[Action::STOP; 2]).is_err());
    assert!(wm.predict(&[0; 15], &mut out).is_err());
    assert!(wm.predict(&[0; 16], &mut out[1..]).is_err());
}

#[test]
fn runtime_names_parse() {
    for r in Runtime::ALL {
        assert_eq!(r.name().parse::<Runtime>(), Ok(r));
    }
    assert!(
        "onnxruntime"
            .parse::<Runtime>()
            .unwrap_err()
            .contains("auto, tract or native")
    );
}
