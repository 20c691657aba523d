"""Diagnostics of the shipped models, for the shortfalls their cards report (not part of the
pipeline; each runs in minutes on the 2-core machine):

  python -m plan8_models.diagnose idm-bound          # IDM probe on the frozen backbone's
                                                     # patch features: the R^2 the
                                                     # tokens could reach at most
  python -m plan8_models.diagnose idm-bound --train-fractions 0.25,0.5,1   # and its growth
                                                     # with the training data
  python -m plan8_models.diagnose idm-bound --train-mode-mix cruise=45,turn=20,stop=5,strafe=25,reverse=5
  python -m plan8_models.diagnose idm-bottleneck --dims 48,96,256 [--pool flat,attention]
                                                     # the same through a learned code of K
                                                     # numbers per frame (8 tokens = 48)
  python -m plan8_models.diagnose int8-sensitivity   # per-MatMul int8 cost in same tokens
  python -m plan8_models.diagnose int8-sensitivity --model world-model [--keep-f32 head,ada]
  python -m plan8_models.diagnose int8-margins       # where the shipped int8 files disagree
                                                     # with f32: by FSQ-boundary distance
                                                     # (encoder), by confidence (world model)
  python -m plan8_models.diagnose resampler --backbone RUN/backbone_mae.pt --steps 2000 \
      [--idm-weight 1] [--train-mode-mix ...] [--margin W] [--no-rounding]
                                                    # retrain the tokens' resampler, probe
                                                    # them, quantise it to int8
  python -m plan8_models.diagnose ranking [--encoders A.onnx,B.onnx]
                                                    # how well each encoder's latent L1 (and
                                                    # raw pixels) ranks frames by pose distance
  python -m plan8_models.diagnose history-use [--world-model RUN/world_model_8tok.pt]
                                                    # how much the world model's predictions
                                                    # use the frames before the newest one
  python -m plan8_models.diagnose goal-use --world-model A.pt,B.pt [--goal-view-steps 12]
                                                    # how (goal-conditioned) world models
                                                    # predict against goal views: error near
                                                    # and far from the goal, cost bias

All read the shipped ONNX files (default onnx/models) and the simulator datasets of the
full preset (made on first use, training seeds only for training, held-out for scores).
"""

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import data as simdata
from . import export, fsq
from .pipeline import (PRESETS, activation_matmuls, argmax_agreement, ort_session, quantize_encoder, run_encoder,
                       run_wm, wm_config, wm_eval_inputs)
from .probe import idm_probe, idm_probe_codes, r2
from .schedule import cosine_lr
from .tokenizer import Backbone, TokenizerConfig
from .train_tokenizer import TokenizerTrainConfig, encode, latents_to_ids, train_resampler
from .world_model import argmax_ids


def backbone_output(enc_path):
    """The encoder graph with the frozen backbone's patch tokens as its output."""
    m = onnx.load(str(enc_path))
    first = next(n for n in m.graph.node if n.name.startswith("/resampler/"))
    feats = next(i for i in first.input if i.startswith("/backbone/"))
    del m.graph.output[:]
    m.graph.output.append(onnx.helper.make_tensor_value_info(feats, onnx.TensorProto.FLOAT, None))
    return m, feats


def features(enc_path, frames, batch=256):
    m, name = backbone_output(enc_path)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "backbone.onnx"
        onnx.save(m, str(p))
        s = ort_session(p)
        return np.concatenate([s.run([name], {"image": frames[i:i + batch]})[0].astype(np.float16)
                               for i in range(0, len(frames), batch)])


def _dims(r2s):
    """R^2 per action dim as "dx / dy / dyaw" with three decimals."""
    return " / ".join(f"{v:.3f}" for v in r2s)


