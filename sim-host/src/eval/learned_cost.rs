//! A learned cost on token frames, for `plan8-sim eval --cost learned` (oracle dynamics).
//!
//! The latent L1 on FSQ codes ranks frames by position worse than raw pixels do; this cost keeps
//! the tokens and learns the distance instead: an embedding `φ` of a whole frame's normalised
//! codes (`N × 6` numbers, token-major, as [`Fsq::code`] writes them), an MLP of one hidden
//! ReLU layer, trained (`python -m plan8_models.learned_cost`) so that `‖φ(a) − φ(b)‖₁`
//! follows the pose distance of two frames of one world. The goal's embedding is computed once;
//! a candidate's cost is the L1 of its embedding to the goal's.
//!
//! The file is JSON (`format` `plan8-learned-cost-v1`): the tokenizer id of the encoder it was
//! trained on, the token count and FSQ levels, the two layers (`weight` row-major, outputs ×
//! inputs) and a probe of frames with the embeddings PyTorch computed, which [`LearnedCost::load`]
//! recomputes and compares, so a file that does not fit this code or this encoder is refused
//! at load with what does not fit.

use std::path::Path;

use plan8_core::Fsq;
use serde::Deserialize;

use crate::error::{Result, SimError};

/// The `format` a cost file must name.
pub const FORMAT: &str = "plan8-learned-cost-v1";

/// Largest difference allowed between the probe's recorded embeddings and this code's, relative
/// to the largest recorded value (other summation orders than PyTorch's).
const PROBE_TOLERANCE: f32 = 1e-4;

#[derive(Deserialize)]
struct LayerFile {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

#[derive(Deserialize)]
struct ProbeFile {
    ids: Vec<Vec<u16>>,
    embeddings: Vec<Vec<f32>>,
}

#[derive(Deserialize)]
struct CostFile {
    format: String,
    tokenizer_id: String,
    tokens: usize,
    levels: Vec<u8>,
    activation: String,
    layers: Vec<LayerFile>,
    probe: ProbeFile,
}

/// One dense layer, `y = W x + b`, `W` row-major `[outputs, inputs]`.
struct Layer {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Layer {
    fn apply(&self, x: &[f32], y: &mut [f32], relu: bool) {
        for ((o, row), &b) in y
            .iter_mut()
            .zip(self.weight.chunks_exact(self.inputs))
            .zip(&self.bias)
        {
            let s: f32 = row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>() + b;
            *o = if relu { s.max(0.0) } else { s };
        }
    }
}

/// The learned frame embedding and its L1 distance (see the module docs).
pub struct LearnedCost {
    fsq: Fsq,
    tokens: usize,
    hidden: Layer,
    out: Layer,
    /// Scratch: one frame's codes and hidden activations.
    codes: Vec<f32>,
    act: Vec<f32>,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> SimError {
    SimError::Model(format!("learned cost {}: {what}", path.display()))
}

impl LearnedCost {
    /// Reads `path` and checks it against the encoder it will score: `tokenizer_id`, `tokens`
    /// per frame, the FSQ code `fsq`; then recomputes the file's probe.
    pub fn load(path: &Path, tokenizer_id: u64, tokens: usize, fsq: Fsq) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            bad(
                path,
                format!(
                    "cannot read it ({e}); `python -m plan8_models.learned_cost --out FILE` \
                     writes one"
                ),
            )
        })?;
        let f: CostFile = serde_json::from_str(&text).map_err(|e| bad(path, e))?;
        Self::from_file(f, tokenizer_id, tokens, fsq).map_err(|e| bad(path, e))
    }

    fn from_file(
        f: CostFile,
        tokenizer_id: u64,
        tokens: usize,
        fsq: Fsq,
    ) -> std::result::Result<Self, String> {
        if f.format != FORMAT {
            return Err(format!("format `{}`, expected `{FORMAT}`", f.format));
        }
        let id = u64::from_str_radix(f.tokenizer_id.trim(), 16)
            .map_err(|_| format!("tokenizer_id `{}` is not 16 hex digits", f.tokenizer_id))?;
        if id != tokenizer_id {
            return Err(format!(
                "trained on the tokens of tokenizer {id:016x}, the encoder is {tokenizer_id:016x}"
            ));
        }
        if f.tokens != tokens {
            return Err(format!(
                "made for {} tokens per frame, the encoder makes {tokens}",
                f.tokens
            ));
        }
        if f.levels.as_slice() != fsq.levels() {
            return Err(format!(
                "FSQ levels {:?}, the encoder's are {:?}",
                f.levels,
                fsq.levels()
            ));
        }
        if f.activation != "relu" {
            return Err(format!("activation `{}`, expected relu", f.activation));
        }
        let [hidden, out]: [LayerFile; 2] = f
            .layers
            .try_into()
            .map_err(|l: Vec<LayerFile>| format!("{} layers, expected 2", l.len()))?;
        let inputs = tokens * fsq.dims();
        let layer = |l: LayerFile, k: usize, inputs: usize| {
            if l.inputs != inputs || l.inputs == 0 || l.outputs == 0 {
                return Err(format!(
                    "layer {k} takes {} inputs and makes {}, expected {inputs} inputs and at \
                     least one output",
                    l.inputs, l.outputs
                ));
            }
            if l.weight.len() != l.inputs * l.outputs || l.bias.len() != l.outputs {
                return Err(format!(
                    "layer {k} holds {} weights and {} biases, its shape needs {} and {}",
                    l.weight.len(),
                    l.bias.len(),
                    l.inputs * l.outputs,
                    l.outputs
                ));
            }
            if l.weight.iter().chain(&l.bias).any(|v| !v.is_finite()) {
                return Err(format!("layer {k} holds a value that is not finite"));
            }
            Ok(Layer {
                inputs: l.inputs,
                outputs: l.outputs,
                weight: l.weight,
                bias: l.bias,
            })
        };
        let hidden = layer(hidden, 0, inputs)?;
        let out = layer(out, 1, hidden.outputs)?;
        let mut cost = Self {
            fsq,
            tokens,
            codes: vec![0.0; inputs],
            act: vec![0.0; hidden.outputs],
            hidden,
            out,
        };
        cost.check_probe(&f.probe)?;
        Ok(cost)
    }

