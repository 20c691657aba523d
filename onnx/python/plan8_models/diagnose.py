"""Diagnostics of the shipped models, for the shortfalls their cards report (not part of the
pipeline; each runs in minutes on the 2-core machine):

  python -m plan8_models.diagnose idm-bound          # IDM probe on the frozen backbone's
                                                     # patch features: the R^2 the
                                                     # tokens could reach at most
  python -m plan8_models.diagnose idm-bound --train-fractions 0.25,0.5,1   # and its growth
                                                     # with the training data
  python -m plan8_models.diagnose idm-bound --train-mode-mix cruise=45,turn=20,stop=5,strafe=25,reverse=5
  python -m plan8_models.diagnose int8-sensitivity   # per-MatMul int8 cost in same tokens
  python -m plan8_models.diagnose int8-sensitivity --model world-model [--keep-f32 head,ada]
  python -m plan8_models.diagnose resampler --backbone RUN/backbone_mae.pt --steps 2000 \
      [--idm-weight 1] [--train-mode-mix ...]       # retrain the tokens' resampler, probe them

Both read the shipped ONNX files (default onnx/models) and the simulator datasets of the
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
from . import export
from .pipeline import (PRESETS, activation_matmuls, argmax_agreement, ort_session, run_encoder, run_wm,
                       wm_eval_inputs)
from .probe import r2
from .train_tokenizer import latents_to_ids
from .world_model import WorldModelConfig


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
            f"dx/dy/dyaw {held.round(3).tolist()} mean {held.mean():.3f}; training pairs {train.round(3).tolist()}")


def _probe_features(ftr, fho, tr, ho, p_tr, p_te, steps):
    a = tr.actions[p_tr]
    mean, std = a.mean(0), a.std(0) + 1e-6
    y = torch.from_numpy((a - mean) / std).float()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    proj = nn.Linear(ftr.shape[-1], 16)
    head = nn.Sequential(nn.Linear(2 * ftr.shape[1] * 16, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(),
                         nn.Linear(256, 3))
    opt = torch.optim.AdamW(list(proj.parameters()) + list(head.parameters()), lr=1e-3, weight_decay=1e-4)

    def net(f, i):
        x, z = (torch.from_numpy(f[j]).float() for j in (i, i + 1))
        return head(torch.cat([proj(x).flatten(1), proj(z).flatten(1)], 1))

    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = 1e-3 * 0.5 * (1 + np.cos(np.pi * step / steps))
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
        wcfg = WorldModelConfig(**torch.load(str(models / f"world_model_{tokens}tok.pt"), map_location="cpu",
                                             weights_only=False)["config"])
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


def resampler(backbone, steps, idm_weight, mode_mix=None, log=print):
    """Trains an 8-token resampler as the pipeline does (`train_resampler`, same seed and
    batch) on the frozen MAE backbone `backbone` (the `backbone_mae.pt` a pipeline run leaves
    in its --out folder; it is not shipped) with `steps` and `idm_weight`, optionally on
    training worlds recorded with `mode_mix`, and scores its tokens with the cards' IDM probe
    on the default-mix held-out worlds."""
    from .tokenizer import Backbone, TokenizerConfig
    from .probe import idm_probe
    from .train_tokenizer import TokenizerTrainConfig, encode, train_resampler
    pre = PRESETS["full"]
    tr = simdata.load(simdata.make_dataset(replace(pre.train, mode_mix=mode_mix)))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    cfg = replace(TokenizerConfig(**pre.tok_cfg), tokens=8)
    bb = Backbone(cfg)
    bb.load_state_dict(torch.load(str(backbone), map_location="cpu"))
    tc = TokenizerTrainConfig(steps=steps, batch=64, idm_weight=idm_weight, log_every=500)
    tok, _ = train_resampler(cfg, tc, bb, tr, log)
    ids_tr, ids_ho = latents_to_ids(encode(tok.encoder, tr.frames)), latents_to_ids(encode(tok.encoder, ho.frames))
    r = idm_probe(ids_tr, tr, ids_ho, ho, steps=pre.probe_steps)
    log(f"IDM R^2 from the 8 tokens of a resampler of {steps} steps, IDM weight {idm_weight}, training mix "
        f"{mode_mix or 'default'}: dx {r['idm_r2_dx']:.3f} dy {r['idm_r2_dy']:.3f} dyaw {r['idm_r2_dyaw']:.3f} "
        f"mean {r['idm_r2_mean']:.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description="diagnostics of the shipped models' shortfalls")
    ap.add_argument("what", choices=["idm-bound", "int8-sensitivity", "resampler"])
    ap.add_argument("--models", default=str(simdata.repo_root() / "onnx" / "models"))
    ap.add_argument("--tokens", type=int, default=8, choices=[8, 16], help="int8-sensitivity: tokens per frame")
    ap.add_argument("--model", default="encoder", choices=["encoder", "world-model"],
                    help="int8-sensitivity: which model to scan")
    ap.add_argument("--keep-f32", help="int8-sensitivity: instead of one layer at a time, quantise every weight "
                    "MatMul except those whose names contain one of these comma-separated patterns, e.g. head,ada")
    ap.add_argument("--steps", type=int, default=3000, help="idm-bound: probe training steps; resampler: its steps")
    ap.add_argument("--idm-weight", type=float, default=1.0, help="resampler: weight of the auxiliary IDM loss")
    ap.add_argument("--backbone", help="resampler: the backbone_mae.pt of a pipeline run (its --out folder)")
    ap.add_argument("--train-mode-mix", help="idm-bound, resampler: record the training worlds with this explorer mix "
                    "(plan8-sim dataset --mode-mix), e.g. cruise=45,turn=20,stop=5,strafe=25,reverse=5")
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
    elif args.what == "resampler":
        if not args.backbone or not Path(args.backbone).is_file():
            raise SystemExit("resampler: --backbone must name the backbone_mae.pt of a pipeline run "
                             "(python -m plan8_models.pipeline --preset full --out DIR leaves it in DIR)")
        resampler(Path(args.backbone), args.steps, args.idm_weight, args.train_mode_mix, log)
    else:
        keep = [k for k in (args.keep_f32 or "").split(",") if k]
        int8_sensitivity(Path(args.models), args.tokens, args.model, keep, log)


if __name__ == "__main__":
    main()
