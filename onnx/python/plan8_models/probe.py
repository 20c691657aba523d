"""Inverse-dynamics probe: a small MLP from the FSQ codes of two consecutive frames to the
action between them, trained on training-world pairs and scored (R^2) on held-out worlds.
It measures how much pose/motion information the frozen tokens carry."""

import numpy as np
import torch
import torch.nn.functional as F

from . import fsq
from .schedule import cosine_lr
from .tokenizer import IDMHead


def r2(pred, true):
    ss_res = ((pred - true) ** 2).sum(0)
    ss_tot = ((true - true.mean(0)) ** 2).sum(0)
    return np.where(ss_tot > 0, 1 - ss_res / np.maximum(ss_tot, 1e-30), np.nan)


def idm_probe(train_ids, train_data, test_ids, test_data, steps=3000, batch=256, hidden=256, seed=0):
    """ids: token ids [F,N] aligned with data.frames. Returns R^2 per (dx, dy, dyaw) and mean."""
    return idm_probe_codes(fsq.indices_to_codes(train_ids), train_data, fsq.indices_to_codes(test_ids), test_data,
                           steps, batch, hidden, seed)


def idm_probe_codes(train_codes, train_data, test_codes, test_data, steps=3000, batch=256, hidden=256, seed=0):
    """The probe on codes [F,N,6] in [-1,1] (normalised FSQ codes, or unrounded bounded
    latents / (L//2) for a diagnostic) aligned with data.frames."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    codes_tr = torch.from_numpy(np.asarray(train_codes, np.float32))
    codes_te = torch.from_numpy(np.asarray(test_codes, np.float32))
    p_tr, p_te = train_data.windows(2), test_data.windows(2)
    a_tr = train_data.actions[p_tr]
    mean, std = a_tr.mean(0), a_tr.std(0) + 1e-6
    y_tr = torch.from_numpy((a_tr - mean) / std).float()
    N, D = codes_tr.shape[1:]
    net = IDMHead(N, D, hidden)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    for step in range(steps):
        cosine_lr(opt, 1e-3, step, steps)
        j = rng.integers(0, len(p_tr), batch)
        i = torch.from_numpy(p_tr[j])
        loss = F.mse_loss(net(codes_tr[i], codes_tr[i + 1]), y_tr[j])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        i = torch.from_numpy(p_te)
        pred = net(codes_te[i], codes_te[i + 1]).numpy() * std + mean
    per = r2(pred, test_data.actions[p_te])
    return {"idm_r2_dx": float(per[0]), "idm_r2_dy": float(per[1]), "idm_r2_dyaw": float(per[2]),
            "idm_r2_mean": float(np.nanmean(per)), "idm_probe_train_pairs": int(len(p_tr)),
            "idm_probe_test_pairs": int(len(p_te))}
