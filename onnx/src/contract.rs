//! The model contract (`onnx/CONTRACT.md`): metadata keys and tensor signatures, checked on
//! the ONNX protobuf before tract sees the graph.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use plan8_core::{Fsq, HeadKind, Rollout};
use tract_onnx::pb;

use crate::error::{ModelError, Result};

/// Version of the contract this crate implements.
pub const CONTRACT_VERSION: &str = "1";

/// Which graph a file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// Camera bytes → pre-quantisation latents.
    Encoder,
    /// History, action, targets → logits.
    WorldModel,
    /// Newest and goal token frames → where the goal lies (`crate::locator`).
    GoalLocator,
}

impl ModelKind {
    fn as_str(self) -> &'static str {
        match self {
            ModelKind::Encoder => "encoder",
            ModelKind::WorldModel => "world_model",
            ModelKind::GoalLocator => "goal_locator",
        }
    }
}

/// The metadata of a model, parsed and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    /// The file.
    pub path: PathBuf,
    /// Which graph.
    pub kind: ModelKind,
    /// FSQ levels.
    pub levels: Vec<u8>,
    /// The FSQ built from them.
    pub fsq: Fsq,
    /// Tokens per frame.
    pub tokens: usize,
    /// Camera image `(height, width)` (encoders).
    pub image: Option<(usize, usize)>,
    /// History frames (world models).
    pub history: Option<usize>,
    /// Classifier head (world models).
    pub head: Option<HeadKind>,
    /// Longest jump a world model was trained for (`plan8.jump_steps`, optional): such a model
    /// predicts the frame up to that many steps ahead from their composed displacement (the
    /// planner's `Rollout::Jump`). `None`: a one-step model (and every encoder).
    pub jump_steps: Option<usize>,
    /// A goal-conditioned world model (`plan8.goal_in_history` = `1`, optional, `0` if absent):
    /// its oldest history slot holds the goal's tokens (`plan8_core::WorldModel::goal_in_history`).
    pub goal_in_history: bool,
    /// Tokenizer id.
    pub tokenizer_id: u64,
    /// `f32` or `int8`.
    pub precision: String,
}

/// One dimension of an expected tensor shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    /// The symbolic batch dimension (any symbol or size).
    Batch,
    /// A fixed size.
    Fixed(usize),
}

fn meta_err(
    path: &Path,
    key: &'static str,
    expected: impl Into<String>,
    found: impl Into<String>,
) -> ModelError {
    ModelError::Metadata {
        path: path.to_path_buf(),
        key,
        expected: expected.into(),
        found: found.into(),
    }
}

fn get<'a>(
    m: &'a HashMap<String, String>,
    path: &Path,
    key: &'static str,
    expected: &str,
) -> Result<&'a str> {
    m.get(key)
        .map(String::as_str)
        .ok_or_else(|| meta_err(path, key, expected, "missing"))
}

fn parse_num<T: std::str::FromStr>(
    m: &HashMap<String, String>,
    path: &Path,
    key: &'static str,
    expected: &str,
) -> Result<T> {
    let v = get(m, path, key, expected)?;
    v.trim()
        .parse()
        .map_err(|_| meta_err(path, key, expected, format!("`{v}`")))
}

/// [`parse_num`] for a count that must be at least 1.
fn parse_count(
    m: &HashMap<String, String>,
    path: &Path,
    key: &'static str,
    expected: &str,
) -> Result<usize> {
    match parse_num(m, path, key, expected)? {
        0 => Err(meta_err(path, key, "at least 1", "0")),
        n => Ok(n),
    }
}

impl ModelInfo {
    /// The rollout a search of `horizon` steps runs on this world model: `requested`, if the
    /// model can do it, else an error that says what the file was trained for; `None` (auto)
    /// picks [`Rollout::Jump`] where the model was trained for jumps of at least `horizon`
    /// steps (`plan8.jump_steps`), [`Rollout::Steps`] otherwise. A jump model also runs step
    /// by step (it was trained on jumps of one step too).
    pub fn rollout_for(&self, requested: Option<Rollout>, horizon: usize) -> Result<Rollout> {
        let can_jump = self.jump_steps.is_some_and(|k| k >= horizon);
        match requested {
            Some(Rollout::Jump) if !can_jump => Err(meta_err(
                &self.path,
                "plan8.jump_steps",
                format!("at least {horizon} for a jump rollout over {horizon} steps"),
                match self.jump_steps {
                    Some(k) => format!("{k}"),
                    None => "none (a one-step world model; train_world_model --jump-steps K \
                             makes a jump model)"
                        .into(),
                },
            )),
            Some(r) => Ok(r),
            None if can_jump => Ok(Rollout::Jump),
            None => Ok(Rollout::Steps),
        }
    }

