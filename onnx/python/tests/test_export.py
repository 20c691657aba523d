"""Exports follow onnx/CONTRACT.md and match PyTorch in onnxruntime.

Tolerances: f32 ONNX vs PyTorch eager, max abs difference <= 1e-4 on latents and logits
(observed ~1e-6). int8 graphs are checked structurally here (tiny random models say nothing
about quantisation error); the shipped models' int8 agreement is in their model cards."""

import re

import numpy as np
import onnx
import onnxruntime as ort
import torch

from plan8_models import export

F32_ATOL = 1e-4
ENC_KEYS = {"plan8.contract", "plan8.kind", "plan8.levels", "plan8.tokens", "plan8.image",
            "plan8.tokenizer_id", "plan8.precision"}
WM_KEYS = {"plan8.contract", "plan8.kind", "plan8.levels", "plan8.tokens", "plan8.history",
           "plan8.head", "plan8.tokenizer_id", "plan8.precision", "plan8.dt_s"}


def _sess(p):
    return ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])


def _io(model):
    def desc(vi):
        t = vi.type.tensor_type
        return vi.name, t.elem_type, [d.dim_param or d.dim_value for d in t.shape.dim]
    return [desc(v) for v in model.graph.input], [desc(v) for v in model.graph.output]


def _wm_inputs(rng, B, N=8, mask_id=64000):
    h = rng.integers(0, mask_id, (B, 4, N)).astype(np.int64)
    h[rng.random(h.shape) < 0.2] = mask_id
    t = rng.integers(0, mask_id, (B, N)).astype(np.int64)
    t[rng.random(t.shape) < 0.5] = mask_id
    return {"history": h, "action": rng.normal(size=(B, 3)).astype(np.float32) * 0.3, "targets": t}


def test_encoder_f32_matches_pytorch(tiny):
    x = np.random.default_rng(0).integers(0, 256, (5, 64, 64, 3), dtype=np.uint8)
    out = _sess(tiny["dir"] / "encoder.onnx").run(["latents"], {"image": x})[0]
    with torch.no_grad():
        ref = tiny["encoder"](torch.from_numpy(x)).numpy()
    assert out.shape == (5, 8, 6) and out.dtype == np.float32
    assert np.abs(out - ref).max() <= F32_ATOL


def test_world_model_f32_matches_pytorch_for_both_heads(tiny):
    rng = np.random.default_rng(1)
    for head, width in (("factorized", 39), ("joint", 64000)):
        feed = _wm_inputs(rng, 3)
        out = _sess(tiny["dir"] / f"wm_{head}.onnx").run(["logits"], feed)[0]
        with torch.no_grad():
            ref = tiny["wm"][head](*(torch.from_numpy(feed[k]) for k in ("history", "action", "targets"))).numpy()
        assert out.shape == (3, 8, width)
        assert np.abs(out - ref).max() <= F32_ATOL, head


def test_encoder_graphs_follow_the_contract(tiny):
    for name, prec in (("encoder.onnx", "f32"), ("encoder_int8.onnx", "int8")):
        m = onnx.load(str(tiny["dir"] / name))
        ins, outs = _io(m)
        assert ins == [("image", onnx.TensorProto.UINT8, ["B", 64, 64, 3])]
        assert outs == [("latents", onnx.TensorProto.FLOAT, ["B", 8, 6])]
        meta = export.metadata(m)
        assert set(meta) == ENC_KEYS
        assert meta["plan8.kind"] == "encoder" and meta["plan8.precision"] == prec
        assert meta["plan8.levels"] == "8,8,8,5,5,5" and meta["plan8.image"] == "64x64"
        assert meta["plan8.tokenizer_id"] == tiny["tokenizer_id"]


def test_tokenizer_id_is_sha256_prefix_of_f32_initializers(tiny):
    m = onnx.load(str(tiny["dir"] / "encoder.onnx"))
    tid = export.tokenizer_id(m)
    assert re.fullmatch(r"[0-9a-f]{16}", tid) and tid == tiny["tokenizer_id"]


def test_world_model_graphs_follow_the_contract(tiny):
    for name, head, width, prec in (("wm_factorized.onnx", "factorized", 39, "f32"),
                                    ("wm_factorized_int8.onnx", "factorized", 39, "int8"),
                                    ("wm_joint.onnx", "joint", 64000, "f32")):
        m = onnx.load(str(tiny["dir"] / name))
        ins, outs = _io(m)
        assert ins == [("history", onnx.TensorProto.INT64, ["B", 4, 8]),
                       ("action", onnx.TensorProto.FLOAT, ["B", 3]),
                       ("targets", onnx.TensorProto.INT64, ["B", 8])]
        assert outs == [("logits", onnx.TensorProto.FLOAT, ["B", 8, width])]
        meta = export.metadata(m)
        # f32 factorized world models also record the native runtime's reference logits.
        recorded = {export.REFERENCE_KEY} if (head, prec) == ("factorized", "f32") else set()
        assert set(meta) == WM_KEYS | recorded
        assert (meta["plan8.kind"], meta["plan8.head"], meta["plan8.precision"]) == ("world_model", head, prec)
        assert meta["plan8.history"] == "4" and meta["plan8.dt_s"] == "0.25"
        assert meta["plan8.tokenizer_id"] == tiny["tokenizer_id"]


