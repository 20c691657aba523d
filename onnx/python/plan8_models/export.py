"""ONNX export per onnx/CONTRACT.md, int8 static quantisation (onnxruntime QOperator format,
MatMul only), the tokenizer id, the reference logits a world model records for the native
runtime's parity check, and graph facts (MatMul FLOPs, op counts).

  python -m plan8_models.export record-reference onnx/models/world_model_8tok.onnx ...

records (or re-records) the reference logits in existing f32 world-model files."""

import hashlib
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from . import fsq

CONTRACT = "1"
OPSET = 17

# The native runtime's parity probe (onnx/src/native/mod.rs: PROBE_ROWS, REFERENCE_FORMAT,
# REFERENCE_LOGITS_KEY, probe_batch): a world model records its logits on that batch, and the
# runtime compares its own with them at load instead of running tract.
PROBE_ROWS = 7
REFERENCE_KEY = "plan8.reference_logits"
REFERENCE_FORMAT = "probe1:"


def _levels_str(levels):
    return ",".join(str(l) for l in levels)


def set_metadata(model, meta):
    del model.metadata_props[:]
    for k, v in meta.items():
        p = model.metadata_props.add()
        p.key, p.value = k, str(v)


def metadata(model):
    return {p.key: p.value for p in model.metadata_props}


def encoder_metadata(path):
    """The plan8 metadata of the encoder file `path`; SystemExit with the reason for a file
    that cannot be read as ONNX or is not a plan8 encoder (for the training commands)."""
    try:
        meta = metadata(onnx.load(str(path)))
    except Exception as e:  # a missing file, a truncated or foreign one
        raise SystemExit(f"{path}: cannot read it as an ONNX model ({e})") from e
    if meta.get("plan8.kind") != "encoder":
        raise SystemExit(f"{path}: not a plan8 encoder (plan8.kind {meta.get('plan8.kind')!r})")
    return meta


def tokenizer_id(encoder_f32: onnx.ModelProto):
    """First 16 hex digits of SHA-256 over the f32 encoder's initializers, in graph order, each
    as its raw little-endian C-order bytes (numpy_helper.to_array(t).tobytes())."""
    h = hashlib.sha256()
    for t in encoder_f32.graph.initializer:
        h.update(numpy_helper.to_array(t).tobytes())
    return h.hexdigest()[:16]


def _finish(path, meta, output_shapes=None, allow_gemm=False):
    """Strip value_info (tract re-derives shapes; a stale concrete batch breaks it), state the
    outputs' shapes as the contract has them ([B, ...] with B symbolic), check that no Gemm
    slipped in (unless `allow_gemm`: a graph that is never quantised), write the metadata."""
    m = onnx.load(str(path))
    del m.graph.value_info[:]
    for out in m.graph.output:
        if output_shapes and out.name in output_shapes:
            dims = out.type.tensor_type.shape.dim
            del dims[:]
            for v in output_shapes[out.name]:
                d = dims.add()
                if isinstance(v, str):
                    d.dim_param = v
                else:
                    d.dim_value = v
    ops = {n.op_type for n in m.graph.node}
    if "Gemm" in ops and not allow_gemm:
        raise RuntimeError(f"{path}: the graph has Gemm nodes; tract cannot run their int8 form")
    set_metadata(m, meta)
    onnx.checker.check_model(m)
    onnx.save(m, str(path))
    return m


def export_encoder(encoder, path, tokens, levels, image=64):
    encoder.eval()
    x = torch.zeros(1, image, image, 3, dtype=torch.uint8)
    torch.onnx.export(encoder, (x,), str(path), input_names=["image"], output_names=["latents"],
                      dynamic_axes={"image": {0: "B"}, "latents": {0: "B"}}, opset_version=OPSET,
                      dynamo=False)
    m = onnx.load(str(path))
    meta = {"plan8.contract": CONTRACT, "plan8.kind": "encoder", "plan8.levels": _levels_str(levels),
            "plan8.tokens": str(tokens), "plan8.image": f"{image}x{image}",
            "plan8.tokenizer_id": tokenizer_id(m), "plan8.precision": "f32"}
    return _finish(path, meta, {"latents": ["B", tokens, len(levels)]})