    /// Parses and checks the `plan8.*` metadata of `proto` for a model of `kind`.
    pub fn from_proto(path: &Path, proto: &pb::ModelProto, kind: ModelKind) -> Result<Self> {
        let m: HashMap<String, String> = proto
            .metadata_props
            .iter()
            .map(|p| (p.key.clone(), p.value.clone()))
            .collect();
        let contract = get(&m, path, "plan8.contract", CONTRACT_VERSION)?;
        if contract != CONTRACT_VERSION {
            return Err(meta_err(
                path,
                "plan8.contract",
                CONTRACT_VERSION,
                format!("`{contract}`"),
            ));
        }
        let k = get(&m, path, "plan8.kind", kind.as_str())?;
        if k != kind.as_str() {
            return Err(meta_err(
                path,
                "plan8.kind",
                format!("`{}`", kind.as_str()),
                format!("`{k}`"),
            ));
        }
        let levels_s = get(
            &m,
            path,
            "plan8.levels",
            "comma-separated FSQ levels such as 8,8,8,5,5,5",
        )?;
        let levels: Vec<u8> = levels_s
            .split(',')
            .map(|x| x.trim().parse::<u8>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                meta_err(
                    path,
                    "plan8.levels",
                    "comma-separated FSQ levels such as 8,8,8,5,5,5",
                    format!("`{levels_s}`"),
                )
            })?;
        let fsq = Fsq::new(&levels).map_err(|e| {
            meta_err(
                path,
                "plan8.levels",
                "a valid FSQ level list",
                format!("`{levels_s}` ({e})"),
            )
        })?;
        let tokens: usize = parse_num(&m, path, "plan8.tokens", "8 or 16")?;
        if !(1..=64).contains(&tokens) {
            return Err(meta_err(
                path,
                "plan8.tokens",
                "1 to 64 tokens per frame",
                tokens.to_string(),
            ));
        }
        let id_s = get(&m, path, "plan8.tokenizer_id", "16 hex digits")?;
        let tokenizer_id = u64::from_str_radix(id_s.trim(), 16)
            .ok()
            .filter(|_| id_s.trim().len() == 16)
            .ok_or_else(|| {
                meta_err(
                    path,
                    "plan8.tokenizer_id",
                    "16 hex digits",
                    format!("`{id_s}`"),
                )
            })?;
        let precision = m
            .get("plan8.precision")
            .cloned()
            .unwrap_or_else(|| "f32".into());
        let mut info = ModelInfo {
            path: path.to_path_buf(),
            kind,
            levels,
            fsq,
            tokens,
            image: None,
            history: None,
            head: None,
            jump_steps: None,
            goal_in_history: false,
            tokenizer_id,
            precision,
        };
        match kind {
            ModelKind::Encoder => {
                let s = get(&m, path, "plan8.image", "HxW such as 64x64")?;
                let parsed = s
                    .split_once('x')
                    .and_then(|(h, w)| Some((h.trim().parse().ok()?, w.trim().parse().ok()?)));
                match parsed {
                    Some((h, w)) if h > 0 && w > 0 => info.image = Some((h, w)),
                    _ => {
                        return Err(meta_err(
                            path,
                            "plan8.image",
                            "HxW such as 64x64",
                            format!("`{s}`"),
                        ));
                    }
                }
            }
            ModelKind::GoalLocator => {}
            ModelKind::WorldModel => {
                info.history = Some(parse_count(
                    &m,
                    path,
                    "plan8.history",
                    "the number of history frames, e.g. 4",
                )?);
                if m.contains_key("plan8.jump_steps") {
                    info.jump_steps = Some(parse_count(
                        &m,
                        path,
                        "plan8.jump_steps",
                        "the longest jump in steps, e.g. 8",
                    )?);
                }
                if let Some(v) = m.get("plan8.goal_in_history") {
                    info.goal_in_history = match v.trim() {
                        "1" => true,
                        "0" => false,
                        other => {
                            return Err(meta_err(
                                path,
                                "plan8.goal_in_history",
                                "`1` (the oldest history slot holds the goal) or `0`",
                                format!("`{other}`"),
                            ));
                        }
                    };
                }
                info.head = Some(
                    match get(&m, path, "plan8.head", "`factorized` or `joint`")? {
                        "factorized" => HeadKind::Factorized,
                        "joint" => HeadKind::Joint,
                        other => {
                            return Err(meta_err(
                                path,
                                "plan8.head",
                                "`factorized` or `joint`",
                                format!("`{other}`"),
                            ));
                        }
                    },
                );
            }
        }
        Ok(info)
    }
}

