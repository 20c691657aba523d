//! The world model's parameters, read out of its ONNX export.
//!
//! The export (`plan8_models.export`, contract 1) keeps the trained parameters as initializers
//! named after the PyTorch modules (`blocks.0.self_attn.qkv.weight`, …) and writes the folded
//! embedding tables and the history key/value positions as constants. The named ones are
//! read by name; the six embedding tables are the 2-D constants the graph's six `Gather`s read
//! (the history keys' pair, the history values' pair, then the targets' pair, in node order,
//! each pair the low table of `P` rows and the high table of `C / P + 1` rows), and the two
//! positions are the `[1, tau * N, d]` constants added to the history keys and values. Whatever
//! does not fit this shape is refused; [`super::NativeWorldModel`] then also checks its output
//! against tract's on probe inputs before it is used.

use std::collections::HashMap;
use std::path::Path;

use tract_onnx::pb::{self, tensor_proto::DataType};

use super::gemm::Packed;
use crate::error::{ModelError, Result};

/// A dense f32 tensor: its dimensions and values in row-major order.
#[derive(Clone, Debug)]
pub(crate) struct Dense {
    pub(crate) dims: Vec<usize>,
    pub(crate) values: Vec<f32>,
}

/// One folded embedding: an id's vector is `low[id % p] + high[id / p]`.
#[derive(Clone, Debug)]
pub(crate) struct Folded {
    /// `[p, width]`.
    pub(crate) low: Vec<f32>,
    /// `[C / p + 1, width]`: the last row is the mask token's.
    pub(crate) high: Vec<f32>,
    /// Rows of `low`.
    pub(crate) p: usize,
}

impl Folded {
    /// Adds the vector of `id` (`id <= C`, checked by the caller) to `into`.
    #[inline]
    pub(crate) fn add_to(&self, id: usize, into: &mut [f32]) {
        let w = into.len();
        let (lo, hi) = (id % self.p, id / self.p);
        let l = &self.low[lo * w..(lo + 1) * w];
        let h = &self.high[hi * w..(hi + 1) * w];
        for ((o, a), b) in into.iter_mut().zip(l).zip(h) {
            *o += a + b;
        }
    }

    /// Writes `base + (the vector of id)` to `into` (`id <= C`, checked by the caller): the
    /// same values as copying `base` and [`Folded::add_to`].
    #[inline]
    pub(crate) fn sum_into(&self, id: usize, base: &[f32], into: &mut [f32]) {
        let w = into.len();
        let (lo, hi) = (id % self.p, id / self.p);
        let l = &self.low[lo * w..(lo + 1) * w];
        let h = &self.high[hi * w..(hi + 1) * w];
        for (((o, &p), a), b) in into.iter_mut().zip(base).zip(l).zip(h) {
            *o = p + (a + b);
        }
    }
}

/// A linear layer `y = x W + b`, `W` stored `[in, out]`.
#[derive(Clone, Debug)]
pub(crate) struct Linear {
    pub(crate) w: Vec<f32>,
    /// `w` packed for [`super::gemm::linear`].
    pub(crate) packed: Packed,
    pub(crate) b: Vec<f32>,
    pub(crate) inputs: usize,
    pub(crate) outputs: usize,
}

/// One transformer block's parameters.
#[derive(Clone, Debug)]
pub(crate) struct BlockWeights {
    pub(crate) qkv: Linear,
    pub(crate) self_out: Linear,
    pub(crate) cross_q: Linear,
    pub(crate) cross_out: Linear,
    pub(crate) fc: Linear,
    pub(crate) proj: Linear,
    /// adaLN: `c -> 9 d` (shift, scale, gate for self-attention, cross-attention, MLP).
    pub(crate) ada: Linear,
}

/// Everything the native forward pass reads.
#[derive(Clone, Debug)]
pub(crate) struct Weights {
    pub(crate) d: usize,
    pub(crate) heads: usize,
    pub(crate) tokens: usize,
    pub(crate) history: usize,
    pub(crate) width: usize,
    pub(crate) mask_id: usize,
    pub(crate) eps: f32,
    pub(crate) embed: Folded,
    pub(crate) hist_k: Folded,
    pub(crate) hist_v: Folded,
    /// `[tau * N, d]` each.
    pub(crate) pos_k: Vec<f32>,
    pub(crate) pos_v: Vec<f32>,
    /// `[N, d]`.
    pub(crate) pos_tgt: Vec<f32>,
    /// `[d]`.
    pub(crate) time: Vec<f32>,
    pub(crate) act1: Linear,
    pub(crate) act2: Linear,
    pub(crate) blocks: Vec<BlockWeights>,
    pub(crate) ada_out: Linear,
    pub(crate) head: Linear,
}