def export_world_model(wm, path, tok_id):
    wm.eval()
    cfg = wm.cfg
    args = (torch.full((2, cfg.history, cfg.tokens), cfg.mask_id, dtype=torch.int64),
            torch.zeros(2, 3), torch.full((2, cfg.tokens), cfg.mask_id, dtype=torch.int64))
    from .world_model import export_form

    with export_form(wm):
        torch.onnx.export(wm, args, str(path), input_names=["history", "action", "targets"],
                          output_names=["logits"],
                          dynamic_axes={k: {0: "B"} for k in ["history", "action", "targets", "logits"]},
                          opset_version=OPSET, dynamo=False)
    meta = {"plan8.contract": CONTRACT, "plan8.kind": "world_model", "plan8.levels": _levels_str(cfg.levels),
            "plan8.tokens": str(cfg.tokens), "plan8.history": str(cfg.history), "plan8.head": cfg.head,
            "plan8.tokenizer_id": tok_id, "plan8.precision": "f32", "plan8.dt_s": str(cfg.dt_s)}
    if cfg.jump_steps:
        meta["plan8.jump_steps"] = str(cfg.jump_steps)
    if getattr(cfg, "goal_in_history", False):
        meta["plan8.goal_in_history"] = "1"
    m = _finish(path, meta, {"logits": ["B", cfg.tokens, cfg.width]})
    if cfg.head != "factorized":
        return m  # the native runtime computes factorized heads only
    record_reference_logits(path)
    return onnx.load(str(path))


def probe_batch(tokens, history, mask_id):
    """The native runtime's parity probe batch, draw for draw (`probe_batch` in
    onnx/src/native/mod.rs): ids scattered over the codebook by xorshift32 from 0x9e3779b9,
    mask ids included, and actions computed in float32 as the Rust code does. Returns
    (history int64 [7, tau, N], action float32 [7, 3], targets int64 [7, N])."""
    state = 0x9E3779B9

    def draw():
        nonlocal state
        state ^= (state << 13) & 0xFFFFFFFF
        state ^= state >> 17
        state ^= (state << 5) & 0xFFFFFFFF
        return state

    def token(masked):
        r = draw()
        return mask_id if masked and r % 3 == 0 else r % (mask_id + 1)

    rows = PROBE_ROWS
    hist = [token(i % 11 == 0) for i in range(rows * history * tokens)]
    targets = [token(True) for _ in range(rows * tokens)]
    f = np.float32
    actions = [[f(0.3) * f(r) - f(0.9), f(0.1) * f(r) - f(0.3), f(0.2) - f(0.07) * f(r)] for r in range(rows)]
    return (np.array(hist, dtype=np.int64).reshape(rows, history, tokens),
            np.array(actions, dtype=np.float32),
            np.array(targets, dtype=np.int64).reshape(rows, tokens))


def record_reference_logits(path):
    """Runs the f32 world model at `path` in onnxruntime on the probe batch and records its
    logits in the file's metadata (REFERENCE_KEY: REFERENCE_FORMAT, then each float32's bits as
    8 hex digits, row-major [7, N, width]). Returns the logits."""
    import onnxruntime as ort

    m = onnx.load(str(path))
    meta = metadata(m)
    if (meta.get("plan8.kind"), meta.get("plan8.precision"), meta.get("plan8.head")) != ("world_model", "f32", "factorized"):
        raise ValueError(f"{path}: reference logits are recorded for f32 factorized-head world models only "
                         f"(kind {meta.get('plan8.kind')!r}, precision {meta.get('plan8.precision')!r}, "
                         f"head {meta.get('plan8.head')!r})")
    tokens, history = int(meta["plan8.tokens"]), int(meta["plan8.history"])
    mask_id = fsq.codebook_size(tuple(int(l) for l in meta["plan8.levels"].split(",")))
    h, a, t = probe_batch(tokens, history, mask_id)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    logits = sess.run(["logits"], {"history": h, "action": a, "targets": t})[0].astype(np.float32)
    if not np.isfinite(logits).all():
        raise ValueError(f"{path}: the probe batch gives non-finite logits")
    meta[REFERENCE_KEY] = REFERENCE_FORMAT + "".join(f"{v:08x}" for v in logits.reshape(-1).view(np.uint32))
    set_metadata(m, meta)
    onnx.save(m, str(path))
    return logits


