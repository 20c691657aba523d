"""Trains the world model on token sequences of the (frozen) tokenizer: windows of tau history
frames, the action from the newest history frame, and the next frame as the target.
MaskGIT objective (cosine mask ratio in (0,1]) and history masking (diffusion forcing)."""

import time
from dataclasses import dataclass

import numpy as np
import torch

from . import fsq
from .schedule import cosine_lr
from .world_model import WorldModel, WorldModelConfig, argmax_ids, cosine_target_mask, history_mask


@dataclass
class WorldModelTrainConfig:
    steps: int = 4000
    batch: int = 256
    lr: float = 2e-3
    history_mask_max: float = 0.5   # each history frame masks a ratio ~ U(0, this)
    seed: int = 0
    log_every: int = 200


def windows(ids, data, tau):
    """Returns (history [K,tau,N], action [K,3], target [K,N]) for every window in `data`."""
    f = data.windows(tau + 1)
    hist = np.stack([ids[f + k] for k in range(tau)], 1)
    return hist, data.actions[f + tau - 1], ids[f + tau]


def train(cfg: WorldModelConfig, tc: WorldModelTrainConfig, ids, data, log=print):
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    hist, act, tgt = (torch.from_numpy(x) for x in windows(ids, data, cfg.history))
    wm = WorldModel(cfg)
    opt = torch.optim.AdamW(wm.parameters(), lr=tc.lr, betas=(0.9, 0.95), weight_decay=0.01)
    t0 = time.time()
    warm = max(1, tc.steps // 20)
    for step in range(tc.steps):
        cosine_lr(opt, tc.lr, step, tc.steps, warm)
        j = torch.from_numpy(rng.integers(0, len(tgt), tc.batch))
        B = len(j)
        h = hist[j]
        h = torch.where(history_mask(B, cfg.history, cfg.tokens, tc.history_mask_max), cfg.mask_id, h)
        loss = wm.loss(h, act[j], tgt[j], cosine_target_mask(B, cfg.tokens))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(wm.parameters(), 1.0)
        opt.step()
        if step % tc.log_every == 0 or step == tc.steps - 1:
            log(f"  world model ({cfg.head}) step {step:5d}/{tc.steps} loss {loss.item():.3f} "
                f"({time.time() - t0:.0f} s)")
    wm.eval()
    return wm, {"wm_final_loss": float(loss.item()), "wm_wall_s": time.time() - t0,
                "wm_train_windows": int(len(tgt))}


@torch.no_grad()
def next_frame_accuracy(wm, ids, data, history_mask_ratio=0.0, seed=0, batch=1024):
    """Greedy one-shot prediction of the whole next frame (all targets masked) vs the truth:
    accuracy per FSQ dimension and per whole token, plus the copy-last-frame baseline."""
    cfg = wm.cfg
    hist, act, tgt = windows(ids, data, cfg.history)
    g = torch.Generator().manual_seed(seed)
    k = int(np.floor(history_mask_ratio * cfg.tokens))
    pred = []
    for i in range(0, len(tgt), batch):
        h = torch.from_numpy(hist[i:i + batch])
        if k:
            rank = torch.rand(h.shape, generator=g).argsort(-1).argsort(-1)
            h = torch.where(rank < k, cfg.mask_id, h)
        t = torch.full((len(h), cfg.tokens), cfg.mask_id)
        pred.append(argmax_ids(wm(h, torch.from_numpy(act[i:i + batch]), t), cfg).numpy())
    pred = np.concatenate(pred)
    d_pred, d_true = fsq.indices_to_digits(pred), fsq.indices_to_digits(tgt)
    d_copy = fsq.indices_to_digits(hist[:, -1])
    out = {f"acc_dim{i}": float((d_pred[..., i] == d_true[..., i]).mean()) for i in range(d_true.shape[-1])}
    out.update({f"copy_acc_dim{i}": float((d_copy[..., i] == d_true[..., i]).mean()) for i in range(d_true.shape[-1])})
    out["acc_token"] = float((pred == tgt).mean())
    out["copy_acc_token"] = float((hist[:, -1] == tgt).mean())
    out["windows"] = int(len(tgt))
    return out
