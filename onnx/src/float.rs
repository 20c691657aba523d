//! The float arithmetic tract runs an f32 export in: f32 as exported, or f16 — half the bytes
//! of every weight and activation, and native speed on aarch64 CPUs with FEAT_FP16
//! (ARMv8.2-A and later, e.g. Cortex-A55/A76). The f16 graph is tract's own
//! `FloatPrecisionTranslator` applied to the typed model before it is optimised; the inputs
//! and outputs that become f16 are converted with the `half` crate at the boundary
//! (`world_model.rs`, `tokenizer.rs`), so callers see f32 either way.
//!
//! Two kinds of nodes stay f32 because f16 would change their result, not just round it:
//! - **index arithmetic**: the world model splits a token id (up to 64,000) into two table
//!   indices in f32 (Cast → Add → Div → Floor → Mul → Sub → Cast → Gather); f16 holds
//!   integers exactly only up to 2,048;
//! - **un-normalised attention**: the world model's attention is `exp(clip(s, -60, 60))`
//!   normalised after the value product; exp overflows f16 above 11.1, so every node from an
//!   `Exp` up to the division that normalises it stays f32 (in a graph whose `Exp` is never
//!   divided, everything after it stays f32: slower, never wrong).

use std::collections::{HashSet, VecDeque};

use tract_onnx::prelude::*;
use tract_onnx::tract_core::floats::FloatPrecisionTranslator;
use tract_onnx::tract_core::transform::ModelTransform;

/// The float type tract computes an f32 export's graph in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Arithmetic {
    /// As exported.
    #[default]
    F32,
    /// Half precision, except the nodes listed in this module's documentation. Runs on every
    /// CPU; it is fast only where [`Arithmetic::native_f16`] holds (elsewhere tract converts).
    F16,
    /// Decided at load time: [`Arithmetic::F16`] for an f32 export on a CPU where
    /// [`Arithmetic::native_f16`] holds, [`Arithmetic::F32`] otherwise.
    Auto,
}

impl Arithmetic {
    /// `"f32"`, `"f16"` or `"auto"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::F16 => "f16",
            Self::Auto => "auto",
        }
    }

    /// What this choice means for an export of `precision` (`plan8.precision`) on this CPU:
    /// never [`Arithmetic::Auto`]. Explicit f16 on an export that is not f32 is refused by the
    /// loaders, not here.
    pub fn resolve(self, precision: &str) -> Self {
        match self {
            Self::Auto if precision == "f32" && Self::native_f16() => Self::F16,
            Self::Auto => Self::F32,
            other => other,
        }
    }

    /// Whether this CPU computes in f16 natively: an aarch64 CPU with FEAT_FP16 (Linux
    /// reports it as `asimdhp`/`fphp`). Always false on other architectures.
    pub fn native_f16() -> bool {
        #[cfg(target_arch = "aarch64")]
        {
            std::arch::is_aarch64_feature_detected!("fp16")
        }
        #[cfg(not(target_arch = "aarch64"))]
        {
            false
        }
    }
}

/// The names of the nodes that must stay f32 (see the module documentation).
fn keep_f32(model: &TypedModel) -> TractResult<HashSet<String>> {
    let mut keep = HashSet::new();
    // Index arithmetic: everything fed, through non-Gather nodes, by an integer source wider
    // than 8 bits (token ids). 8-bit sources (camera bytes, 0..255) are exact in f16.
    let mut queue: VecDeque<usize> = VecDeque::new();
    for outlet in model.input_outlets()? {
        let dt = model.outlet_fact(*outlet)?.datum_type;
        if !dt.is_float() && dt.size_of() > 1 {
            queue.push_back(outlet.node);
        }
    }
    let mut seen = HashSet::new();
    while let Some(id) = queue.pop_front() {
        if !seen.insert(id) {
            continue;
        }
        let node = model.node(id);
        if node.op.name() == "Gather" {
            continue; // its output is a float embedding row: f16 from here on
        }
        keep.insert(node.name.clone());
        for output in &node.outputs {
            queue.extend(output.successors.iter().map(|s| s.node));
        }
    }
    // Un-normalised attention: from each Exp forward up to (and including) a Div.
    let mut seen = HashSet::new();
    let mut queue: VecDeque<usize> = model
        .nodes()
        .iter()
        .filter(|n| n.op.name() == "Exp")
        .map(|n| n.id)
        .collect();
    while let Some(id) = queue.pop_front() {
        if !seen.insert(id) {
            continue;
        }
        let node = model.node(id);
        keep.insert(node.name.clone());
        if node.op.name() == "Div" {
            continue;
        }
        for output in &node.outputs {
            queue.extend(output.successors.iter().map(|s| s.node));
        }
    }
    Ok(keep)
}