def matmul_nodes(model_path):
    return [n.name for n in onnx.load(str(model_path)).graph.node if n.op_type == "MatMul"]


def quantize_int8(f32_path, int8_path, calibration, per_channel=False, exclude=(), form="qoperator"):
    """int8 MatMuls by onnxruntime's quantizer, per-tensor weights (per-channel on request),
    `exclude`: MatMul node names left in f32. `form`: "qoperator" (static QLinearMatMul, the
    shipped recipe), "qdq" (static QuantizeLinear/DequantizeLinear pairs around f32 MatMuls) or
    "weights_only" (dynamic: int8 weights, activations quantised per call, no calibration).
    Static forms use MinMax calibration on `calibration`, a list of input dicts from simulator
    data."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_dynamic, quantize_static

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(calibration)

        def get_next(self):
            return next(self.it, None)

    if form == "weights_only":
        quantize_dynamic(str(f32_path), str(int8_path), op_types_to_quantize=["MatMul"], per_channel=per_channel,
                         nodes_to_exclude=list(exclude), weight_type=QuantType.QInt8)
    elif form in ("qoperator", "qdq"):
        quantize_static(str(f32_path), str(int8_path), Reader(),
                        quant_format=QuantFormat.QOperator if form == "qoperator" else QuantFormat.QDQ,
                        op_types_to_quantize=["MatMul"], per_channel=per_channel, nodes_to_exclude=list(exclude),
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    else:
        raise ValueError(f"unknown int8 form {form!r}: qoperator, qdq or weights_only")
    f32 = onnx.load(str(f32_path))
    meta = metadata(f32)
    meta["plan8.precision"] = "int8"
    meta.pop(REFERENCE_KEY, None)  # f32 logits; the native runtime runs f32 only
    shapes = {o.name: [d.dim_param or d.dim_value for d in o.type.tensor_type.shape.dim] for o in f32.graph.output}
    return _finish(int8_path, meta, shapes)


def matmul_flops(model: onnx.ModelProto, batch):
    """2*M*K*N summed over MatMul / QLinearMatMul nodes with the batch fixed to `batch`."""
    m = onnx.ModelProto()
    m.CopyFrom(model)
    for vi in list(m.graph.input) + list(m.graph.output):
        d = vi.type.tensor_type.shape.dim[0]
        d.ClearField("dim_param")
        d.dim_value = batch
    m = onnx.shape_inference.infer_shapes(m)
    shapes = {vi.name: [d.dim_value for d in vi.type.tensor_type.shape.dim]
              for vi in list(m.graph.value_info) + list(m.graph.input) + list(m.graph.output)}
    for t in m.graph.initializer:
        shapes[t.name] = list(t.dims)
    total = 0
    for n in m.graph.node:
        if n.op_type in ("MatMul", "QLinearMatMul"):
            a, b = (n.input[0], n.input[1]) if n.op_type == "MatMul" else (n.input[0], n.input[3])
            out = shapes.get(n.output[0])
            k = shapes[a][-1] if a in shapes else None
            if out and k:
                total += 2 * int(np.prod(out)) * k
    return total


def op_counts(model):
    counts = {}
    for n in model.graph.node:
        counts[n.op_type] = counts.get(n.op_type, 0) + 1
    return dict(sorted(counts.items()))


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(prog="python -m plan8_models.export",
                                 description="Records the native runtime's reference logits in f32 world-model files.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record-reference", help="run each world model in onnxruntime on the parity probe batch "
                                                  "and record its logits in the file's metadata")
    rec.add_argument("paths", nargs="+", help="f32 world-model ONNX files (rewritten in place)")
    args = ap.parse_args(argv)
    for p in args.paths:
        logits = record_reference_logits(p)
        print(f"{p}: recorded {logits.size} reference logits (largest |logit| {np.abs(logits).max():.3f})")


if __name__ == "__main__":
    main()
