//! Tiny models that follow the model contract, built in code: for tests of the runtime, the
//! planner node and the closed loop without trained models, and for trying the runtime. They
//! are not trained: the encoder maps the mean colour of an image to latents, the world model
//! maps targets and action to logits linearly.

use prost::Message;
use tract_onnx::pb::{
    self, AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
    tensor_proto::DataType, tensor_shape_proto::Dimension,
    tensor_shape_proto::dimension::Value as DimV,
};

/// The tokenizer id both synthetic models carry.
pub const TOKENIZER_ID: &str = "00c0ffee12345678";

/// A tensor value-info with dims given as numbers or symbols.
pub fn vi(name: &str, t: DataType, dims: &[&str]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            denotation: String::new(),
            value: Some(match d.parse::<i64>() {
                Ok(n) => DimV::DimValue(n),
                Err(_) => DimV::DimParam((*d).to_string()),
            }),
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: t as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
        }),
        doc_string: String::new(),
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}

fn floats(name: &str, dims: &[i64], v: Vec<f32>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: DataType::Float as i32,
        float_data: v,
        ..Default::default()
    }
}

fn ints(name: &str, v: Vec<i64>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: vec![v.len() as i64],
        data_type: DataType::Int64 as i32,
        int64_data: v,
        ..Default::default()
    }
}

fn meta(kv: &[(&str, &str)]) -> Vec<StringStringEntryProto> {
    kv.iter()
        .map(|(k, v)| StringStringEntryProto {
            key: (*k).into(),
            value: (*v).into(),
        })
        .collect()
}

fn model(graph: GraphProto, metadata: Vec<StringStringEntryProto>) -> ModelProto {
    ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 13,
        }],
        producer_name: "plan8-tests".into(),
        graph: Some(graph),
        metadata_props: metadata,
        ..Default::default()
    }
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

/// The protobuf bytes of a model.
pub fn to_bytes(m: &ModelProto) -> Vec<u8> {
    m.encode_to_vec()
}
