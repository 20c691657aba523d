//! Tiny models that follow the model contract, built in code: for tests of the runtime, the
//! planner node and the closed loop without trained models, and for trying the runtime. They
//! are not trained: the encoder maps the mean colour of an image to latents, the world model
//! maps targets and action to logits linearly.

use prost::Message;
use tract_onnx::pb::{
    self, AttributeProto, GraphProto, ModelProto, StringStringEntryProto, tensor_proto::DataType,
};

pub use crate::proto::vi;
use crate::proto::{floats, int_attr, ints, model, node};

/// The tokenizer id both synthetic models carry.
pub const TOKENIZER_ID: &str = "00c0ffee12345678";

fn meta(kv: &[(&str, &str)]) -> Vec<StringStringEntryProto> {
    kv.iter()
        .map(|(k, v)| StringStringEntryProto {
            key: (*k).into(),
            value: (*v).into(),
        })
        .collect()
}

/// A contract-conforming 8-token encoder for 64×64 images: latents = reshape(mean colour of the image · W, [B, 8, 6]).
pub fn encoder_proto() -> ModelProto {
    let w: Vec<f32> = (0..3 * 48)
        .map(|i| ((i * 37 % 17) as f32 - 8.0) / 400.0)
        .collect();
    let g = GraphProto {
        name: "encoder".into(),
        node: vec![
            node(
                "Cast",
                &["image"],
                "x",
                vec![int_attr("to", DataType::Float as i64)],
            ),
            node(
                "ReduceMean",
                &["x"],
                "m",
                vec![
                    AttributeProto {
                        name: "axes".into(),
                        r#type: pb::attribute_proto::AttributeType::Ints as i32,
                        ints: vec![1, 2],
                        ..Default::default()
                    },
                    int_attr("keepdims", 0),
                ],
            ),
            node("MatMul", &["m", "w"], "z", vec![]),
            node("Reshape", &["z", "shape"], "latents", vec![]),
        ],
        initializer: vec![floats("w", &[3, 48], w), ints("shape", vec![-1, 8, 6])],
        input: vec![vi("image", DataType::Uint8, &["B", "64", "64", "3"])],
        output: vec![vi("latents", DataType::Float, &["B", "8", "6"])],
        ..Default::default()
    };
    model(
        g,
        meta(&[
            ("plan8.contract", "1"),
            ("plan8.kind", "encoder"),
            ("plan8.levels", "8,8,8,5,5,5"),
            ("plan8.tokens", "8"),
            ("plan8.image", "64x64"),
            ("plan8.tokenizer_id", TOKENIZER_ID),
            ("plan8.precision", "f32"),
        ]),
    )
}

/// A contract-conforming 8-token factorized world model: logits = targets·u + action·V (broadcast over tokens); history is unused.
pub fn world_model_proto() -> ModelProto {
    let u: Vec<f32> = (0..39).map(|i| (i as f32) * 1e-6).collect();
    let v: Vec<f32> = (0..3 * 39).map(|i| ((i % 13) as f32 - 6.0) / 3.0).collect();
    let g = GraphProto {
        name: "world_model".into(),
        node: vec![
            node(
                "Cast",
                &["targets"],
                "tf",
                vec![int_attr("to", DataType::Float as i64)],
            ),
            node("Unsqueeze", &["tf", "ax2"], "t3", vec![]),
            node("MatMul", &["t3", "u"], "tl", vec![]),
            node("MatMul", &["action", "v"], "al", vec![]),
            node("Unsqueeze", &["al", "ax1"], "a3", vec![]),
            node("Add", &["tl", "a3"], "logits", vec![]),
        ],
        initializer: vec![
            floats("u", &[1, 39], u),
            floats("v", &[3, 39], v),
            ints("ax2", vec![2]),
            ints("ax1", vec![1]),
        ],
        input: vec![
            vi("history", DataType::Int64, &["B", "4", "8"]),
            vi("action", DataType::Float, &["B", "3"]),
            vi("targets", DataType::Int64, &["B", "8"]),
        ],
        output: vec![vi("logits", DataType::Float, &["B", "8", "39"])],
        ..Default::default()
    };
    model(
        g,
        meta(&[
            ("plan8.contract", "1"),
            ("plan8.kind", "world_model"),
            ("plan8.levels", "8,8,8,5,5,5"),
            ("plan8.tokens", "8"),
            ("plan8.history", "4"),
            ("plan8.head", "factorized"),
            ("plan8.tokenizer_id", TOKENIZER_ID),
            ("plan8.precision", "f32"),
            ("plan8.dt_s", "0.25"),
        ]),
    )
}

/// Sets (or with an empty value removes) a metadata entry.
pub fn set_meta(m: &mut ModelProto, key: &str, value: &str) {
    m.metadata_props.retain(|e| e.key != key);
    if !value.is_empty() {
        m.metadata_props.push(StringStringEntryProto {
            key: key.into(),
            value: value.into(),
        });
    }
}

/// A model file's protobuf, decoded (for tests that edit a shipped model's metadata).
pub fn read_model(path: &std::path::Path) -> std::io::Result<ModelProto> {
    let bytes = std::fs::read(path)?;
    ModelProto::decode(bytes.as_slice())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// The protobuf bytes of a model.
pub fn to_bytes(m: &ModelProto) -> Vec<u8> {
    m.encode_to_vec()
}

/// A file that [`write_temp`] wrote into a folder of its own under the temporary directory.
/// Dereferences to the file's path; the folder and the file are removed when it is dropped.
#[derive(Debug)]
pub struct TempFile {
    path: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

impl std::ops::Deref for TempFile {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.path
    }
}

impl AsRef<std::path::Path> for TempFile {
    fn as_ref(&self) -> &std::path::Path {
        &self.path
    }
}

/// Writes `bytes` to `name` in a new folder of the temporary directory (its name starts with
/// `plan8-{tag}-`) and returns the file, which is removed with its folder when the returned
/// value is dropped: for tests that need a model file.
pub fn write_temp(tag: &str, name: &str, bytes: &[u8]) -> std::io::Result<TempFile> {
    let dir = tempfile::Builder::new()
        .prefix(&format!("plan8-{tag}-"))
        .tempdir()?;
    let path = dir.path().join(name);
    std::fs::write(&path, bytes)?;
    Ok(TempFile { path, _dir: dir })
}