def idm_bound(models, steps, fractions=(1.0,), mode_mix=None, log=print):
    """The IDM probe of the cards, but from the backbone's 64 patch tokens (each projected to
    16 dims, a learned map) instead of the N FSQ tokens: no bottleneck, same data split. With
    `fractions` below 1, also trained on the pairs of only the first part of the training
    worlds: how the bound grows with data (strafing pairs are ~10 % of each part). With
    `mode_mix`, the training worlds are recorded with that explorer mix (e.g. more strafing);
    the held-out worlds keep the default mix, so the scores stay comparable."""
    pre = PRESETS["full"]
    train_spec = replace(pre.train, mode_mix=mode_mix)
    tr = simdata.load(simdata.make_dataset(train_spec))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    t0 = time.time()
    ftr, fho = features(models / "encoder_8tok.onnx", tr.frames), features(models / "encoder_8tok.onnx", ho.frames)
    log(f"backbone features {ftr.shape} in {time.time() - t0:.0f} s")
    p_all, p_te = tr.windows(2), ho.windows(2)
    for frac in fractions:
        p_tr = p_all[p_all < int(frac * len(tr.frames))]  # trajectories are stored world by world
        held, train = _probe_features(ftr, fho, tr, ho, p_tr, p_te, steps)
        strafe = float((np.abs(tr.actions[p_tr, 1]) > 1e-6).sum())
        log(f"IDM R^2 from backbone features, {len(p_tr)} training pairs ({strafe:.0f} strafing): held-out "
            f"dx/dy/dyaw {_dims(held)} mean {held.mean():.3f}; training pairs {_dims(train)}")


class PatchCode(nn.Module):
    """The bound's per-frame code: each of the P patch tokens projected to 16 dims, flattened
    (P x 16 numbers; the patch order keeps where each feature was)."""

    def __init__(self, d, patches):
        super().__init__()
        self.proj = nn.Linear(d, 16)
        self.width = patches * 16

    def forward(self, f):
        return self.proj(f).flatten(1)


class Bottleneck(nn.Module):
    """A per-frame code of `dims` bounded numbers (tanh, as FSQ bounds its latents) learned on
    the patch tokens. "flat": the bound's code, then a Linear to `dims`. "attention": dims/6
    learned queries, one cross-attention over the patch tokens and an MLP, 6 numbers each: the
    resampler's shape, without rounding."""

    def __init__(self, d, patches, dims, pool):
        super().__init__()
        self.pool, self.width = pool, dims
        if pool == "flat":
            self.code = nn.Sequential(PatchCode(d, patches), nn.Linear(patches * 16, dims))
        else:
            if dims % 6:
                raise ValueError(f"attention pooling makes 6 numbers per query: {dims} is not a multiple of 6")
            self.queries = nn.Parameter(torch.randn(1, dims // 6, d) * 0.02)
            self.attn = nn.MultiheadAttention(d, 4, batch_first=True)
            self.mlp = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 2 * d), nn.GELU(), nn.Linear(2 * d, d))
            self.out = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 6))

    def forward(self, f):
        if self.pool == "flat":
            return torch.tanh(self.code(f))
        q = self.queries.expand(len(f), -1, -1)
        x = self.attn(q, f, f, need_weights=False)[0] + q
        return torch.tanh(self.out(x + self.mlp(x))).flatten(1)


