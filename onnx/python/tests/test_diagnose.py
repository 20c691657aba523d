"""The diagnostics' learned bottleneck codes, and the resampler diagnostic end to end on the
smoke preset's data (made by the smoke pipeline that runs before pytest; built on first use)."""

import re
from dataclasses import replace

import pytest
import torch

from plan8_models import diagnose
from plan8_models.diagnose import Bottleneck, PatchCode
from plan8_models.tokenizer import Backbone, TokenizerConfig

D, P = 32, 64


@pytest.mark.parametrize("pool,dims", [("flat", 48), ("flat", 7), ("attention", 48), ("attention", 12)])
def test_bottleneck_codes_have_the_asked_width_and_are_bounded(pool, dims):
    torch.manual_seed(0)
    code = Bottleneck(D, P, dims, pool)
    out = code(torch.randn(5, P, D) * 10)
    assert out.shape == (5, dims) and code.width == dims
    assert out.abs().max() <= 1


def test_attention_bottlenecks_refuse_sizes_that_are_not_whole_tokens():
    with pytest.raises(ValueError, match="multiple of 6"):
        Bottleneck(D, P, 50, "attention")


def test_the_bounds_patch_code_keeps_every_patch():
    code = PatchCode(D, P)
    assert code(torch.randn(3, P, D)).shape == (3, code.width) == (3, P * 16)


def test_the_resampler_diagnostic_trains_probes_and_quantises(tmp_path, monkeypatch):
    smoke = diagnose.PRESETS["smoke"]
    monkeypatch.setitem(diagnose.PRESETS, "full", smoke)  # tiny data, tiny backbone, 100 probe steps
    torch.manual_seed(0)
    backbone = tmp_path / "backbone_mae.pt"
    torch.save(Backbone(replace(TokenizerConfig(**smoke.tok_cfg), tokens=8)).state_dict(), backbone)
    lines = []
    diagnose.resampler(backbone, steps=3, idm_weight=1.0, margin=0.1, rounding=False, log=lines.append)
    text = "\n".join(lines)
    assert "margin weight 0.1, unrounded in training" in text
    for what in ("IDM R\\^2 from the 8 tokens", "IDM R\\^2 from its unrounded latents"):
        r2 = re.search(what + r".* mean (-?[0-9.]+|nan)", text)
        assert r2, text
    same = float(re.search(r"int8 encoder \(shipped recipe\): ([0-9.]+) % same tokens", text).group(1))
    assert 0 <= same <= 100
    assert re.search(r"\b[1-9][0-9]* distinct held-out tokens", text)


def test_int8_margins_bins_cover_every_item_and_add_up(monkeypatch):
    """On the shipped files and the smoke preset's held-out worlds: each model's bins hold all of
    its items, and their agreements, weighted by their shares, give the overall agreement."""
    monkeypatch.setitem(diagnose.PRESETS, "full", diagnose.PRESETS["smoke"])
    lines = []
    diagnose.int8_margins(diagnose.simdata.repo_root() / "onnx" / "models", 8, log=lines.append)
    heads = [i for i, s in enumerate(lines) if not s.startswith("  ")]
    assert [lines[i].split(",")[0] for i in heads] == ["encoder", "world model"], lines
    for start, end in zip(heads, heads[1:] + [len(lines)]):
        overall = float(re.search(r"int8 same (?:greedy )?token ([0-9.]+) %", lines[start]).group(1))
        bins = [re.search(r": +([0-9.]+) % of them, int8 agrees on +([0-9.]+|-) ", s + " ").groups()
                for s in lines[start + 1:end]]
        assert len(bins) == 5
        share = sum(float(s) for s, _ in bins)
        assert abs(share - 100) < 0.3, lines
        weighted = sum(float(s) * float(a) for s, a in bins if a != "-") / 100
        assert abs(weighted - overall) < 0.3, lines


def test_history_use_scores_real_and_repeated_histories_one_and_two_steps_ahead(monkeypatch):
    """On the shipped 8-token pair and the smoke preset's held-out worlds: four rows (1 and 2
    steps ahead, each with the real history and with the newest frame repeated), on the same
    windows, every accuracy a percentage."""
    monkeypatch.setitem(diagnose.PRESETS, "full", diagnose.PRESETS["smoke"])
    models = diagnose.simdata.repo_root() / "onnx" / "models"
    lines = []
    diagnose.history_use(models, models / "world_model_8tok.pt", log=lines.append)
    rows = [re.fullmatch(r"(\d) \| (.+) \| ([0-9.]+) % \| ([0-9.]+) % \| (\d+)", s) for s in lines[2:]]
    assert all(rows) and len(rows) == 4, lines
    assert [(r[1], r[2]) for r in rows] == [("1", "real"), ("1", "newest frame repeated"),
                                            ("2", "real"), ("2", "newest frame repeated")]
    assert rows[0][5] == rows[1][5] and rows[2][5] == rows[3][5] and int(rows[0][5]) > 0
    for r in rows:
        assert 0 <= float(r[3]) <= float(r[4]) <= 100, r[0]


def test_goal_use_scores_plain_and_goal_conditioned_models_on_the_same_windows(monkeypatch, tmp_path):
    """On the shipped 8-token pair, a tiny untrained goal-conditioned model beside it, and the
    smoke preset's held-out worlds with goal views: a row per model and horizon, the same
    windows for both, the plain model's copy-the-goal columns equal to the goal model's."""
    from plan8_models.world_model import WorldModel, WorldModelConfig

    monkeypatch.setitem(diagnose.PRESETS, "full", diagnose.PRESETS["smoke"])
    models = diagnose.simdata.repo_root() / "onnx" / "models"
    cfg = WorldModelConfig(d=8, depth=1, heads=2, jump_steps=8, goal_in_history=True)
    torch.save({"config": cfg.__dict__, "state_dict": WorldModel(cfg).state_dict()}, tmp_path / "goal.pt")
    lines = []
    diagnose.goal_use(models / "encoder_8tok.onnx", [models / "world_model_8tok.pt", tmp_path / "goal.pt"],
                      goal_view_steps=6, log=lines.append)
    num = r"([0-9.]+|nan)"
    rows = [re.fullmatch(rf"(\d) \| (.+) \(([a-z ]+)\) \| {num} / {num} \| {num} / {num} \| ([-+][0-9.]+) "
                         rf"\| ([-0-9.]+) \| (\d+) \((\d+)\)", s) for s in lines[2:]]
    assert all(rows) and len(rows) == 4, lines
    assert [(r[1], r[3]) for r in rows] == [("2", "plain"), ("2", "goal in history"),
                                            ("8", "plain"), ("8", "goal in history")]
    for a, b in ((rows[0].groups(), rows[1].groups()), (rows[2].groups(), rows[3].groups())):
        # copy the goal (near / far) and the windows (all, near) are the data's, not the model's
        assert a[5:7] == b[5:7] and a[9:11] == b[9:11] and int(a[9]) > 0, (a, b)
