"""The tokenizer's training-loss options: the FSQ-margin term and unrounded training."""

import torch

from plan8_models import fsq
from plan8_models.tokenizer import Tokenizer, TokenizerConfig

CFG = TokenizerConfig(d=32, depth=1, heads=2, resampler_depth=1, tokens=8, dec_d=32, dec_depth=1, idm_hidden=32)


def _batch(B=4):
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, B, CFG.grid ** 2, CFG.d, generator=g)
    imgs = torch.randint(0, 256, (2, B, 64, 64, 3), generator=g, dtype=torch.uint8)
    return feats[0], feats[1], imgs[0], imgs[1], torch.randn(B, 3, generator=g)


def test_the_margin_term_is_the_mean_squared_distance_of_the_bounded_latents_from_their_levels():
    torch.manual_seed(0)
    tok = Tokenizer(CFG)
    fa, fb, ia, ib, act = _batch()
    base, rec, idm = tok.loss(fa, fb, ia, ib, act, 1.0)
    with_margin, rec2, idm2 = tok.loss(fa, fb, ia, ib, act, 1.0, margin_weight=3.0)
    b = fsq.bound(tok.encoder.resampler(torch.cat([fa, fb])), CFG.levels)
    expected = ((b - torch.round(b)) ** 2).mean()
    assert 0 < expected.item() <= 0.25
    assert torch.equal(rec, rec2) and torch.equal(idm, idm2)
    assert torch.allclose(with_margin - base, 3.0 * expected, rtol=1e-5, atol=1e-7)


def test_gradient_steps_on_the_margin_term_move_the_latents_towards_their_levels():
    torch.manual_seed(0)
    tok = Tokenizer(CFG)
    fa, fb, ia, ib, act = _batch()
    feats = torch.cat([fa, fb])

    def off():
        with torch.no_grad():
            b = fsq.bound(tok.encoder.resampler(feats), CFG.levels)
            return (b - torch.round(b)).abs().mean().item()

    before = off()
    opt = torch.optim.SGD(tok.encoder.resampler.parameters(), lr=0.5)
    for _ in range(20):
        total, rec, idm = tok.loss(fa, fb, ia, ib, act, 0.0, margin_weight=100.0)
        opt.zero_grad()
        (total - rec).backward()  # the margin term alone (idm weight 0)
        opt.step()
    assert off() < 0.7 * before, (before, off())


def test_unrounded_training_feeds_the_heads_off_grid_codes():
    torch.manual_seed(0)
    tok = Tokenizer(CFG)
    fa, fb, ia, ib, act = _batch()
    seen = []
    hook = tok.decoder.register_forward_pre_hook(lambda m, a: seen.append(a[0].detach()))
    tok.loss(fa, fb, ia, ib, act, 1.0, rounding=False)
    tok.loss(fa, fb, ia, ib, act, 1.0)
    hook.remove()
    half = torch.tensor([L // 2 for L in CFG.levels], dtype=torch.float32)
    unrounded, rounded = (c * half for c in seen)
    assert torch.equal(rounded, torch.round(rounded))
    assert (unrounded - torch.round(unrounded)).abs().max() > 0.1
    assert unrounded.abs().max() <= half.max()


def test_the_dynamics_term_is_the_mse_of_the_predicted_next_codes_and_reaches_both_frames():
    from plan8_models.tokenizer import ForwardDynamicsHead
    torch.manual_seed(0)
    tok = Tokenizer(CFG)
    dyn = ForwardDynamicsHead(CFG.tokens, len(CFG.levels), 32)
    fa, fb, ia, ib, act = _batch()
    base, rec, idm = tok.loss(fa, fb, ia, ib, act, 1.0)
    aux = {}
    total, rec2, idm2 = tok.loss(fa, fb, ia, ib, act, 1.0, dynamics=dyn, dynamics_weight=7.0, aux=aux)
    codes = fsq.quantize(tok.encoder.resampler(torch.cat([fa, fb])), CFG.levels)
    expected = ((dyn(codes[:4], act) - codes[4:]) ** 2).mean()
    assert torch.equal(rec, rec2) and torch.equal(idm, idm2)
    assert expected.item() > 0
    assert torch.allclose(aux["dynamics"], expected, rtol=1e-6)
    assert torch.allclose(total - base, 7.0 * expected, rtol=1e-5, atol=1e-7)
    # The term's gradient reaches the resampler through frame a's codes and frame b's.
    fa.requires_grad_(True)
    fb.requires_grad_(True)
    tok.loss(fa, fb, ia, ib, act, 0.0, dynamics=dyn, dynamics_weight=1.0, aux=aux)
    aux["dynamics"].backward()
    assert fa.grad.abs().sum() > 0 and fb.grad.abs().sum() > 0
    # Weight 0 (the default) leaves the loss as it was and fills nothing.
    aux = {}
    same, _, _ = tok.loss(fa, fb, ia, ib, act, 1.0, dynamics=dyn, dynamics_weight=0.0, aux=aux)
    assert torch.equal(same, base) and not aux


def test_the_relative_pose_term_asks_for_each_members_pose_from_its_anchor_and_back():
    import numpy as np

    from plan8_models.goal_locator import loss_fn, relative_pose
    from plan8_models.train_tokenizer import relative_pose_loss
    rng = np.random.default_rng(0)
    poses = rng.uniform(-3, 3, (2, 3, 3)).astype(np.float32)   # 2 groups: an anchor and 2 members
    codes = torch.zeros(2, 3, CFG.tokens, len(CFG.levels))
    codes[:, :, 0, :3] = torch.from_numpy(poses)             # the codes carry the poses exactly

    def oracle(a, b):   # reads the poses back out of the codes: the perfect head
        rel = torch.from_numpy(relative_pose(a[:, 0, :3].numpy(), b[:, 0, :3].numpy()))
        return torch.cat([rel[:, :2], rel[:, 2:].cos(), rel[:, 2:].sin()], 1)

    assert relative_pose_loss(oracle, codes, poses).item() < 1e-6
    # A head that always says "here": the locator's loss on anchor->member and member->anchor.
    here = relative_pose_loss(lambda a, b: torch.tensor([[0.0, 0, 1, 0]]).expand(len(a), 4), codes, poses)
    anchor, member = np.repeat(poses[:, 0], 2, 0), poses[:, 1:].reshape(-1, 3)
    target = torch.from_numpy(np.concatenate([relative_pose(anchor, member), relative_pose(member, anchor)]))
    assert here.item() > 0.1
    assert torch.allclose(here, loss_fn(torch.tensor([[0.0, 0, 1, 0]]).expand(8, 4), target))