def _probe_features(ftr, fho, tr, ho, p_tr, p_te, steps, make_code=None):
    """Trains a per-frame code (`make_code()`, built after seeding; default the bound's
    PatchCode) jointly with an IDM head of the cards' shape on the training pairs; returns R^2
    per action dim on the held-out pairs and on (up to 8,192) training pairs."""
    a = tr.actions[p_tr]
    mean, std = a.mean(0), a.std(0) + 1e-6
    y = torch.from_numpy((a - mean) / std).float()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    code = PatchCode(ftr.shape[-1], ftr.shape[1]) if make_code is None else make_code()
    head = nn.Sequential(nn.Linear(2 * code.width, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(),
                         nn.Linear(256, 3))
    opt = torch.optim.AdamW(list(code.parameters()) + list(head.parameters()), lr=1e-3, weight_decay=1e-4)

    def net(f, i):
        x, z = (torch.from_numpy(f[j]).float() for j in (i, i + 1))
        return head(torch.cat([code(x), code(z)], 1))

    for step in range(steps):
        cosine_lr(opt, 1e-3, step, steps)
        j = rng.integers(0, len(p_tr), 256)
        loss = F.mse_loss(net(ftr, p_tr[j]), y[j])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = np.concatenate([net(fho, p_te[k:k + 1024]).numpy() for k in range(0, len(p_te), 1024)])
        sub = p_tr[:8192]
        pred_tr = np.concatenate([net(ftr, sub[k:k + 1024]).numpy() for k in range(0, len(sub), 1024)])
    return r2(pred * std + mean, ho.actions[p_te]), r2(pred_tr * std + mean, tr.actions[sub])


def idm_bottleneck(models, steps, dims, pools=("flat",), mode_mix=None, log=print):
    """The IDM probe through a learned per-frame code of K bounded continuous numbers on the
    frozen backbone's patch features, code and head trained for the IDM alone (no
    reconstruction, no FSQ rounding). What a frame of K numbers learned this way carries;
    8 FSQ tokens are 48 numbers, 16 tokens 96. `mode_mix` as in `idm_bound` (training worlds
    only; the held-out worlds keep the default mix)."""
    pre = PRESETS["full"]
    tr = simdata.load(simdata.make_dataset(replace(pre.train, mode_mix=mode_mix)))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    t0 = time.time()
    ftr, fho = features(models / "encoder_8tok.onnx", tr.frames), features(models / "encoder_8tok.onnx", ho.frames)
    log(f"backbone features {ftr.shape} in {time.time() - t0:.0f} s")
    for pool, k in ((pool, k) for pool in pools for k in dims):
        if pool == "attention" and k % 6:
            log(f"attention code of {k} numbers skipped: not a whole number of 6-number tokens")
            continue
        t0 = time.time()
        held, train = _probe_features(ftr, fho, tr, ho, tr.windows(2), ho.windows(2), steps,
                                      lambda: Bottleneck(ftr.shape[-1], ftr.shape[1], k, pool))
        log(f"IDM R^2 through a learned {pool} code of {k} numbers per frame (training mix {mode_mix or 'default'}): "
            f"held-out dx/dy/dyaw "
            f"{_dims(held)} mean {held.mean():.3f}; training pairs {_dims(train)} "
            f"mean {train.mean():.3f} ({time.time() - t0:.0f} s)")


def _quantize_one(f32, calib, name, out):
    """`f32` with only the MatMul `name` in int8, as the pipeline quantises (static,
    QOperator, per-tensor, MinMax)."""
    export.quantize_int8(f32, out, calib, exclude=[n for n in export.matmul_nodes(f32) if n != name])
    return out


def int8_sensitivity(models, tokens, model="encoder", keep_f32=(), log=print):
    """Agreement with f32 when exactly one weight MatMul is int8, calibrated as the pipeline
    does. Encoder: same tokens on every 10th held-out frame (256 calibration frames). World
    model: same greedy token (all 6 argmaxes) on 960 held-out MaskGIT-like windows (512
    calibration windows from the first 50 training worlds)."""
    pre = PRESETS["full"]
    tr = simdata.load(simdata.make_dataset(pre.train))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    enc = models / f"encoder_{tokens}tok.onnx"
    f32 = enc if model == "encoder" else models / f"world_model_{tokens}tok.onnx"
    rng = np.random.default_rng(0)
    if model == "encoder":
        test = ho.frames[::10]
        ref = latents_to_ids(run_encoder(f32, test))
        calib = [{"image": tr.frames[rng.integers(0, len(tr.frames), 32)]} for _ in range(8)]
        score = lambda p: (latents_to_ids(run_encoder(p, test)) == ref).mean()  # noqa: E731
        what = "same tokens"
    else:
        wcfg = wm_config(models / f"world_model_{tokens}tok.pt")
        n = int(tr.start[100])  # the first 50 worlds x 2 trajectories
        sub = simdata.Trajectories(tr.frames[:n], tr.poses[:n], tr.actions[:n], tr.start[:100], tr.length[:100])
        ev = wm_eval_inputs(latents_to_ids(run_encoder(enc, ho.frames)), ho, wcfg, 960, seed=2)
        ci = wm_eval_inputs(latents_to_ids(run_encoder(enc, sub.frames)), sub, wcfg, 512, seed=1)
        calib = [{"history": ci[0][i:i + 64], "action": ci[1][i:i + 64], "targets": ci[2][i:i + 64]}
                 for i in range(0, len(ci[0]), 64)]
        ref = run_wm(f32, *ev[:3])
        score = lambda p: argmax_agreement(ref, run_wm(p, *ev[:3]), wcfg, ev[3])[0]  # noqa: E731
        what = "same greedy tokens"
    act = activation_matmuls(f32)
    weights = [n for n in export.matmul_nodes(f32) if n not in act]
    with tempfile.TemporaryDirectory() as d:
        if keep_f32:  # every weight MatMul in int8 but those whose names contain a pattern
            keep = [n for n in weights if any(k in n for k in keep_f32)]
            p = Path(d) / "most.onnx"
            export.quantize_int8(f32, p, calib, exclude=act + keep)
            log(f"{100 * score(p):6.2f} % {what} with {len(weights) - len(keep)} of {len(weights)} weight MatMuls "
                f"in int8 ({len(keep)} kept f32: {', '.join(keep_f32)})")
            return
        for name in weights:
            p = _quantize_one(f32, calib, name, Path(d) / "one.onnx")
            log(f"{100 * score(p):6.2f} % {what} with only {name} in int8")


def _binned(log, what, key, same, edges):
    """One line per bin of `key`: its share of the items and the int8 agreement inside it."""
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (key >= lo) & (key < hi)
        agree = f"{100 * same[inside].mean():5.1f} %" if inside.any() else "    -  "
        log(f"  {what} in [{lo:.2f}, {hi:.2f}): {100 * inside.mean():5.1f} % of them, int8 agrees on {agree}")


def int8_margins(models, tokens, log=print):
    """Where the shipped int8 files disagree with f32, binned by how close the f32 answer is to
    changing. Encoder: held-out tokens by the f32 latents' smallest distance to an FSQ boundary
    (0.5 - |b - round(b)| over the 6 dims, in level units). World model: masked positions of the
    cards' 960 held-out MaskGIT-like windows by the f32 model's probability of its greedy token
    (the product of the 6 per-dimension maxima of the factorized head's softmaxes)."""
    ho = simdata.load(simdata.make_dataset(PRESETS["full"].heldout))
    enc, enc8 = models / f"encoder_{tokens}tok.onnx", models / f"encoder_{tokens}tok_int8.onnx"
    z32 = run_encoder(enc, ho.frames)
    ids32, ids8 = latents_to_ids(z32), latents_to_ids(run_encoder(enc8, ho.frames))
    b = fsq.bound(torch.from_numpy(z32)).numpy()
    gap = (0.5 - np.abs(b - np.round(b))).min(-1)
    same = ids32 == ids8
    log(f"encoder, {same.size} held-out tokens: int8 same token {100 * same.mean():.1f} %; "
        f"by the f32 latents' distance to the nearest FSQ boundary:")
    _binned(log, "distance", gap.ravel(), same.ravel(), [0, 0.01, 0.02, 0.05, 0.1, 0.5001])
    wm = models / f"world_model_{tokens}tok.onnx"
    wcfg = wm_config(models / f"world_model_{tokens}tok.pt")
    if wcfg.head != "factorized":
        log("world model: not a factorized head; skipped")
        return
    ev = wm_eval_inputs(ids32, ho, wcfg, 960, seed=2)
    l32, l8 = run_wm(wm, *ev[:3]), run_wm(models / f"world_model_{tokens}tok_int8.onnx", *ev[:3])
    cut = np.cumsum(wcfg.levels)[:-1]
    p_token = np.prod([torch.softmax(torch.from_numpy(p), -1).amax(-1).numpy() for p in np.split(l32, cut, -1)], 0)
    same = (argmax_ids(torch.from_numpy(l32), wcfg) == argmax_ids(torch.from_numpy(l8), wcfg)).numpy()
    mask = ev[3]
    log(f"world model, {int(mask.sum())} masked positions: int8 same greedy token {100 * same[mask].mean():.1f} %; "
        f"by the f32 model's probability of its greedy token:")
    _binned(log, "probability", p_token[mask], same[mask], [0, 0.1, 0.25, 0.5, 0.75, 1.0001])


def resampler(backbone, steps, idm_weight, mode_mix=None, margin=0.0, rounding=True, log=print):
    """Trains an 8-token resampler as the pipeline does (`train_resampler`, same seed and
    batch) on the frozen MAE backbone `backbone` (the `backbone_mae.pt` a pipeline run leaves
    in its --out folder; it is not shipped) with `steps` and `idm_weight`, optionally on
    training worlds recorded with `mode_mix`, with the FSQ-margin loss `margin`, or without
    rounding (`rounding` False). Scores its tokens with the cards' IDM probe on the
    default-mix held-out worlds (and, without rounding, its unrounded latents too), and
    quantises its encoder with the shipped int8 recipe: same tokens as f32 on the held-out
    frames."""
    pre = PRESETS["full"]
    tr = simdata.load(simdata.make_dataset(replace(pre.train, mode_mix=mode_mix)))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    cfg = replace(TokenizerConfig(**pre.tok_cfg), tokens=8)
    bb = Backbone(cfg)
    bb.load_state_dict(torch.load(str(backbone), map_location="cpu"))
    tc = TokenizerTrainConfig(steps=steps, batch=64, idm_weight=idm_weight, margin_weight=margin,
                              rounding=rounding, log_every=500)
    tok, _ = train_resampler(cfg, tc, bb, tr, log)
    lat_tr, lat_ho = encode(tok.encoder, tr.frames), encode(tok.encoder, ho.frames)
    ids_tr, ids_ho = latents_to_ids(lat_tr), latents_to_ids(lat_ho)
    what = (f"{steps} steps, IDM weight {idm_weight}, margin weight {margin}, "
            f"{'rounded' if rounding else 'unrounded'} in training, training mix {mode_mix or 'default'}")
    r = idm_probe(ids_tr, tr, ids_ho, ho, steps=pre.probe_steps)
    log(f"IDM R^2 from the 8 tokens of a resampler of {what}: dx {r['idm_r2_dx']:.3f} dy {r['idm_r2_dy']:.3f} "
        f"dyaw {r['idm_r2_dyaw']:.3f} mean {r['idm_r2_mean']:.3f}")
    if not rounding:
        half = fsq.half_width(fsq.LEVELS, torch.zeros(1))
        unrounded = lambda z: (fsq.bound(torch.from_numpy(z)) / half).numpy()  # noqa: E731
        r = idm_probe_codes(unrounded(lat_tr), tr, unrounded(lat_ho), ho, steps=pre.probe_steps)
        log(f"IDM R^2 from its unrounded latents: dx {r['idm_r2_dx']:.3f} dy {r['idm_r2_dy']:.3f} "
            f"dyaw {r['idm_r2_dyaw']:.3f} mean {r['idm_r2_mean']:.3f}")
    b = fsq.bound(torch.from_numpy(lat_ho)).numpy()
    off = np.abs(b - np.round(b))
    with tempfile.TemporaryDirectory() as d:
        f32, i8 = Path(d) / "encoder.onnx", Path(d) / "encoder_int8.onnx"
        export.export_encoder(tok.encoder, f32, 8, cfg.levels)
        quantize_encoder(f32, i8, tr)
        same = float((latents_to_ids(run_encoder(i8, ho.frames)) == latents_to_ids(run_encoder(f32, ho.frames))).mean())
    log(f"int8 encoder (shipped recipe): {100 * same:.1f} % same tokens as f32 on {len(ho.frames)} held-out frames; "
        f"bounded latents lie {off.mean():.3f} from their level on average, {100 * (off > 0.4).mean():.1f} % "
        f"within 0.1 of a boundary; {len(np.unique(ids_ho))} distinct held-out tokens")


def history_use(models, world_model, log=print):
    """Greedy whole-token and digit accuracy 1 and 2 steps ahead (the closed loop's horizon) on
    the held-out worlds, with each window's real history and with its history replaced by copies
    of the newest frame (what the closed loop gives at an episode's start, where the robot stood
    still): the difference is what the world model takes from the older frames."""
    from .train_world_model import jump_windows
    from .world_model import WorldModel, WorldModelConfig
    ck = torch.load(str(world_model), map_location="cpu", weights_only=False)
    cfg = WorldModelConfig(**ck["config"])
    if cfg.goal_in_history:
        raise SystemExit(f"{world_model}: a goal-conditioned world model (its oldest history slot is the "
                         "goal's); history-use measures plain histories")
    wm = WorldModel(cfg).eval()
    wm.load_state_dict(ck["state_dict"])
    enc = Path(models) / f"encoder_{cfg.tokens}tok.onnx"
    ho = simdata.load(simdata.make_dataset(PRESETS["full"].heldout))
    ids = latents_to_ids(run_encoder(str(enc), ho.frames), cfg.levels)
    log(f"world model {world_model} on the tokens of {enc}, held-out worlds")
    log("steps ahead | history | whole tokens | digits | windows")
    for ahead in (1, 2):
        hist, act, tgt = jump_windows(ids, ho, cfg.history, ahead)
        static = np.repeat(hist[:, -1:], cfg.history, axis=1)
        for name, h in (("real", hist), ("newest frame repeated", static)):
            pred = []
            with torch.inference_mode():
                for i in range(0, len(tgt), 1024):
                    hb = torch.from_numpy(np.ascontiguousarray(h[i:i + 1024]))
                    t = torch.full((len(hb), cfg.tokens), cfg.mask_id)
                    pred.append(argmax_ids(wm(hb, torch.from_numpy(act[i:i + 1024]), t), cfg).numpy())
            pred = np.concatenate(pred)
            digits = (fsq.indices_to_digits(pred) == fsq.indices_to_digits(tgt)).mean()
            log(f"{ahead} | {name} | {100 * (pred == tgt).mean():.2f} % | {100 * digits:.2f} % | {len(tgt)}")


def ranking(encoders, log=print):
    """The planning-cost proxy (plan8_models.metric.ranking_report) on the held-out worlds of the
    full preset: raw pixels, then each encoder's latent L1 on its FSQ codes."""
    from . import metric
    ho = simdata.load(simdata.make_dataset(PRESETS["full"].heldout))
    log("| cost | Spearman with pose distance | pose distance of the cost's first choice (m) | nearest (m) | distinct tokens |")
    log("|---|---|---|---|---|")

    def row(name, rep, distinct=""):
        log(f"| {name} | {rep['spearman']:.3f} | {rep['picked_pose_distance']:.3f} | "
            f"{rep['nearest_pose_distance']:.3f} | {distinct} |")
    row("pixels (mean abs. RGB)", metric.ranking_report(ho, metric.pixel_costs(ho.frames)))
    for path in encoders:
        lat = run_encoder(path, ho.frames)
        codes = fsq.quantize(torch.from_numpy(lat)).numpy()
        row(f"`{Path(path).parent.name}/{Path(path).name}` latent L1", metric.ranking_report(ho, metric.code_costs(codes)),
            len(np.unique(latents_to_ids(lat))))
    log(f"(held-out worlds {PRESETS['full'].heldout.seed_start}..{PRESETS['full'].heldout.seed_end}; an anchor every 4 "
        "frames of every trajectory, against the frames at most 16 steps away in its trajectory; "
        "pose distance ||dp|| + 0.5 m/rad |dyaw|)")


def goal_use(encoder, world_models, goal_view_steps=12, log=print):
    """How world models (.pt checkpoints on `encoder`'s tokens; plain or goal-conditioned) predict
    the frame 2 and 8 steps ahead on the held-out worlds against each window's goal view (the
    view an explorer of its own reached 1..`goal_view_steps` steps from the newest history
    frame, plan8-sim dataset --goal-view-steps): the greedy frame's L1 to the truth in FSQ digits
    per token, on the windows whose goal view lies within the closed loop's success tolerance of
    the target pose (0.5 m, 0.35 rad) and on the others, beside copying the goal; then its
    latent cost against the goal minus the true frame's (below 0: optimistic) and the Spearman
    of the two over the windows. A goal-conditioned model gets the goal view in its oldest
    slot, as it trained and as the planner gives it."""
    from .metric import _spearman
    from .planner import latent_l1
    from .train_world_model import jump_windows
    from .world_model import WorldModel, WorldModelConfig
    ho = simdata.load(simdata.make_dataset(replace(PRESETS["full"].heldout, goal_view_steps=goal_view_steps)))
    models = []
    for path in world_models:
        ck = torch.load(str(path), map_location="cpu", weights_only=False)
        cfg = WorldModelConfig(**{**ck["config"], "levels": tuple(ck["config"]["levels"])})
        wm = WorldModel(cfg).eval()
        wm.load_state_dict(ck["state_dict"])
        models.append((Path(path), wm))
    levels = models[0][1].cfg.levels
    if any(wm.cfg.levels != levels or wm.cfg.history != models[0][1].cfg.history for _, wm in models):
        raise SystemExit("goal-use: the world models must share their FSQ levels and history length")
    ids = latents_to_ids(run_encoder(str(encoder), ho.frames), levels)
    goal_ids = latents_to_ids(run_encoder(str(encoder), ho.goal_frames), levels)
    digits = lambda t: fsq.indices_to_digits(t, levels)  # noqa: E731
    cost = lambda a, b: latent_l1(a, b, levels)  # noqa: E731
    dist = lambda a, b: np.abs(digits(a) - digits(b)).sum(-1).mean(-1)  # noqa: E731
    log(f"world models on the tokens of {encoder}; held-out worlds, goal views 1..{goal_view_steps} steps away")
    log("steps ahead | world model | L1 to the truth (digits per token): goal near / far | copy the goal: near / far "
        "| cost minus the true frame's | Spearman with the true cost | windows (near)")
    tau = models[0][1].cfg.history
    for ahead in (2, 8):
        f = ho.windows(tau + ahead)
        newest = f + tau - 1
        goal, truth = goal_ids[newest], ids[newest + ahead]
        tp, gp = ho.poses[newest + ahead], ho.goal_poses[newest]
        dyaw = np.abs((tp[:, 2] - gp[:, 2] + np.pi) % (2 * np.pi) - np.pi)
        near = (np.linalg.norm(tp[:, :2] - gp[:, :2], axis=1) <= 0.5) & (dyaw <= 0.35)
        true_cost = cost(truth, goal)
        for path, wm in models:
            hist, act, tgt = jump_windows(ids, ho, tau, ahead, goal_ids if wm.cfg.goal_in_history else None)
            pred = []
            with torch.inference_mode():
                for i in range(0, len(tgt), 1024):
                    t = torch.full((len(hist[i:i + 1024]), wm.cfg.tokens), wm.cfg.mask_id)
                    pred.append(argmax_ids(wm(torch.from_numpy(hist[i:i + 1024]),
                                              torch.from_numpy(act[i:i + 1024]), t), wm.cfg).numpy())
            pred = np.concatenate(pred)
            err, copy = dist(pred, tgt), dist(goal, tgt)
            pc = cost(pred, goal)
            kind = "goal in history" if wm.cfg.goal_in_history else "plain"
            log(f"{ahead} | {path.parent.name}/{path.name} ({kind}) | {err[near].mean():.2f} / {err[~near].mean():.2f} "
                f"| {copy[near].mean():.2f} / {copy[~near].mean():.2f} | {(pc - true_cost).mean():+.3f} "
                f"| {_spearman(pc, true_cost):.3f} | {len(tgt)} ({int(near.sum())})")


def main(argv=None):
    ap = argparse.ArgumentParser(description="diagnostics of the shipped models' shortfalls")
    ap.add_argument("what", choices=["idm-bound", "idm-bottleneck", "int8-sensitivity", "int8-margins",
                                     "resampler", "ranking", "history-use", "goal-use"])
    ap.add_argument("--encoders", help="ranking: comma-separated encoder ONNX files (default: the shipped 8- and "
                    "16-token f32 encoders)")
    ap.add_argument("--models", default=str(simdata.repo_root() / "onnx" / "models"))
    ap.add_argument("--world-model", help="history-use: the world model's .pt checkpoint; goal-use: comma-separated "
                    "checkpoints, plain or goal-conditioned (default: world_model_8tok.pt in --models)")
    ap.add_argument("--goal-view-steps", type=int, default=12,
                    help="goal-use: the goal views' explorers drive 1..K steps (default 12, as train_world_model "
                    "--goal-view 12)")
    ap.add_argument("--tokens", type=int, default=8, choices=[8, 16],
                    help="int8-sensitivity, int8-margins: tokens per frame")
    ap.add_argument("--model", default="encoder", choices=["encoder", "world-model"],
                    help="int8-sensitivity: which model to scan")
    ap.add_argument("--keep-f32", help="int8-sensitivity: instead of one layer at a time, quantise every weight "
                    "MatMul except those whose names contain one of these comma-separated patterns, e.g. head,ada")
    ap.add_argument("--steps", type=int, default=3000,
                    help="idm-bound, idm-bottleneck: probe training steps; resampler: its steps")
    ap.add_argument("--idm-weight", type=float, default=1.0, help="resampler: weight of the auxiliary IDM loss")
    ap.add_argument("--margin", type=float, default=0.0,
                    help="resampler: weight of the loss pulling bounded latents to their FSQ levels (int8 robustness)")
    ap.add_argument("--no-rounding", action="store_true",
                    help="resampler: train on unrounded latents (what the resampler carries without the quantiser)")
    ap.add_argument("--backbone", help="resampler: the backbone_mae.pt of a pipeline run (its --out folder)")
    ap.add_argument("--train-mode-mix",
                    help="idm-bound, idm-bottleneck, resampler: record the training worlds with this explorer mix "
                    "(plan8-sim dataset --mode-mix), e.g. cruise=45,turn=20,stop=5,strafe=25,reverse=5")
    ap.add_argument("--dims", default="48,96,256",
                    help="idm-bottleneck: comma-separated code sizes in numbers per frame (8 tokens = 48)")
    ap.add_argument("--pool", default="flat",
                    help="idm-bottleneck: how the code is pooled from the patch tokens, flat or attention "
                    "(6 numbers per learned query) or both, comma-separated")
    ap.add_argument("--train-fractions", default="1",
                    help="idm-bound: comma-separated shares of the training worlds to probe with, e.g. 0.25,0.5,1")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    ort.set_default_logger_severity(3)
    log = lambda s: print(s, flush=True)  # noqa: E731
    if args.what == "idm-bound":
        fractions = [float(f) for f in args.train_fractions.split(",")]
        if not all(0 < f <= 1 for f in fractions):
            raise SystemExit(f"--train-fractions: each share must lie in (0, 1], got {args.train_fractions}")
        idm_bound(Path(args.models), args.steps, fractions, args.train_mode_mix, log)
    elif args.what == "idm-bottleneck":
        dims = [int(k) for k in args.dims.split(",") if k.strip().isdigit()]
        pools = args.pool.split(",")
        if len(dims) != len(args.dims.split(",")) or not all(k > 0 for k in dims):
            raise SystemExit(f"--dims: comma-separated positive sizes, got {args.dims}")
        if not pools or not set(pools) <= {"flat", "attention"}:
            raise SystemExit(f"--pool: flat, attention or flat,attention, got {args.pool}")
        if pools == ["attention"] and any(k % 6 for k in dims):
            raise SystemExit(f"--dims: attention pooling makes 6 numbers per query, got {args.dims}")
        idm_bottleneck(Path(args.models), args.steps, dims, pools, args.train_mode_mix, log)
    elif args.what == "resampler":
        if not args.backbone or not Path(args.backbone).is_file():
            raise SystemExit("resampler: --backbone must name the backbone_mae.pt of a pipeline run "
                             "(python -m plan8_models.pipeline --preset full --out DIR leaves it in DIR)")
        resampler(Path(args.backbone), args.steps, args.idm_weight, args.train_mode_mix, args.margin,
                  not args.no_rounding, log)
    elif args.what == "ranking":
        encs = (args.encoders.split(",") if args.encoders else
                [str(Path(args.models) / f"encoder_{n}tok.onnx") for n in (8, 16)])
        missing = [e for e in encs if not Path(e).is_file()]
        if missing:
            raise SystemExit(f"ranking: no such encoder file: {', '.join(missing)}")
        ranking(encs, log)
    elif args.what == "history-use":
        pt = Path(args.world_model or Path(args.models) / "world_model_8tok.pt")
        if not pt.is_file():
            raise SystemExit(f"history-use: no such world-model checkpoint: {pt}")
        history_use(Path(args.models), pt, log)
    elif args.what == "goal-use":
        pts = [Path(p) for p in (args.world_model or str(Path(args.models) / "world_model_8tok.pt")).split(",")]
        missing = [str(p) for p in pts if not p.is_file()]
        if missing:
            raise SystemExit(f"goal-use: no such world-model checkpoint: {', '.join(missing)}")
        if not 1 <= args.goal_view_steps <= 1000:
            raise SystemExit(f"goal-use: --goal-view-steps must be in 1..=1000, got {args.goal_view_steps}")
        enc = Path(args.models) / f"encoder_{args.tokens}tok.onnx"
        if not enc.is_file():
            raise SystemExit(f"goal-use: no such encoder: {enc} (--models and --tokens name it)")
        goal_use(enc, pts, args.goal_view_steps, log)
    elif args.what == "int8-margins":
        int8_margins(Path(args.models), args.tokens, log)
    else:
        keep = [k for k in (args.keep_f32 or "").split(",") if k]
        int8_sensitivity(Path(args.models), args.tokens, args.model, keep, log)


if __name__ == "__main__":
    main()