/// The values of a tensor proto as f32, or why not.
pub(crate) fn dense(t: &pb::TensorProto) -> std::result::Result<Dense, String> {
    if t.data_type != DataType::Float as i32 {
        return Err(format!("`{}` is not float32", t.name));
    }
    let dims: Vec<usize> = t
        .dims
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| format!("`{}` has dimension {d}", t.name)))
        .collect::<std::result::Result<_, _>>()?;
    let count: usize = dims.iter().product();
    let values: Vec<f32> = if !t.raw_data.is_empty() {
        t.raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    if values.len() != count {
        return Err(format!(
            "`{}` holds {} values for dimensions {dims:?} (external data is not supported)",
            t.name,
            values.len()
        ));
    }
    Ok(Dense { dims, values })
}

/// Reads [`Weights`] for a model of `tokens` tokens, `history` frames, `width` logits per
/// token and mask id `mask_id` out of `proto`.
pub(crate) fn read(
    path: &Path,
    proto: &pb::ModelProto,
    tokens: usize,
    history: usize,
    width: usize,
    mask_id: usize,
) -> Result<Weights> {
    read_inner(proto, tokens, history, width, mask_id).map_err(|reason| ModelError::Native {
        path: path.to_path_buf(),
        reason,
    })
}

fn read_inner(
    proto: &pb::ModelProto,
    tokens: usize,
    history: usize,
    width: usize,
    mask_id: usize,
) -> std::result::Result<Weights, String> {
    let graph = proto.graph.as_ref().ok_or("no graph")?;
    let mut named: HashMap<&str, &pb::TensorProto> = HashMap::new();
    for t in &graph.initializer {
        named.insert(t.name.as_str(), t);
    }
    for n in graph.node.iter().filter(|n| n.op_type == "Constant") {
        if let (Some(out), Some(t)) = (
            n.output.first(),
            n.attribute
                .iter()
                .find(|a| a.name == "value")
                .and_then(|a| a.t.as_ref()),
        ) {
            named.insert(out.as_str(), t);
        }
    }
    let get = |name: &str| -> std::result::Result<Dense, String> {
        named
            .get(name)
            .ok_or_else(|| format!("no parameter `{name}`"))
            .and_then(|t| dense(t))
    };
    let linear = |prefix: &str| -> std::result::Result<Linear, String> {
        let w = get(&format!("{prefix}.weight"))?;
        let b = get(&format!("{prefix}.bias"))?;
        match (w.dims.as_slice(), b.dims.as_slice()) {
            (&[i, o], &[ob]) if o == ob && i > 0 && o > 0 => Ok(Linear {
                packed: Packed::new(&w.values, i, o),
                w: w.values,
                b: b.values,
                inputs: i,
                outputs: o,
            }),
            _ => Err(format!(
                "`{prefix}`: weight {:?} and bias {:?} do not make a linear layer (of at least one input and output)",
                w.dims, b.dims
            )),
        }
    };
    let expect = |what: &str, l: &Linear, i: usize, o: usize| {
        if l.inputs == i && l.outputs == o {
            Ok(())
        } else {
            Err(format!(
                "`{what}` is {}×{}, expected {i}×{o}",
                l.inputs, l.outputs
            ))
        }
    };

    let pos_tgt = get("pos_tgt")?;
    let d = *pos_tgt.dims.last().ok_or("`pos_tgt` has no dimensions")?;
    if pos_tgt.dims != [1, tokens, d] {
        return Err(format!(
            "`pos_tgt` is {:?}, expected [1, {tokens}, d]",
            pos_tgt.dims
        ));
    }
    let time = get("time")?;
    if time.dims != [1, 1, d] {
        return Err(format!("`time` is {:?}, expected [1, 1, {d}]", time.dims));
    }
    let act1 = linear("act1")?;
    expect("act1", &act1, 3, d)?;
    let act2 = linear("act2")?;
    expect("act2", &act2, d, d)?;
    let mut blocks = Vec::new();
    while named.contains_key(format!("blocks.{}.ada.weight", blocks.len()).as_str()) {
        let p = format!("blocks.{}", blocks.len());
        let l = |s: &str| linear(&format!("{p}.{s}"));
        let b = BlockWeights {
            qkv: l("self_attn.qkv")?,
            self_out: l("self_attn.out")?,
            cross_q: l("cross.q")?,
            cross_out: l("cross.out")?,
            fc: l("mlp.fc")?,
            proj: l("mlp.proj")?,
            ada: l("ada")?,
        };
        expect(&format!("{p}.self_attn.qkv"), &b.qkv, d, 3 * d)?;
        expect(&format!("{p}.self_attn.out"), &b.self_out, d, d)?;
        expect(&format!("{p}.cross.q"), &b.cross_q, d, d)?;
        expect(&format!("{p}.cross.out"), &b.cross_out, d, d)?;
        expect(&format!("{p}.mlp.fc"), &b.fc, d, b.fc.outputs)?;
        expect(&format!("{p}.mlp.proj"), &b.proj, b.fc.outputs, d)?;
        expect(&format!("{p}.ada"), &b.ada, d, 9 * d)?;
        blocks.push(b);
    }
    if blocks.is_empty() {
        return Err("no transformer blocks (`blocks.0.ada.weight`)".into());
    }
    if blocks.iter().any(|b| b.fc.outputs != blocks[0].fc.outputs) {
        return Err("the blocks' MLPs differ in width".into());
    }
    let ada_out = linear("ada_out")?;
    expect("ada_out", &ada_out, d, 2 * d)?;
    let head = linear("head")?;
    expect("head", &head, d, width)?;

    // Attention heads: the reshape of the query to [B, N, heads, d / heads].
    let heads = attention_heads(graph, tokens, d)?;

    // The six tables read by Gather, in node order, and the history positions.
    let gathers: Vec<Dense> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "Gather")
        .filter_map(|n| n.input.first())
        .filter_map(|name| named.get(name.as_str()))
        .map(|t| dense(t))
        .collect::<std::result::Result<_, _>>()?;
    if gathers.len() != 6 {
        return Err(format!(
            "{} Gathers read constant tables, expected 6 (history keys, history values, targets; low and high each)",
            gathers.len()
        ));
    }
    let fold = |low: &Dense, high: &Dense, what: &str| -> std::result::Result<Folded, String> {
        match (low.dims.as_slice(), high.dims.as_slice()) {
            (&[p, w], &[h, w2])
                if w == d && w2 == d && p > 0 && h > 0 && p * (h - 1) == mask_id =>
            {
                Ok(Folded {
                    low: low.values.clone(),
                    high: high.values.clone(),
                    p,
                })
            }
            _ => Err(format!(
                "{what}: tables {:?} and {:?} are not a folded embedding of width {d} for mask id {mask_id}",
                low.dims, high.dims
            )),
        }
    };
    let hist_k = fold(&gathers[0], &gathers[1], "history keys")?;
    let hist_v = fold(&gathers[2], &gathers[3], "history values")?;
    let embed = fold(&gathers[4], &gathers[5], "target embedding")?;
    let t = history * tokens;
    let positions: Vec<Dense> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "Add")
        .flat_map(|n| n.input.iter())
        .filter_map(|name| named.get(name.as_str()))
        .map(|t| dense(t))
        .collect::<std::result::Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|x| x.dims == [1, t, d])
        .collect();
    let [pos_k, pos_v] = positions.as_slice() else {
        return Err(format!(
            "{} constants of shape [1, {t}, {d}] are added, expected 2 (history key and value positions)",
            positions.len()
        ));
    };
    let eps = graph
        .node
        .iter()
        .filter(|n| n.op_type == "LayerNormalization")
        .flat_map(|n| n.attribute.iter().filter(|a| a.name == "epsilon"))
        .map(|a| a.f)
        .next()
        .unwrap_or(1e-5);
    Ok(Weights {
        d,
        heads,
        tokens,
        history,
        width,
        mask_id,
        eps,
        embed,
        hist_k,
        hist_v,
        pos_k: pos_k.values.clone(),
        pos_v: pos_v.values.clone(),
        pos_tgt: pos_tgt.values,
        time: time.values,
        act1,
        act2,
        blocks,
        ada_out,
        head,
    })
}