/// `model` with its float nodes in f16, except those [`keep_f32`] names. Its f32 inputs and
/// outputs become f16.
pub(crate) fn to_f16(mut model: TypedModel) -> TractResult<TypedModel> {
    let keep = keep_f32(&model)?;
    let translator = FloatPrecisionTranslator::with_filter(
        f32::datum_type(),
        f16::datum_type(),
        move |node: &TypedNode| !keep.contains(&node.name),
    );
    translator.transform(&mut model)?;
    Ok(model)
}

impl std::str::FromStr for Arithmetic {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(Self::F32),
            "f16" => Ok(Self::F16),
            "auto" => Ok(Self::Auto),
            _ => Err(format!("arithmetic `{s}`: expected f32, f16 or auto")),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use std::path::Path;

    fn typed(file: &str) -> TypedModel {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(file);
        let proto = crate::contract::read_proto(&path).unwrap();
        tract_onnx::onnx()
            .model_for_proto_model(&proto)
            .unwrap()
            .into_typed()
            .unwrap()
    }

    #[test]
    fn world_model_keeps_index_arithmetic_and_attention_exp_in_f32() {
        let keep = keep_f32(&typed("world_model_8tok.onnx")).unwrap();
        for name in [
            "/Div",
            "/Floor",
            "/embed/Div",
            "/embed/Floor",
            "/embed/Sub",
            "/blocks.0/self_attn/Exp",
            "/blocks.1/cross/ReduceSum",
            "/blocks.1/cross/Div",
        ] {
            assert!(keep.contains(name), "{name} would be translated to f16");
        }
        for name in [
            "/head/MatMul",
            "/blocks.0/self_attn/qkv/MatMul",
            "/ln_out/LayerNormalization",
        ] {
            assert!(
                !keep.iter().any(|k| k.starts_with(name)),
                "{name} is kept in f32"
            );
        }
    }

    fn npy<T: npyz::Deserialize>(name: &str) -> Vec<T> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name);
        let bytes = std::fs::read(path).unwrap();
        npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap()
    }

    /// Non-finite logits of the 4 fixture rows when the whole world model is f16 (`islands`
    /// false) or when [`to_f16`] keeps its f32 islands.
    fn non_finite_logits(islands: bool) -> usize {
        let mut m = typed("world_model_8tok.onnx");
        if islands {
            m = to_f16(m).unwrap();
        } else {
            FloatPrecisionTranslator::new(f32::datum_type(), f16::datum_type())
                .transform(&mut m)
                .unwrap();
        }
        for (i, shape) in [vec![4, 4, 8], vec![4, 3], vec![4, 8]]
            .into_iter()
            .enumerate()
        {
            let dt = m.input_fact(i).unwrap().datum_type;
            m.set_input_fact(i, TypedFact::dt_shape(dt, &shape))
                .unwrap();
        }
        let plan = m.into_optimized().unwrap().into_runnable().unwrap();
        let h = Tensor::from_shape(&[4, 4, 8], &npy::<i64>("wm_history.npy")[..128]).unwrap();
        let a: Vec<f16> = npy::<f32>("wm_action.npy")[..12]
            .iter()
            .map(|&x| f16::from_f32(x))
            .collect();
        let a = Tensor::from_shape(&[4, 3], &a).unwrap();
        let t = Tensor::from_shape(&[4, 8], &npy::<i64>("wm_targets.npy")[..32]).unwrap();
        let out = plan.run(tvec![h.into(), a.into(), t.into()]).unwrap();
        let view = out[0].to_plain_array_view::<f16>().unwrap();
        view.iter().filter(|v| !v.to_f32().is_finite()).count()
    }

    #[test]
    fn without_the_f32_islands_the_world_model_overflows() {
        let all = non_finite_logits(false);
        eprintln!("everything in f16: {all} of 1248 logits not finite");
        assert!(
            all > 0,
            "all-f16 stayed finite: the islands would be unneeded"
        );
        assert_eq!(non_finite_logits(true), 0);
    }

    #[test]
    fn encoder_translates_everything_float() {
        let keep = keep_f32(&typed("encoder_8tok.onnx")).unwrap();
        // The u8 image is exact in f16, and the encoder has no Exp chain.
        assert!(keep.is_empty(), "{keep:?}");
    }

    #[test]
    fn auto_is_f32_for_int8_exports_and_f16_only_with_native_f16() {
        assert_eq!(Arithmetic::Auto.resolve("int8"), Arithmetic::F32);
        let f32_export = Arithmetic::Auto.resolve("f32");
        let native = if Arithmetic::native_f16() {
            Arithmetic::F16
        } else {
            Arithmetic::F32
        };
        assert_eq!(f32_export, native);
        assert_eq!(Arithmetic::F16.resolve("int8"), Arithmetic::F16);
        assert_eq!("auto".parse(), Ok(Arithmetic::Auto));
        assert!(
            "bf16"
                .parse::<Arithmetic>()
                .unwrap_err()
                .contains("f32, f16 or auto")
        );
    }
}