fn type_name(t: i32) -> String {
    pb::tensor_proto::DataType::try_from(t)
        .map(|d| d.as_str_name().to_lowercase())
        .unwrap_or_else(|_| format!("type {t}"))
}

fn describe(dims: &[Dim]) -> String {
    let v: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Batch => "B".into(),
            Dim::Fixed(n) => n.to_string(),
        })
        .collect();
    format!("[{}]", v.join(", "))
}

/// Checks that the graph has a tensor named `name` among its inputs (or outputs) with element
/// type `elem` and shape `dims`. An output dimension the graph leaves symbolic is accepted
/// (its size is checked when the model runs); an input's must match.
pub fn expect_tensor(
    path: &Path,
    graph: &pb::GraphProto,
    output: bool,
    name: &str,
    elem: pb::tensor_proto::DataType,
    dims: &[Dim],
) -> Result<()> {
    let initializers: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let list: Vec<&pb::ValueInfoProto> = if output {
        graph.output.iter().collect()
    } else {
        graph
            .input
            .iter()
            .filter(|v| !initializers.contains(&v.name.as_str()))
            .collect()
    };
    let side = if output { "output" } else { "input" };
    let expected = format!(
        "{side} of type {} and shape {}",
        type_name(elem as i32),
        describe(dims)
    );
    let err = |found: String| ModelError::Tensor {
        path: path.to_path_buf(),
        tensor: name.to_string(),
        expected: expected.clone(),
        found,
    };
    let Some(v) = list.iter().find(|v| v.name == name) else {
        let names: Vec<&str> = list.iter().map(|v| v.name.as_str()).collect();
        return Err(err(format!(
            "no such {side} (the graph's {side}s are {names:?})"
        )));
    };
    let Some(pb::type_proto::Value::TensorType(t)) =
        v.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return Err(err("a value that is not a tensor".into()));
    };
    let shape: Vec<String> = t
        .shape
        .as_ref()
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match &d.value {
                    Some(pb::tensor_shape_proto::dimension::Value::DimValue(n)) => n.to_string(),
                    Some(pb::tensor_shape_proto::dimension::Value::DimParam(p)) => p.clone(),
                    None => "?".into(),
                })
                .collect()
        })
        .unwrap_or_default();
    let found = format!(
        "type {} and shape [{}]",
        type_name(t.elem_type),
        shape.join(", ")
    );
    if t.elem_type != elem as i32 || shape.len() != dims.len() {
        return Err(err(found));
    }
    for (d, s) in dims.iter().zip(&shape) {
        // Exporters often leave output sizes symbolic; those are checked on the first run.
        let symbolic_output = output && s.parse::<usize>().is_err();
        if let Dim::Fixed(n) = d
            && s != &n.to_string()
            && !symbolic_output
        {
            return Err(err(found));
        }
    }
    Ok(())
}

/// Reads and decodes an ONNX file, with errors that name it.
pub fn read_proto(path: &Path) -> Result<pb::ModelProto> {
    use tract_onnx::prelude::Framework;
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let proto = tract_onnx::onnx()
        .proto_model_for_read(&mut bytes.as_slice())
        .map_err(|e| ModelError::NotOnnx {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    graph_of(path, &proto)?;
    Ok(proto)
}

/// The graph of a decoded model (which [`read_proto`] has checked is there).
pub fn graph_of<'a>(path: &Path, proto: &'a pb::ModelProto) -> Result<&'a pb::GraphProto> {
    proto.graph.as_ref().ok_or_else(|| ModelError::NotOnnx {
        path: path.to_path_buf(),
        reason: "no graph in the file".into(),
    })
}