/// The head count, from the constant shape of the first Reshape to `[-1, N, heads, d/heads]`.
fn attention_heads(
    graph: &pb::GraphProto,
    tokens: usize,
    d: usize,
) -> std::result::Result<usize, String> {
    let consts: HashMap<&str, &pb::TensorProto> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "Constant")
        .filter_map(|n| {
            Some((
                n.output.first()?.as_str(),
                n.attribute.iter().find(|a| a.name == "value")?.t.as_ref()?,
            ))
        })
        .chain(graph.initializer.iter().map(|t| (t.name.as_str(), t)))
        .collect();
    for n in graph.node.iter().filter(|n| n.op_type == "Reshape") {
        let Some(shape) = n.input.get(1).and_then(|s| consts.get(s.as_str())) else {
            continue;
        };
        let dims: Vec<i64> = if !shape.raw_data.is_empty() {
            shape
                .raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect()
        } else {
            shape.int64_data.clone()
        };
        if let &[-1, n, h, dh] = dims.as_slice()
            && n == tokens as i64
            && h > 0
            && h * dh == d as i64
        {
            return Ok(h as usize);
        }
    }
    Err(format!(
        "no Reshape to [-1, {tokens}, heads, {d}/heads]: cannot tell the attention heads"
    ))
}
