"""The models in onnx/models: contract-consistent, within the size budget, and reproducing the
parity fixtures in onnx/tests/fixtures (what the Rust tract test compares against)."""

import re
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from plan8_models import export, fsq

from conftest import requires_vnni

ROOT = Path(__file__).resolve().parents[3]
MODELS = ROOT / "onnx" / "models"
FIX = ROOT / "onnx" / "tests" / "fixtures"
# The models and fixtures ship with the repository: a missing file is a failure, not a skip.


def _run(path, feed):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, feed)[0]


def test_shipped_models_fit_the_20_mb_budget():
    assert sum(p.stat().st_size for p in MODELS.iterdir() if p.is_file()) <= 20 * 1024 * 1024


def test_shipped_world_models_carry_their_encoders_tokenizer_id():
    for wm in MODELS.glob("world_model_*tok*.onnx"):
        n = re.search(r"_(\d+tok)", wm.name).group(1)
        enc_id = export.metadata(onnx.load(str(MODELS / f"encoder_{n}.onnx")))["plan8.tokenizer_id"]
        assert export.metadata(onnx.load(str(wm)))["plan8.tokenizer_id"] == enc_id, wm.name
        assert export.tokenizer_id(onnx.load(str(MODELS / f"encoder_{n}.onnx"))) == enc_id


def _fixture_reproduces(tag, name):
    img = np.load(FIX / "encoder_image.npy")
    lat = _run(MODELS / name, {"image": img})
    assert np.allclose(lat, np.load(FIX / f"encoder_latents_{tag}.npy"), atol=1e-5)
    ids = fsq.latents_to_indices(lat).numpy()
    assert np.array_equal(ids, np.load(FIX / f"encoder_tokens_{tag}.npy"))


def test_fixtures_reproduce_with_onnxruntime():
    _fixture_reproduces("f32", "encoder_8tok.onnx")


def _digits(ids):
    return np.asarray(fsq.indices_to_digits(torch.as_tensor(ids)))


def _argmax_agreement(logits, want):
    """Share of (row, token, FSQ dimension) whose argmax over the dimension's levels agrees."""
    edges = np.cumsum((0,) + tuple(fsq.LEVELS))
    return float(np.mean([(logits[..., a:b].argmax(-1) == want[..., a:b].argmax(-1)).mean()
                          for a, b in zip(edges[:-1], edges[1:])]))


@requires_vnni
def test_int8_fixtures_reproduce_with_onnxruntime_within_the_int8_bar():
    # int8 outputs depend on onnxruntime's CPU kernels even among VNNI CPUs (a Zen 5 EPYC,
    # session 33: encoder latents within 0.059 of the fixtures made on another machine, 98.96 %
    # of digits and 98.6 % of the world model's argmaxes alike), so onnxruntime is held to the
    # int8 bar of onnx/tests/fixtures/README.md, the one tract's int8 is held to
    # (onnx/tests/parity.rs); the f32 outputs must still match exactly.
    img = np.load(FIX / "encoder_image.npy")
    lat = _run(MODELS / "encoder_8tok_int8.onnx", {"image": img})
    assert np.abs(lat - np.load(FIX / "encoder_latents_int8.npy")).max() <= 0.1
    digits = _digits(fsq.latents_to_indices(lat).numpy())
    assert (digits == _digits(np.load(FIX / "encoder_tokens_int8.npy"))).mean() >= 0.95
    feed = {k: np.load(FIX / f"wm_{k}.npy") for k in ("history", "action", "targets")}
    assert np.allclose(_run(MODELS / "world_model_8tok.onnx", feed), np.load(FIX / "wm_logits_f32.npy"), atol=1e-4)
    int8 = _run(MODELS / "world_model_8tok_int8.onnx", feed)
    assert _argmax_agreement(int8, np.load(FIX / "wm_logits_int8.npy")) >= 0.95
    if (FIX / "world_model_joint_tiny.onnx").exists():
        one = {k: v[:1] for k, v in feed.items()}
        assert np.allclose(_run(FIX / "world_model_joint_tiny.onnx", one), np.load(FIX / "joint_logits_f32.npy"), atol=1e-4)


def test_diagnose_cuts_the_encoder_at_the_frozen_backbone():
    from plan8_models.diagnose import features
    img = np.load(FIX / "encoder_image.npy")[:2]
    f = features(MODELS / "encoder_8tok.onnx", img)
    assert f.shape == (2, 64, 128)  # 64 patch tokens of width 128, as the resampler reads them
    # a different pair of frames gives different features (the cut is not at a constant)
    g = features(MODELS / "encoder_8tok.onnx", np.load(FIX / "encoder_image.npy")[2:4])
    assert np.abs(f.astype(np.float32) - g.astype(np.float32)).max() > 0.1


def test_shipped_cards_are_what_the_pipeline_writes_from_their_metrics(tmp_path):
    """The cards' text lives in plan8_models/card_templates/ and cards.py: the committed cards
    must be what `pipeline --cards-only` writes from the committed metrics, so neither drifts alone."""
    import shutil

    from plan8_models.pipeline import PRESETS, rewrite_cards
    for f in list(MODELS.glob("metrics_*tok.json")) + list(MODELS.glob("world_model_*tok.pt")):
        shutil.copy(f, tmp_path / f.name)
    rewrite_cards(PRESETS["full"], tmp_path, log=lambda s: None)
    # The goal locator's card is its own command's (tests/test_goal_locator.py).
    cards = sorted(p.name for p in MODELS.glob("*tok.md") if not p.name.startswith("goal_locator"))
    assert cards == sorted(p.name for p in tmp_path.glob("*tok.md")) and len(cards) == 4
    for name in cards:
        assert (tmp_path / name).read_text() == (MODELS / name).read_text(), name
