"""Trains the tokenizer in two stages on simulator frames (training seeds only):
1. MAE pretraining of the ViT backbone (pixel-normalised masked-patch loss);
2. backbone frozen; resampler + FSQ trained through a pixel decoder (reconstruction MSE from the
   N quantised tokens) plus an auxiliary inverse-dynamics loss (codes of frames t, t+1 -> the
   action between them), which pushes pose information into the tokens.
"""

import time
from dataclasses import dataclass

import numpy as np
import torch

from . import fsq
from .tokenizer import MAE, Tokenizer, TokenizerConfig


@dataclass
class TokenizerTrainConfig:
    mae_steps: int = 2000
    mae_batch: int = 64
    mae_lr: float = 1.5e-3
    steps: int = 3000
    batch: int = 64       # frame pairs per step
    lr: float = 1e-3
    idm_weight: float = 1.0
    margin_weight: float = 0.0   # pull the bounded latents to their FSQ levels (int8 robustness); 0 = off
    rounding: bool = True        # False: train on unrounded latents (diagnose resampler --no-rounding)
    seed: int = 0
    log_every: int = 100


def _cosine_lr(opt, base, step, total, warmup):
    lr = base * min(1.0, (step + 1) / warmup) * 0.5 * (1 + np.cos(np.pi * min(1.0, step / total)))
    for g in opt.param_groups:
        g["lr"] = lr


def pretrain_backbone(cfg: TokenizerConfig, tc: TokenizerTrainConfig, frames, log=print):
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    mae = MAE(cfg)
    opt = torch.optim.AdamW(mae.parameters(), lr=tc.mae_lr, betas=(0.9, 0.95), weight_decay=0.05)
    t0 = time.time()
    for step in range(tc.mae_steps):
        _cosine_lr(opt, tc.mae_lr, step, tc.mae_steps, max(1, tc.mae_steps // 20))
        idx = rng.integers(0, len(frames), tc.mae_batch)
        loss = mae(torch.from_numpy(frames[idx]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % tc.log_every == 0 or step == tc.mae_steps - 1:
            log(f"  mae step {step:5d}/{tc.mae_steps} loss {loss.item():.4f} ({time.time() - t0:.0f} s)")
    return mae.backbone, {"mae_final_loss": float(loss.item()), "mae_wall_s": time.time() - t0}


@torch.no_grad()
def backbone_features(backbone, frames, batch=256):
    backbone.eval()
    out = np.empty((len(frames), backbone.cfg.grid ** 2, backbone.cfg.d), np.float16)
    for i in range(0, len(frames), batch):
        out[i:i + batch] = backbone(torch.from_numpy(frames[i:i + batch])).numpy()
    return out


def train_resampler(cfg: TokenizerConfig, tc: TokenizerTrainConfig, backbone, data, log=print):
    """data: a data.Trajectories of training frames. Returns the Tokenizer and its stats."""
    torch.manual_seed(tc.seed + 1)
    rng = np.random.default_rng(tc.seed + 1)
    tok = Tokenizer(cfg)
    tok.encoder.backbone.load_state_dict(backbone.state_dict())
    tok.encoder.backbone.requires_grad_(False)
    t0 = time.time()
    feats = backbone_features(tok.encoder.backbone, data.frames)
    log(f"  backbone features of {len(feats)} frames in {time.time() - t0:.0f} s")
    pairs = data.windows(2)
    a_mean, a_std = data.actions[pairs].mean(0), data.actions[pairs].std(0) + 1e-6
    params = [p for p in tok.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=(0.9, 0.95), weight_decay=0.01)
    for step in range(tc.steps):
        _cosine_lr(opt, tc.lr, step, tc.steps, max(1, tc.steps // 20))
        i = pairs[rng.integers(0, len(pairs), tc.batch)]
        act = torch.from_numpy((data.actions[i] - a_mean) / a_std).float()
        loss, rec, idm = tok.loss(torch.from_numpy(feats[i]), torch.from_numpy(feats[i + 1]),
                                  torch.from_numpy(data.frames[i]), torch.from_numpy(data.frames[i + 1]),
                                  act, tc.idm_weight, tc.margin_weight, tc.rounding)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % tc.log_every == 0 or step == tc.steps - 1:
            log(f"  tokenizer step {step:5d}/{tc.steps} recon {rec.item():.4f} idm {idm.item():.3f} "
                f"({time.time() - t0:.0f} s)")
    tok.eval()
    return tok, {"recon_mse_train": float(rec.item()), "idm_aux_train": float(idm.item()),
                 "tokenizer_wall_s": time.time() - t0}


@torch.no_grad()
def encode(encoder, frames, batch=256):
    """uint8 frames [F,H,W,3] -> latents [F,N,6] float32 (the exported graph's output)."""
    encoder.eval()
    return np.concatenate([encoder(torch.from_numpy(frames[i:i + batch])).numpy()
                           for i in range(0, len(frames), batch)])


def latents_to_ids(latents, levels=fsq.LEVELS):
    return fsq.latents_to_indices(torch.from_numpy(latents), levels).numpy()