def test_recorded_reference_logits_are_onnxruntimes_on_the_probe_batch(tiny, tmp_path):
    path = tiny["dir"] / "wm_factorized.onnx"
    value = export.metadata(onnx.load(str(path)))[export.REFERENCE_KEY]
    assert value.startswith(export.REFERENCE_FORMAT)
    hexes = value[len(export.REFERENCE_FORMAT):]
    assert len(hexes) == export.PROBE_ROWS * 8 * 39 * 8 and re.fullmatch("[0-9a-f]+", hexes)
    recorded = np.array([int(hexes[i:i + 8], 16) for i in range(0, len(hexes), 8)], dtype=np.uint32).view(np.float32)
    h, a, t = export.probe_batch(8, 4, 64000)
    # The probe scatters ids over the whole codebook, the mask id included, in all three inputs'
    # shapes; the actions are the Rust probe's float32 values.
    assert h.shape == (7, 4, 8) and t.shape == (7, 8) and a.shape == (7, 3)
    assert h.min() >= 0 and h.max() <= 64000 and (h == 64000).any() and (t == 64000).any()
    assert a[0].tolist() == [np.float32(-0.9), np.float32(-0.3), np.float32(0.2)]
    out = _sess(path).run(["logits"], {"history": h, "action": a, "targets": t})[0]
    assert np.array_equal(out.reshape(-1), recorded)
    # Encoders, int8 and joint heads record nothing (the native runtime does not run them).
    for name in ("encoder.onnx", "wm_factorized_int8.onnx", "wm_joint.onnx"):
        assert export.REFERENCE_KEY not in export.metadata(onnx.load(str(tiny["dir"] / name))), name
        copy = tmp_path / name
        copy.write_bytes((tiny["dir"] / name).read_bytes())
        try:
            export.record_reference_logits(copy)
        except ValueError as e:
            assert "f32 factorized-head world models only" in str(e)
        else:
            raise AssertionError(f"{name}: recorded reference logits")


def test_graphs_have_no_gemm_and_int8_uses_qlinearmatmul_without_value_info(tiny):
    for p in sorted(tiny["dir"].glob("*.onnx")):
        m = onnx.load(str(p))
        ops = export.op_counts(m)
        assert "Gemm" not in ops and "QGemm" not in ops, p.name
        assert len(m.graph.value_info) == 0, p.name
        if "int8" in p.name:
            assert ops.get("QLinearMatMul", 0) > 0 and "MatMul" not in ops, (p.name, ops)


def test_int8_graphs_run_with_any_batch(tiny):
    rng = np.random.default_rng(2)
    for B in (1, 7):
        lat = _sess(tiny["dir"] / "encoder_int8.onnx").run(
            ["latents"], {"image": rng.integers(0, 256, (B, 64, 64, 3), dtype=np.uint8)})[0]
        assert lat.shape == (B, 8, 6) and np.isfinite(lat).all()
        lg = _sess(tiny["dir"] / "wm_factorized_int8.onnx").run(["logits"], _wm_inputs(rng, B))[0]
        assert lg.shape == (B, 8, 39) and np.isfinite(lg).all()


def test_folded_embedding_equals_the_digit_sum_for_every_id_and_the_mask(tiny):
    """The export form's two-Gather embedding (tables folded over digit groups, the id split in
    f32) gives every id of the codebook, and the mask id, the training form's embedding."""
    from plan8_models.world_model import TokenEmbedding

    wm = tiny["wm"]["factorized"]
    ids = torch.arange(wm.cfg.mask_id + 1).reshape(1, -1)
    for emb in (m for m in wm.modules() if isinstance(m, TokenEmbedding)):
        with torch.no_grad():
            ref, got = emb(ids), emb.forward_folded(ids)
        assert torch.abs(ref - got).max() <= 1e-6
        low, high, p = emb.folded()
        assert (p, low.shape[0], high.shape[0]) == (512, 512, 126)


def test_int8_forms_have_their_operators_keep_the_contract_and_refuse_unknown_forms(tiny, tmp_path):
    # The forms scripts/int8-forms.sh compares: QDQ keeps f32 MatMuls between Quantize and
    # DequantizeLinear pairs, weights-only quantises activations per call (MatMulInteger).
    import pytest

    rng = np.random.default_rng(3)
    f32 = tiny["dir"] / "wm_factorized.onnx"
    calib = [_wm_inputs(rng, 4) for _ in range(2)]
    expect = {"qdq": "DequantizeLinear", "weights_only": "MatMulInteger"}
    for form, op in expect.items():
        out = tmp_path / f"wm_{form}.onnx"
        export.quantize_int8(f32, out, calib, form=form)
        m = onnx.load(str(out))
        assert export.op_counts(m).get(op, 0) > 0, (form, export.op_counts(m))
        assert export.metadata(m)["plan8.precision"] == "int8"
        lg = _sess(out).run(["logits"], _wm_inputs(rng, 5))[0]
        assert lg.shape == (5, 8, 39) and np.isfinite(lg).all()
    with pytest.raises(ValueError, match="unknown int8 form"):
        export.quantize_int8(f32, tmp_path / "x.onnx", calib, form="fp4")


def test_a_goal_conditioned_world_model_says_so_in_its_metadata(tmp_path):
    from plan8_models.world_model import WorldModel, WorldModelConfig

    wm = WorldModel(WorldModelConfig(d=8, depth=1, heads=2, goal_in_history=True))
    meta = export.metadata(export.export_world_model(wm, tmp_path / "wm_goal.onnx", "0123456789abcdef"))
    assert meta["plan8.goal_in_history"] == "1"
    assert set(meta) - {export.REFERENCE_KEY} == WM_KEYS | {"plan8.goal_in_history"}
