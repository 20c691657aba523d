"""The model cards (plan8_models.cards): templates filled from a metrics dict, with missing
metrics named, and links to docs/models.md sections that exist."""

import re
from pathlib import Path

import pytest

from plan8_models import cards
from plan8_models.pipeline import PRESETS
from plan8_models.world_model import WorldModelConfig

ROOT = Path(__file__).resolve().parents[3]
N = 8


def _metrics():
    """A small made-up metrics dict with every key the two cards read; wall times and rates
    chosen so that their formatted values are easy to find in the text."""
    acc = {f"acc_dim{i}": 0.5 + i / 100 for i in range(6)} | {f"copy_acc_dim{i}": 0.4 for i in range(6)}
    return {
        "host": "testhost, 2 threads", "tokenizer_id": "00ff00ff00ff00ff", "params_backbone": 1234567,
        "params_resampler": 7654, "encoder_mflop": 12.34, "train_frames": 4321, "heldout_frames": 321,
        "mae_wall_s": 11.0, "tokenizer_wall_s": 22.0, "total_wall_s": 600.0,
        "tok_cfg": {"d": 96, "depth": 3, "heads": 4, "resampler_depth": 2},
        "idm_r2_mean": 0.5, "idm_r2_dx": 0.6, "idm_r2_dy": 0.1, "idm_r2_dyaw": 0.8, "recon_mse_heldout": 0.0123,
        "enc_int8_token_agreement": 0.9, "enc_int8_digit_agreement": [0.99] * 6, "enc_parity_max_abs": 1.5e-6,
        "idm_probe_train_pairs": 1000, "idm_probe_test_pairs": 200,
        "wm_params": 50823, "wm_gflop_240": 0.113, "wm_kflop_per_token": 59.0, "wm_ort_ms_f32": 18.0,
        "wm_ort_ms_int8": 20.3, "wm_train_windows": 60000, "wm_wall_s": 749.0,
        "wm_acc": acc | {"acc_token": 0.3, "copy_acc_token": 0.2, "windows": 7200},
        "wm_acc_hm20": acc | {"acc_token": 0.25},
        "wm_int8_argmax_agreement_masked": 0.76, "wm_int8_argmax_agreement_all": 0.8,
        "wm_int8_digit_agreement_masked": [0.96] * 6, "wm_parity_max_abs": 1.7e-5,
        "plan_ms_ort": 934.0, "plan_ms_torch": 1151.0,
    }


def _render(m):
    files_e, files_w = cards.card_files(N)
    cfg = WorldModelConfig(tokens=N, d=32, heads=2, depth=2)
    return (cards.card_encoder(N, PRESETS["smoke"], m, files_e),
            cards.card_wm(N, PRESETS["smoke"], m, files_w, cfg))


def test_cards_fill_every_field_from_the_metrics():
    enc, wm = _render(_metrics())
    for text in (enc, wm):
        assert "{" not in text and "}" not in text
    assert enc.startswith("# encoder_8tok — plan8 tokenizer, 8 FSQ tokens per 64x64 frame\n")
    assert "backbone 1,234,567 (frozen) + resampler 7,654" in enc and "width 96, 3 blocks, 4 heads" in enc
    assert "| int8 vs f32: same token | 90.00 % |" in enc and "(testhost, 2 threads of torch" in enc
    assert "10 min from the pipeline's start" in enc and "from 128 bits" in enc
    assert "**planning-cost ranking loss**" not in enc  # the smoke preset has no ranking loss
    assert "| accuracy, clean history | 50.0 / 51.0 / 52.0 / 53.0 / 54.0 / 55.0 % | 30.0 % |" in wm
    assert "7,200 windows" in wm and "d_model 32, 2 blocks, 2 heads" in wm
    # missed targets: the measured numbers in the card, what they were traced to in docs/models.md
    assert "- IDM probe R^2 0.500 < 0.8 (dx 0.600, dy 0.100, dyaw 0.800). " + cards.IDM_TRACED in enc
    assert enc.endswith(cards.INT8_TRACED + "\n") and cards.INT8_TRACED in wm


def test_a_ranking_loss_checkpoint_gets_its_paragraph():
    m = _metrics() | {"tokenizer_train_config": {"steps": 5, "batch": 3, "rank_weight": 0.5, "rank_k": 4}}
    enc, _ = _render(m)
    assert "(weight 0.5, `plan8_models.metric.rank_loss`)" in enc and "an anchor frame and 4 frames" in enc
    assert "resampler 5 x 3 frame pairs" in enc and "{" not in enc


@pytest.mark.parametrize("drop, named", [
    (("idm_r2_mean",), "encoder_8tok.md: the metrics have no 'idm_r2_mean'"),
    (("tok_cfg", "heads"), "encoder_8tok.md: the metrics have no 'tok_cfg' -> 'heads'"),
    (("wm_acc", "windows"), "world_model_8tok.md: the metrics have no 'wm_acc' -> 'windows'"),
    (("plan_ms_torch",), "world_model_8tok.md: the metrics have no 'plan_ms_torch'"),
])
def test_a_missing_metric_is_named(drop, named):
    m = _metrics()
    parent = m if len(drop) == 1 else m[drop[0]]
    del parent[drop[-1]]
    with pytest.raises(cards.CardError) as e:
        _render(m)
    assert str(e.value).startswith(named)


def _slug(heading):
    """GitHub's anchor of a markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_the_cards_link_to_sections_of_docs_models_md():
    anchors = {_slug(h) for h in re.findall(r"^#+ (.+)$", (ROOT / "docs" / "models.md").read_text(), re.M)}
    for link in (cards.IDM_TRACED, cards.INT8_TRACED):
        target = re.search(r"\]\(([^)#]+)#([^)]+)\)", link)
        # the cards ship in onnx/models/: their relative link resolves from there
        assert (ROOT / "onnx" / "models" / target.group(1)).resolve() == (ROOT / "docs" / "models.md").resolve()
        assert target.group(2) in anchors, link