    fn check_probe(&mut self, p: &ProbeFile) -> std::result::Result<(), String> {
        if p.ids.is_empty() || p.ids.len() != p.embeddings.len() {
            return Err(format!(
                "the probe holds {} frames and {} embeddings; at least one of each, as many",
                p.ids.len(),
                p.embeddings.len()
            ));
        }
        let mut got = vec![0.0; self.dim()];
        for (ids, want) in p.ids.iter().zip(&p.embeddings) {
            self.embed(ids, &mut got)
                .map_err(|e| format!("probe: {e}"))?;
            if want.len() != got.len() {
                return Err(format!(
                    "a probe embedding holds {} values, the layers make {}",
                    want.len(),
                    got.len()
                ));
            }
            let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            let worst = got
                .iter()
                .zip(want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            if worst.is_nan() || worst > PROBE_TOLERANCE * scale {
                return Err(format!(
                    "the probe's embedding differs by {worst:e} from the recorded one (at most \
                     {:e} allowed): the file does not fit this reader",
                    PROBE_TOLERANCE * scale
                ));
            }
        }
        Ok(())
    }

    /// Size of an embedding.
    pub fn dim(&self) -> usize {
        self.out.outputs
    }

    /// The embedding of one frame's tokens into `out` (`dim()` long). Refuses a frame of
    /// another length, an out-of-range token or an `out` of another length.
    pub fn embed(&mut self, frame: &[u16], out: &mut [f32]) -> std::result::Result<(), String> {
        if frame.len() != self.tokens || out.len() != self.dim() {
            return Err(format!(
                "a frame of {} tokens into {} values; this cost takes {} tokens and makes {}",
                frame.len(),
                out.len(),
                self.tokens,
                self.dim()
            ));
        }
        let d = self.fsq.dims();
        for (&t, c) in frame.iter().zip(self.codes.chunks_exact_mut(d)) {
            self.fsq.code(t, c).map_err(|e| e.to_string())?;
        }
        self.hidden.apply(&self.codes, &mut self.act, true);
        self.out.apply(&self.act, out, false);
        Ok(())
    }

    /// The cost between two embeddings: their L1 distance.
    pub fn distance(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2-token file with 2 hidden units and a 1-number embedding, and a probe it fits.
    fn file() -> serde_json::Value {
        // Inputs: 2 tokens x 6 code numbers. Hidden 0 sums token 0's codes, hidden 1 is
        // minus token 1's first code; the output is h0 - 2 h1 + 0.5.
        let mut w0 = vec![0.0f32; 24];
        for v in &mut w0[..6] {
            *v = 1.0;
        }
        w0[12 + 6] = -1.0;
        serde_json::json!({
            "format": FORMAT,
            "tokenizer_id": "00000000000000ab",
            "tokens": 2,
            "levels": [8, 8, 8, 5, 5, 5],
            "activation": "relu",
            "layers": [
                {"inputs": 12, "outputs": 2, "weight": w0, "bias": [0.0, 0.0]},
                {"inputs": 2, "outputs": 1, "weight": [1.0, -2.0], "bias": [0.5]}
            ],
            "probe": {"ids": [[0, 0]], "embeddings": [[probe_value()]]}
        })
    }

    /// Token 0 has every digit 0: codes -1 (8 levels: (0 - 4) / 4) and -1 (5 levels: (0 - 2)
    /// / 2); h0 = relu(-6) = 0, h1 = relu(1) = 1, so the embedding is 0 - 2 + 0.5.
    fn probe_value() -> f32 {
        -1.5
    }

    fn load(v: serde_json::Value) -> std::result::Result<LearnedCost, String> {
        let f: CostFile = serde_json::from_value(v).map_err(|e| e.to_string())?;
        LearnedCost::from_file(f, 0xab, 2, Fsq::default_levels())
    }

    #[test]
    fn embeds_by_the_layers_and_measures_l1() {
        let mut c = load(file()).unwrap();
        let mut e = [0.0f32; 1];
        c.embed(&[0, 0], &mut e).unwrap();
        assert_eq!(e[0], probe_value());
        // Token 0 = the last id (every digit at its top level: codes 0.75 x 3, 1 x 3 = 5.25);
        // token 1's first digit 7: code 0.75, h1 = relu(-0.75) = 0.
        let top = Fsq::default_levels().codebook_size() - 1;
        c.embed(&[top, 7], &mut e).unwrap();
        assert!((e[0] - (5.25 + 0.5)).abs() < 1e-6, "{}", e[0]);
        assert_eq!(LearnedCost::distance(&[1.0, -2.0], &[0.5, 1.0]), 3.5);
    }

    #[test]
    fn refuses_what_does_not_fit_with_the_reason() {
        let cases: [(&str, serde_json::Value, &str); 7] = [
            ("format", serde_json::json!("v0"), "format"),
            (
                "tokenizer_id",
                serde_json::json!("00000000000000ac"),
                "tokenizer",
            ),
            ("tokens", serde_json::json!(3), "tokens per frame"),
            ("levels", serde_json::json!([8, 8, 8, 5, 5]), "FSQ levels"),
            ("activation", serde_json::json!("gelu"), "activation"),
            (
                "probe",
                serde_json::json!({"ids": [[0, 0]], "embeddings": [[-1.4]]}),
                "differs",
            ),
            (
                "probe",
                serde_json::json!({"ids": [[64000, 0]], "embeddings": [[-1.5]]}),
                "probe",
            ),
        ];
        for (key, value, want) in cases {
            let mut v = file();
            v[key] = value;
            let err = load(v).err().unwrap_or_default();
            assert!(err.contains(want), "{key}: {err}");
        }
        let mut v = file();
        v["layers"][1]["weight"] = serde_json::json!([1.0]);
        assert!(load(v).err().unwrap_or_default().contains("weights"));
        let mut v = file();
        v["layers"][0]["inputs"] = serde_json::json!(11);
        assert!(load(v).err().unwrap_or_default().contains("inputs"));
        let mut v = file();
        v["layers"] = serde_json::json!([]);
        assert!(load(v).err().unwrap_or_default().contains("0 layers"));
    }

    #[test]
    fn refuses_bad_frames_at_embedding() {
        let mut c = load(file()).unwrap();
        let mut e = [0.0f32; 1];
        assert!(c.embed(&[0], &mut e).is_err());
        assert!(c.embed(&[0, 64_000], &mut e).is_err());
        assert!(c.embed(&[0, 0], &mut [0.0; 2]).is_err());
    }

    #[test]
    fn the_experiments_cost_fits_its_encoder_and_reproduces_its_probe() {
        // The probe was computed by PyTorch when the file was written: loading recomputes it.
        // The cost was trained on the 8 tokens shipped until session 23, kept in recon8.
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/experiments/recon8");
        let encoder = plan8_onnx::Encoder::load(&models.join("encoder_8tok.onnx")).unwrap();
        let info = encoder.info();
        let file = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../docs/experiments/learned-cost/cost_8tok.json");
        let mut cost = LearnedCost::load(&file, info.tokenizer_id, 8, info.fsq).unwrap();
        let mut a = vec![0.0; cost.dim()];
        let mut b = vec![0.0; cost.dim()];
        cost.embed(&[17; 8], &mut a).unwrap();
        cost.embed(&[17; 8], &mut b).unwrap();
        assert_eq!(LearnedCost::distance(&a, &b), 0.0);
        cost.embed(&[40_000; 8], &mut b).unwrap();
        assert!(LearnedCost::distance(&a, &b) > 0.0);
        // Another encoder's tokens are refused.
        let err = LearnedCost::load(&file, info.tokenizer_id ^ 1, 8, info.fsq)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("tokenizer"), "{err}");
    }

    #[test]
    fn a_missing_or_corrupt_file_is_an_error_that_names_it() {
        let scratch = tempfile::Builder::new()
            .prefix("plan8-learned-cost-")
            .tempdir()
            .unwrap();
        let dir = scratch.path().to_path_buf();
        let missing = dir.join("missing.json");
        let err = LearnedCost::load(&missing, 0xab, 2, Fsq::default_levels())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            err.contains("missing.json") && err.contains("learned_cost"),
            "{err}"
        );
        let corrupt = dir.join("corrupt.json");
        std::fs::write(&corrupt, "{\"format\": ").unwrap();
        let err = LearnedCost::load(&corrupt, 0xab, 2, Fsq::default_levels())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("corrupt.json"), "{err}");
        let good = dir.join("good.json");
        std::fs::write(&good, file().to_string()).unwrap();
        assert!(LearnedCost::load(&good, 0xab, 2, Fsq::default_levels()).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
