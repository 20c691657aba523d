"""The world model's MaskGIT loss and its change weighting (train_world_model --change-weight)."""
import torch
import torch.nn.functional as F

from plan8_models import fsq
from plan8_models.world_model import WorldModel, WorldModelConfig

CFG = WorldModelConfig(d=16, depth=1, heads=2)


def _batch(B=6):
    g = torch.Generator().manual_seed(0)
    size = fsq.codebook_size(CFG.levels)
    hist = torch.randint(0, size, (B, CFG.history, CFG.tokens), generator=g)
    tgt = torch.randint(0, size, (B, CFG.tokens), generator=g)
    # Half the targets repeat the newest history frame's token: no digit of theirs changed.
    tgt[:, ::2] = hist[:, -1, ::2]
    masked = torch.rand(B, CFG.tokens, generator=g) < 0.7
    masked[:, 0] = True
    return hist, torch.randn(B, 3, generator=g), tgt, masked


def _per_digit_ce(wm, hist, act, tgt, masked):
    logits = wm(hist, act, torch.where(masked, CFG.mask_id, tgt))
    digits = fsq.indices_to_digits(tgt, CFG.levels)
    parts = logits.split(list(CFG.levels), dim=-1)
    return torch.stack([F.cross_entropy(p.flatten(0, 1), digits[..., i].flatten(), reduction="none")
                        .view(tgt.shape) for i, p in enumerate(parts)], -1)


def test_change_weight_1_is_the_plain_loss_bit_for_bit():
    torch.manual_seed(0)
    wm = WorldModel(CFG)
    hist, act, tgt, masked = _batch()
    plain = wm.loss(hist, act, tgt, masked)
    assert torch.equal(plain, wm.loss(hist, act, tgt, masked, last=hist[:, -1], change_weight=1.0))
    ce = _per_digit_ce(wm, hist, act, tgt, masked)
    m = masked.float()
    assert torch.allclose(plain, (ce.sum(-1) * m).sum() / m.sum(), rtol=1e-6)


def test_change_weight_weighs_the_digits_that_differ_from_the_newest_history_frame():
    torch.manual_seed(0)
    wm = WorldModel(CFG)
    hist, act, tgt, masked = _batch()
    w = 5.0
    got = wm.loss(hist, act, tgt, masked, last=hist[:, -1], change_weight=w)
    ce = _per_digit_ce(wm, hist, act, tgt, masked)
    changed = fsq.indices_to_digits(tgt, CFG.levels) != fsq.indices_to_digits(hist[:, -1], CFG.levels)
    assert changed.any() and (~changed).any()
    wt = torch.where(changed, w, 1.0) * masked.float()[..., None]
    expected = len(CFG.levels) * (ce * wt).sum() / wt.sum()
    assert torch.allclose(got, expected, rtol=1e-6)
    # Unchanged targets only: every weight is 1, so the weighted loss is the plain one.
    same = tgt.clone()
    same[:] = hist[:, -1]
    assert torch.allclose(wm.loss(hist, act, same, masked, last=hist[:, -1], change_weight=w),
                          wm.loss(hist, act, same, masked), rtol=1e-6)


def test_the_ordinal_term_adds_each_digits_expected_l1_distance_in_code_units():
    torch.manual_seed(0)
    wm = WorldModel(CFG)
    hist, act, tgt, masked = _batch()
    plain = wm.loss(hist, act, tgt, masked)
    assert torch.equal(plain, wm.loss(hist, act, tgt, masked, ordinal_weight=0.0))
    logits = wm(hist, act, torch.where(masked, CFG.mask_id, tgt))
    digits = fsq.indices_to_digits(tgt, CFG.levels)
    expected_l1 = 0
    for i, part in enumerate(logits.split(list(CFG.levels), dim=-1)):
        L = CFG.levels[i]
        dist = (torch.arange(L) - digits[..., i, None]).abs() * (2.0 / (L - 1))
        expected_l1 = expected_l1 + (part.softmax(-1) * dist).sum(-1)
    m = masked.float()
    want = plain + 0.5 * (expected_l1 * m).sum() / m.sum()
    assert torch.allclose(wm.loss(hist, act, tgt, masked, ordinal_weight=0.5), want, rtol=1e-5)
