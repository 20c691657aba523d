"""The int8 encoder's quantisation-aware distillation (plan8_models.qat): its simulated int8
follows onnxruntime's, it leaves the model untouched, and its loader refuses files that are
not an f32 encoder of the expected shape."""

import types
from dataclasses import replace

import numpy as np
import onnx
import pytest
import torch
from onnxruntime.quantization.quant_utils import compute_scale_zp

from conftest import requires_vnni
from plan8_models import export, qat
from plan8_models.pipeline import PRESETS, quantize_encoder, run_encoder
from plan8_models.tokenizer import Encoder, TokenizerConfig

CFG = replace(TokenizerConfig(**PRESETS["smoke"].tok_cfg), tokens=8)


def frames(n, seed):
    """Smooth random images (blobs, not white noise), so the activations look like a camera's."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:64, 0:64] / 64.0
    out = np.empty((n, 64, 64, 3), np.uint8)
    for i in range(n):
        c = rng.random((3, 3))
        img = sum(np.sin(2 * np.pi * (c[k, 0] * 3 * xx + c[k, 1] * 3 * yy + c[k, 2]))[..., None]
                  * rng.random(3) for k in range(3))
        out[i] = np.clip(127 + 60 * img, 0, 255)
    return out


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(0)
    enc = Encoder(CFG).eval()
    with torch.no_grad():  # no two equal tensors (zero biases), which the exporter would merge
        for p in enc.parameters():
            p.add_(0.02 * torch.randn_like(p))
    return enc


@pytest.mark.parametrize("lo,hi,qmin,qmax,sym", [(-1.3, 2.1, 0, 255, False), (0.4, 2.0, 0, 255, False),
                                                  (-0.7, 0.2, -127, 127, True)])
def test_fake_quant_uses_onnxruntimes_scale_and_zero_point(lo, hi, qmin, qmax, sym):
    zp, scale = compute_scale_zp(np.float32(lo), np.float32(hi), np.int32(qmin), np.int32(qmax), symmetric=sym)
    x = torch.linspace(lo - 0.5, hi + 0.5, 997)
    want = (np.clip(np.round(x.numpy() / scale) + zp, qmin, qmax) - zp) * scale
    got = qat._fq(x, torch.tensor(lo), torch.tensor(hi), qmin, qmax, sym)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-6)


def test_fake_quant_passes_gradients_straight_through():
    x = torch.linspace(-1, 1, 11, requires_grad=True)
    qat._fq(x, torch.tensor(-1.0), torch.tensor(1.0), 0, 255, False).sum().backward()
    assert torch.equal(x.grad, torch.ones(11))


@requires_vnni
def test_simulated_int8_follows_onnxruntimes_int8_graph(encoder, tmp_path):
    calib_tr = types.SimpleNamespace(frames=frames(256, 1))
    test = frames(64, 2)
    f32, i8 = tmp_path / "enc.onnx", tmp_path / "enc_int8.onnx"
    export.export_encoder(encoder, f32, CFG.tokens, CFG.levels)
    quantize_encoder(f32, i8, calib_tr)
    z32, z8 = run_encoder(f32, test), run_encoder(i8, test)
    with qat.simulated_int8(encoder) as calibrate:
        calibrate(qat.calibration_frames(calib_tr))
        with torch.no_grad():
            sim = encoder(torch.from_numpy(test)).numpy()
    int8_error = np.abs(z8 - z32).mean()
    sim_error = np.abs(sim - z8).mean()
    assert int8_error > 0
    assert sim_error < 0.25 * int8_error, (sim_error, int8_error)


def test_simulated_int8_leaves_the_model_as_it_was(encoder):
    x = torch.from_numpy(frames(4, 3))
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    with torch.no_grad():
        ref = encoder(x)
        with qat.simulated_int8(encoder) as calibrate:
            calibrate([frames(8, 4)])
            assert not torch.equal(encoder(x), ref)
        after = encoder(x)
    assert torch.equal(after, ref)
    assert before.keys() == encoder.state_dict().keys()
    assert all(torch.equal(before[k], v) for k, v in encoder.state_dict().items())
    assert not any("forward" in vars(m) for _, m in qat.quantised_linears(encoder))


def test_only_the_shipped_recipes_matmuls_are_simulated(encoder):
    names = [n for n, _ in qat.quantised_linears(encoder)]
    assert "backbone.embed" not in names and "resampler.proj" not in names
    assert names[0].startswith("backbone.blocks.0.") and names[-1].startswith("resampler.blocks.")


def test_the_cell_target_pulls_only_latents_near_a_boundary():
    b = torch.tensor([0.0, 0.45, -0.48, 1.2, 2.55])
    np.testing.assert_allclose(qat.cell_target(b, 0.1).numpy(), [0.0, 0.4, -0.4, 1.2, 2.6], atol=1e-6)
    assert torch.equal(torch.round(qat.cell_target(b, 0.1)), torch.round(b))


def test_load_encoder_reads_an_export_back(encoder, tmp_path):
    path = tmp_path / "enc.onnx"
    export.export_encoder(encoder, path, CFG.tokens, CFG.levels)
    back = qat.load_encoder(path, CFG)
    x = torch.from_numpy(frames(3, 5))
    with torch.no_grad():
        assert torch.equal(back(x), encoder(x))


def test_load_encoder_refuses_int8_files_and_other_shapes(encoder, tmp_path):
    f32, i8 = tmp_path / "enc.onnx", tmp_path / "enc_int8.onnx"
    export.export_encoder(encoder, f32, CFG.tokens, CFG.levels)
    quantize_encoder(f32, i8, types.SimpleNamespace(frames=frames(64, 6)))
    with pytest.raises(ValueError, match="not an f32 encoder"):
        qat.load_encoder(i8, CFG)
    with pytest.raises(ValueError, match="tensor .* is"):
        qat.load_encoder(f32, replace(CFG, d=2 * CFG.d))


def test_distillation_trains_a_student_and_keeps_the_teacher(encoder, tmp_path):
    tr = types.SimpleNamespace(frames=frames(128, 7))
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    lines = []
    student = qat.distill(encoder, tr, steps=3, margin=0.1, batch=16, log=lines.append)
    assert any("simulated same tokens" in s for s in lines)
    assert all(torch.equal(before[k], v) for k, v in encoder.state_dict().items())
    assert any(not torch.equal(before[k], v) for k, v in student.state_dict().items())
    out = tmp_path / "student_int8.onnx"
    f32 = tmp_path / "teacher.onnx"
    export.export_encoder(encoder, f32, CFG.tokens, CFG.levels)
    qat.export_int8_student(student, f32, out, tr)
    meta = export.metadata(onnx.load(str(out)))
    assert meta["plan8.precision"] == "int8"
    assert meta["plan8.tokenizer_id"] == export.metadata(onnx.load(str(f32)))["plan8.tokenizer_id"]
