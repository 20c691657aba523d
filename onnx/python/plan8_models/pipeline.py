"""The end-to-end command: data -> tokenizer (MAE backbone, frozen; resampler + FSQ) -> world
model -> ONNX export -> int8 -> parity -> metrics, model cards, reconstruction PNGs, fixtures.

  python -m plan8_models.pipeline --preset smoke --out /tmp/x        (minutes; a test)
  python -m plan8_models.pipeline --preset full  --out onnx/models   (scripts/train-models.sh)

Every number in a model card comes from this file's run and is also in metrics_<N>tok.json; the
cards' text is rendered by cards.py from card_templates/.
"""

import argparse
import json
import platform
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from . import data as simdata
from . import export, fsq, planner
from .cards import CardError, card_files, write_cards
from .probe import idm_probe
from .tokenizer import TokenizerConfig
from .train_tokenizer import (TokenizerTrainConfig, encode, latents_to_ids, load_tokenizer, pretrain_backbone,
                              train_resampler)
from .train_world_model import WorldModelTrainConfig, next_frame_accuracy, train, windows
from .world_model import WorldModelConfig, argmax_ids, cosine_target_mask

# The first development world (unseen in training): held-out metrics use DEV, DEV + 1, ...
DEV = simdata.HELDOUT_SEEDS[0]


@dataclass
class Preset:
    name: str
    train: simdata.DataSpec
    heldout: simdata.DataSpec
    tok: TokenizerTrainConfig
    wm: WorldModelTrainConfig
    variants: tuple = (8,)
    joint_steps: int = 0          # >0: also train/export a joint-head world model (runtime's joint path)
    probe_steps: int = 3000
    wm_cfg: dict = field(default_factory=dict)
    tok_cfg: dict = field(default_factory=dict)


# The shipped world model's size: what keeps one NWM plan near 250 ms in tract on 2 cores
# (d64 / 4 heads took 850 ms; see the model card).
WM_SIZE = dict(d=32, heads=2, depth=2)

PRESETS = {
    "smoke": Preset("smoke", simdata.DataSpec(0, 8, 1, 40), simdata.DataSpec(DEV, DEV + 4, 1, 40),
                    TokenizerTrainConfig(mae_steps=30, mae_batch=32, steps=30, batch=32, log_every=10),
                    WorldModelTrainConfig(steps=30, batch=64, log_every=10),
                    variants=(8,), joint_steps=10, probe_steps=100,
                    tok_cfg=dict(d=64, depth=2, mae_d=64, mae_depth=1, dec_d=64, dec_depth=1, resampler_depth=1)),
    # The first cut shipped by the first models session (~40 min on 2 shared cores).
    "first-cut": Preset("first-cut", simdata.DataSpec(0, 300, 2, 64), simdata.DataSpec(DEV, DEV + 40, 2, 64),
                        TokenizerTrainConfig(mae_steps=1200, mae_batch=64, steps=1500, batch=64),
                        WorldModelTrainConfig(steps=2500, batch=256), variants=(8,), joint_steps=200,
                        probe_steps=2000, wm_cfg=WM_SIZE),
    # The shipped models' training (scripts/train-models.sh). Sized for ~2 h from the first cut's
    # rates on a busy machine (MAE ~0.4 s/step, resampler ~0.9 s/step); run on 2026-12-14 on
    # the 2-core machine, mostly idle, it took 45 min (MAE ~0.19 s/step, resampler ~0.26).
    "full": Preset("full", simdata.DataSpec(0, 500, 2, 64), simdata.DataSpec(DEV, DEV + 60, 2, 64),
                   TokenizerTrainConfig(mae_steps=2500, mae_batch=64, steps=2000, batch=64),
                   WorldModelTrainConfig(steps=4000, batch=256), variants=(8, 16), joint_steps=200,
                   probe_steps=3000, wm_cfg={**WM_SIZE, "jump_steps": 8}),
}


def ort_session(path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")  # shared 2-core machine
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def run_encoder(path, frames, batch=256):
    s = ort_session(path)
    return np.concatenate([s.run(["latents"], {"image": frames[i:i + batch]})[0] for i in range(0, len(frames), batch)])


def run_wm(path, hist, act, tgt, batch=240):
    s = ort_session(path)
    return np.concatenate([s.run(["logits"], {"history": hist[i:i + batch], "action": act[i:i + batch],
                                              "targets": tgt[i:i + batch]})[0] for i in range(0, len(tgt), batch)])


def save_recon_png(tok, frames, path):
    """Top row: held-out frames; bottom row: pixel-decoder reconstructions from the N tokens."""
    from PIL import Image
    with torch.no_grad():
        x = torch.from_numpy(frames)
        codes = fsq.quantize(tok.encoder(x), tok.cfg.levels)
        rec = (tok.decoder(codes).clamp(0, 1) * 255).round().byte().numpy()
    grid = np.concatenate([np.concatenate(list(frames), 1), np.concatenate(list(rec), 1)], 0)
    Image.fromarray(grid).resize((grid.shape[1] * 2, grid.shape[0] * 2), Image.NEAREST).save(path)
    return float(((rec.astype(np.float32) - frames) / 255.0).__pow__(2).mean())


def wm_eval_inputs(ids, d, cfg, n, seed):
    """n held-out windows with MaskGIT-like inputs: random cosine target masks, 20 % history mask."""
    hist, act, tgt = windows(ids, d, cfg.history)
    rng = np.random.default_rng(seed)
    j = rng.choice(len(tgt), size=min(n, len(tgt)), replace=False)
    g = torch.Generator().manual_seed(seed)
    m = cosine_target_mask(len(j), cfg.tokens, generator=g).numpy()
    k = int(0.2 * cfg.tokens)
    h = hist[j].copy()
    pos = rng.random(h.shape).argsort(-1)[..., :k]
    np.put_along_axis(h, pos, cfg.mask_id, -1)
    return h.astype(np.int64), act[j].astype(np.float32), np.where(m, cfg.mask_id, tgt[j]).astype(np.int64), m


def argmax_agreement(la, lb, cfg, mask):
    a = argmax_ids(torch.from_numpy(la), cfg).numpy()
    b = argmax_ids(torch.from_numpy(lb), cfg).numpy()
    return float((a == b)[mask].mean()), float((a == b).mean())


def joint_tiny(ids, d, ev, tok_id, levels, N, steps, out, fixtures, log=print):
    """A joint-head (64,000 logits) world model of smoke size (d=8, 1 block), trained a few
    steps: it exists so that the runtime's joint path has a real export to be tested on.
    Returns its ORT-vs-PyTorch max abs logit difference."""
    log(f"  joint-head world model (tiny, {steps} steps)")
    jcfg = WorldModelConfig(tokens=N, levels=levels, head="joint", d=8, depth=1, heads=2)
    jwm, _ = train(jcfg, WorldModelTrainConfig(steps=steps, batch=16, log_every=max(1, steps // 2)), ids, d, log)
    path = out / f"world_model_{N}tok_joint_tiny.onnx"
    export.export_world_model(jwm, path, tok_id)
    x = [v[:1] for v in ev[:3]]
    with torch.no_grad():
        ref = jwm(*(torch.from_numpy(v) for v in x)).numpy()
    got = run_wm(path, *x)
    if fixtures is not None:
        shutil.copy(path, fixtures / "world_model_joint_tiny.onnx")
        np.save(fixtures / "joint_logits_f32.npy", got)
    return float(np.abs(got - ref).max())


# Frames in the encoder fixtures: 32 x 8 = 256 tokens, so that the int8 parity test's 95 % is
# measured on more than the 32 tokens of 4 frames (where 2 flipped tokens already fail it).
ENCODER_FIXTURE_FRAMES = 32


def write_encoder_fixtures(folder, enc_f32, enc_i8, frames):
    folder.mkdir(parents=True, exist_ok=True)
    img = frames[:ENCODER_FIXTURE_FRAMES]
    np.save(folder / "encoder_image.npy", img)
    for tag, p in (("f32", enc_f32), ("int8", enc_i8)):
        lat = run_encoder(p, img)
        np.save(folder / f"encoder_latents_{tag}.npy", lat)
        np.save(folder / f"encoder_tokens_{tag}.npy", latents_to_ids(lat).astype(np.int64))


# World-model fixture rows: 32 x 8 tokens x 6 dims = 1,536 argmaxes for the int8 bar of 95 %
# (4 rows, 192 argmaxes, failed it by one with session 13's 12,000-step experiment: 182 / 192).
WM_FIXTURE_ROWS = 32


def write_fixtures(folder, enc_f32, enc_i8, wm_f32, wm_i8, frames, wm_inputs):
    write_encoder_fixtures(folder, enc_f32, enc_i8, frames)
    h, a, t = (x[:WM_FIXTURE_ROWS] for x in wm_inputs[:3])
    np.save(folder / "wm_history.npy", h)
    np.save(folder / "wm_action.npy", a)
    np.save(folder / "wm_targets.npy", t)
    for tag, p in (("f32", wm_f32), ("int8", wm_i8)):
        np.save(folder / f"wm_logits_{tag}.npy", run_wm(p, h, a, t))


def activation_matmuls(path):
    """MatMul nodes whose both inputs are activations (attention scores and mixing): left in
    f32, since tract runs them slower as QLinearMatMul and they carry the softmax's precision."""
    m = onnx.load(str(path))
    inits = {t.name for t in m.graph.initializer}
    return [n.name for n in m.graph.node if n.op_type == "MatMul" and not (set(n.input) & inits)]


def encoder_calibration(tr):
    """The int8 encoder's calibration batches: 8 x 32 training frames, drawn with seed 0."""
    rng = np.random.default_rng(0)
    return [{"image": tr.frames[rng.integers(0, len(tr.frames), 32)]} for _ in range(8)]


def quantize_encoder(enc_f32, enc_i8, tr):
    """The shipped int8 encoder recipe: static QOperator int8, calibrated on 8 batches of 32
    training frames. Left in f32: attention MatMuls, the patch embedding (first) and the
    projection to the 6 FSQ dims (last): measured on the first cut, token agreement 84.5 % ->
    90.2 % (per-channel weights gained ~2 points more but tract's support for per-axis
    QLinearMatMul is unproven)."""
    calib = encoder_calibration(tr)
    weights = [n for n in export.matmul_nodes(enc_f32) if n not in activation_matmuls(enc_f32)]
    export.quantize_int8(enc_f32, enc_i8, calib, exclude=activation_matmuls(enc_f32) + [weights[0], weights[-1]])


def quantize_and_check(N, m, out, tr, ho, ids_tr, ids_ho, wcfg, log=print):
    """int8 encoder and world model from the f32 exports, their agreement with f32 on held-out
    data, and onnxruntime call timings. Returns the held-out world-model evaluation inputs."""
    enc_f32, enc_i8 = out / f"encoder_{N}tok.onnx", out / f"encoder_{N}tok_int8.onnx"
    wm_f32, wm_i8 = out / f"world_model_{N}tok.onnx", out / f"world_model_{N}tok_int8.onnx"
    quantize_encoder(enc_f32, enc_i8, tr)
    ids_f32 = latents_to_ids(run_encoder(enc_f32, ho.frames))
    ids_i8 = latents_to_ids(run_encoder(enc_i8, ho.frames))
    m["enc_int8_token_agreement"] = float((ids_i8 == ids_f32).mean())
    m["enc_int8_digit_agreement"] = [float(v) for v in (fsq.indices_to_digits(ids_i8) == fsq.indices_to_digits(ids_f32)).mean((0, 1))]
    log(f"  int8 encoder token agreement {m['enc_int8_token_agreement']:.4f}")
    ci = wm_eval_inputs(ids_tr, tr, wcfg, 8 * 64, seed=1)
    export.quantize_int8(wm_f32, wm_i8, [{"history": ci[0][i:i + 64], "action": ci[1][i:i + 64],
                                         "targets": ci[2][i:i + 64]} for i in range(0, len(ci[0]), 64)],
                         exclude=activation_matmuls(wm_f32))
    ev = wm_eval_inputs(ids_ho, ho, wcfg, 960, seed=2)
    l32, l8 = run_wm(wm_f32, *ev[:3]), run_wm(wm_i8, *ev[:3])
    m["wm_int8_argmax_agreement_masked"], m["wm_int8_argmax_agreement_all"] = argmax_agreement(l32, l8, wcfg, ev[3])
    if wcfg.head == "factorized":
        cut = np.cumsum(wcfg.levels)[:-1]
        d32 = np.stack([p.argmax(-1) for p in np.split(l32, cut, -1)], -1)
        d8 = np.stack([p.argmax(-1) for p in np.split(l8, cut, -1)], -1)
        m["wm_int8_digit_agreement_masked"] = [float(v) for v in (d32 == d8)[ev[3]].mean(0)]
    log(f"  int8 world-model greedy-token agreement {m['wm_int8_argmax_agreement_masked']:.4f}")
    for tag, p in (("f32", wm_f32), ("int8", wm_i8)):
        sess = ort_session(p)
        feed = {"history": ev[0][:240], "action": ev[1][:240], "targets": ev[2][:240]}
        sess.run(None, feed)
        t0 = time.perf_counter()
        for _ in range(5):
            sess.run(None, feed)
        m[f"wm_ort_ms_{tag}"] = (time.perf_counter() - t0) / 5 * 1000
    return ev


def finish(preset, N, m, out, fixtures, tr, ho, ids_tr, ids_ho, wcfg, ev, log=print):
    """Planner latency, file sizes, model cards, fixtures, metrics json."""
    pc = planner.PlannerConfig(steps=4 if N <= 8 else 8)
    w = windows(ids_ho, ho, wcfg.history)
    goal = ids_ho[ho.windows(wcfg.history + 8)[0] + wcfg.history + 7]
    for tag, be in (("ort", planner.OrtBackend(out / f"world_model_{N}tok.onnx")),
                    ("torch", planner.TorchBackend(out / f"world_model_{N}tok.pt"))):
        t0 = time.perf_counter()
        planner.plan(be, w[0][0], goal, pc)
        m[f"plan_ms_{tag}"] = (time.perf_counter() - t0) * 1000
    log(f"  one plan: onnxruntime {m['plan_ms_ort']:.0f} ms, torch {m['plan_ms_torch']:.0f} ms")
    if fixtures is not None and N == preset.variants[0]:
        write_fixtures(fixtures, out / f"encoder_{N}tok.onnx", out / f"encoder_{N}tok_int8.onnx",
                       out / f"world_model_{N}tok.onnx", out / f"world_model_{N}tok_int8.onnx", ho.frames[::97], ev)
        m["fixtures"] = fixtures.name  # a folder name only: metrics must not name paths of the machine
    if (preset.joint_steps or fixtures is not None) and N == preset.variants[0]:
        m["joint_parity_max_abs"] = joint_tiny(ids_tr, tr, ev, m["tokenizer_id"], wcfg.levels, N,
                                               max(preset.joint_steps, 10), out, fixtures, log)
    m["file_bytes"] = {f: (out / f).stat().st_size for f in sum(card_files(N), [])}
    write_cards(preset, N, m, out, wcfg)
    (out / f"metrics_{N}tok.json").write_text(json.dumps(m, indent=1))


def run(preset: Preset, out: Path, fixtures: Path | None, log=print, tokenizers=None, variants=None):
    """The whole pipeline for `variants` (default: the preset's). `tokenizers` maps N to a
    checkpoint of `python -m plan8_models.train_tokenizer`: that N's MAE and resampler stages
    are taken from it instead of trained here."""
    tokenizers = tokenizers or {}
    variants = tuple(variants or preset.variants)
    torch.set_num_threads(2)
    out.mkdir(parents=True, exist_ok=True)
    host = f"{platform.machine()}, {torch.get_num_threads()} threads"
    t_all = time.time()
    log(f"[{preset.name}] data")
    tr = simdata.load(simdata.make_dataset(preset.train))
    ho = simdata.load(simdata.make_dataset(preset.heldout))
    log(f"  train {len(tr.frames)} frames, held-out {len(ho.frames)} frames")
    base_cfg = TokenizerConfig(**preset.tok_cfg)
    backbone, mae_stats = None, {}
    if any(N not in tokenizers for N in variants):
        log(f"[{preset.name}] MAE pretraining of the backbone")
        backbone, mae_stats = pretrain_backbone(base_cfg, preset.tok, tr.frames, log)
        torch.save(backbone.state_dict(), out / "backbone_mae.pt")  # staging only, for experiments
    summary = {}
    for N in variants:
        m = {"preset": preset.name, "host": host, **mae_stats, "train_frames": int(len(tr.frames)),
             "heldout_frames": int(len(ho.frames))}
        cfg = replace(base_cfg, tokens=N)
        m["tok_cfg"] = asdict(cfg)
        if N in tokenizers:
            log(f"[{preset.name}] tokenizer, {N} tokens, from {tokenizers[N]}")
            tok, st, prov, tcfg = load_tokenizer(tokenizers[N])
            if tok.cfg.tokens != N:
                raise SystemExit(f"{tokenizers[N]}: a {tok.cfg.tokens}-token tokenizer given for N={N}")
            cfg = tok.cfg
            m["tok_cfg"] = asdict(cfg)
            m["tokenizer_from"] = prov
            m["tokenizer_train_config"] = tcfg
        else:
            log(f"[{preset.name}] tokenizer, {N} tokens")
            tok, st = train_resampler(cfg, preset.tok, backbone, tr, log)
        m.update(st)
        m["params_backbone"] = sum(p.numel() for p in tok.encoder.backbone.parameters())
        m["params_resampler"] = sum(p.numel() for p in tok.encoder.resampler.parameters())
        enc_f32 = out / f"encoder_{N}tok.onnx"
        em = export.export_encoder(tok.encoder, enc_f32, N, cfg.levels)
        m["tokenizer_id"] = export.metadata(em)["plan8.tokenizer_id"]
        m["encoder_mflop"] = export.matmul_flops(em, 1) / 1e6
        log("  encoding frames")
        lat_tr, lat_ho = encode(tok.encoder, tr.frames), encode(tok.encoder, ho.frames)
        ids_tr, ids_ho = latents_to_ids(lat_tr), latents_to_ids(lat_ho)
        ort_f32 = run_encoder(enc_f32, ho.frames)
        m["enc_parity_max_abs"] = float(np.abs(ort_f32 - lat_ho).max())
        m["enc_f32_vs_torch_token_agreement"] = float((latents_to_ids(ort_f32) == ids_ho).mean())
        m["token_usage_heldout"] = int(len(np.unique(ids_ho)))
        log("  probing")
        m.update(idm_probe(ids_tr, tr, ids_ho, ho, steps=preset.probe_steps))
        log(f"  IDM R^2 {m['idm_r2_mean']:.3f} (dx {m['idm_r2_dx']:.3f} dy {m['idm_r2_dy']:.3f} dyaw {m['idm_r2_dyaw']:.3f})")
        sample = ho.frames[np.linspace(0, len(ho.frames) - 1, 8).astype(int)]
        save_recon_png(tok, sample, out / f"encoder_{N}tok_recon.png")
        with torch.no_grad():
            codes = fsq.quantize(tok.encoder(torch.from_numpy(ho.frames[:512])), cfg.levels)
            m["recon_mse_heldout"] = float(((tok.decoder(codes) - torch.from_numpy(ho.frames[:512]).float() / 255) ** 2).mean())

        ev, wcfg = world_model_stage(preset, N, m, out, tr, ho, ids_tr, ids_ho, cfg.levels, log)
        m["total_wall_s"] = time.time() - t_all
        finish(preset, N, m, out, fixtures, tr, ho, ids_tr, ids_ho, wcfg, ev, log)
        summary[N] = m
    log(f"[{preset.name}] done in {time.time() - t_all:.0f} s -> {out}")
    return summary


def world_model_stage(preset, N, m, out, tr, ho, ids_tr, ids_ho, levels, log=print, wm_cfg=None):
    """Trains, exports, saves and checks the N-token world model on the encoder's token ids:
    accuracy, int8 quantisation and agreement, torch-vs-onnxruntime parity. Fills `m`; returns
    the held-out evaluation inputs and the model config."""
    log(f"[{preset.name}] world model, {N} tokens")
    wcfg = WorldModelConfig(tokens=N, levels=levels, **(preset.wm_cfg if wm_cfg is None else wm_cfg))
    wm, st = train(wcfg, preset.wm, ids_tr, tr, log)
    m.update(st)
    m["wm_steps"] = preset.wm.steps
    m["wm_params"] = sum(p.numel() for p in wm.parameters())
    wm_f32 = out / f"world_model_{N}tok.onnx"
    wmm = export.export_world_model(wm, wm_f32, m["tokenizer_id"])
    m["wm_gflop_240"] = export.matmul_flops(wmm, 240) / 1e9
    m["wm_kflop_per_token"] = m["wm_gflop_240"] * 1e6 / (240 * N)
    torch.save({"config": asdict(wcfg), "state_dict": wm.state_dict(), "tokenizer_id": m["tokenizer_id"]},
               out / f"world_model_{N}tok.pt")
    m["wm_acc"] = next_frame_accuracy(wm, ids_ho, ho)
    m["wm_acc_hm20"] = next_frame_accuracy(wm, ids_ho, ho, history_mask_ratio=0.2)
    if wcfg.jump_steps:
        # A jump model also runs step by step (the NWM protocol): its one-step accuracy.
        m["wm_acc_1step"] = next_frame_accuracy(wm, ids_ho, ho, ahead=1)
    log("  accuracy per dim " + " ".join(f"{m['wm_acc'][f'acc_dim{i}']:.3f}" for i in range(6))
        + " (copy baseline " + " ".join(f"{m['wm_acc'][f'copy_acc_dim{i}']:.3f}" for i in range(6)) + ")")
    ev = quantize_and_check(N, m, out, tr, ho, ids_tr, ids_ho, wcfg, log)
    with torch.no_grad():
        lt = wm(*(torch.from_numpy(x) for x in ev[:3])).numpy()
    m["wm_parity_max_abs"] = float(np.abs(run_wm(wm_f32, *ev[:3]) - lt).max())
    return ev, wcfg


def retrain_world_model(preset: Preset, out: Path, fixtures: Path | None, log=print, wm_cfg=None):
    """Keeps the tokenizers in `out` and trains their world models anew (the preset's config,
    or `wm_cfg`), then redoes int8, checks, fixtures and cards: for a world-model change."""
    torch.set_num_threads(2)
    t_all = time.time()
    tr = simdata.load(simdata.make_dataset(preset.train))
    ho = simdata.load(simdata.make_dataset(preset.heldout))
    for N in preset.variants:
        m = json.loads((out / f"metrics_{N}tok.json").read_text())
        for k in [k for k in m if k.startswith(("wm_", "plan_ms", "joint_"))]:
            del m[k]
        enc = out / f"encoder_{N}tok.onnx"
        ids_tr, ids_ho = latents_to_ids(run_encoder(enc, tr.frames)), latents_to_ids(run_encoder(enc, ho.frames))
        log(f"[{preset.name}] world model only, {N} tokens")
        ev, wcfg = world_model_stage(preset, N, m, out, tr, ho, ids_tr, ids_ho, fsq.LEVELS, log, wm_cfg)
        m["world_model_retrained"] = f"world model retrained alone ({time.time() - t_all:.0f} s); tokenizer unchanged"
        finish(preset, N, m, out, fixtures, tr, ho, ids_tr, ids_ho, wcfg, ev, log)


def requantize(preset: Preset, out: Path, fixtures: Path | None, log=print):
    """Redo everything after training from the f32 exports in `out` (int8, agreement, timings,
    planner latency, fixtures, cards): for a change of quantisation without retraining."""
    torch.set_num_threads(2)
    tr = simdata.load(simdata.make_dataset(preset.train))
    ho = simdata.load(simdata.make_dataset(preset.heldout))
    for N in preset.variants:
        m = json.loads((out / f"metrics_{N}tok.json").read_text())
        wcfg = wm_config(out / f"world_model_{N}tok.pt")
        enc = out / f"encoder_{N}tok.onnx"
        ids_tr, ids_ho = latents_to_ids(run_encoder(enc, tr.frames)), latents_to_ids(run_encoder(enc, ho.frames))
        ev = quantize_and_check(N, m, out, tr, ho, ids_tr, ids_ho, wcfg, log)
        finish(preset, N, m, out, fixtures, tr, ho, ids_tr, ids_ho, wcfg, ev, log)


def wm_config(ckpt):
    """The `WorldModelConfig` saved in a world-model checkpoint (`world_model_<N>tok.pt`)."""
    return WorldModelConfig(**torch.load(str(ckpt), map_location="cpu", weights_only=False)["config"])


def rewrite_cards(preset, out, log=print):
    """The model cards of `out` again from its metrics json and world-model checkpoints; the
    same text `finish` writes, with no number measured anew."""
    for N in preset.variants:
        mpath, ckpt = out / f"metrics_{N}tok.json", out / f"world_model_{N}tok.pt"
        if not mpath.is_file() or not ckpt.is_file():
            raise SystemExit(f"--cards-only: {out} lacks {mpath.name} or {ckpt.name}; run the pipeline first")
        try:
            write_cards(preset, N, json.loads(mpath.read_text()), out, wm_config(ckpt))
        except CardError as e:
            raise SystemExit(f"--cards-only: {e}") from None
        log(f"  rewrote encoder_{N}tok.md and world_model_{N}tok.md from {mpath.name}")


def main(argv=None):
    ap = argparse.ArgumentParser(description="train, export, quantise and check plan8's models")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="full")
    ap.add_argument("--smoke", action="store_true", help="same as --preset smoke")
    ap.add_argument("--out", required=True, help="output folder (the smoke preset refuses onnx/models)")
    ap.add_argument("--fixtures", help="also write Rust parity fixtures here")
    ap.add_argument("--requantize", action="store_true",
                    help="no training: redo int8, checks, fixtures and cards from the f32 models in --out")
    ap.add_argument("--cards-only", action="store_true",
                    help="no training, no measuring: rewrite the model cards in --out from its metrics_<N>tok.json "
                    "(after a change to the cards' text)")
    ap.add_argument("--world-model-only", action="store_true",
                    help="no tokenizer training: train the world models anew on the encoders in --out")
    ap.add_argument("--wm-cfg", help="world-model config override, e.g. d=32,heads=2,depth=2")
    ap.add_argument("--wm-steps", type=int, help="world-model training steps (default: the preset's)")
    ap.add_argument("--variants", help="tokens per frame to train, comma-separated (default: the preset's, e.g. 8,16)")
    ap.add_argument("--tokenizer", action="append", default=[], metavar="N=CKPT",
                    help="take N's tokenizer from a `python -m plan8_models.train_tokenizer` checkpoint instead of "
                    "training it (no MAE stage when every variant has one); repeatable")
    args = ap.parse_args(argv)
    preset = PRESETS["smoke" if args.smoke else args.preset]
    if args.wm_steps is not None:
        if args.wm_steps < 1:
            raise SystemExit(f"--wm-steps {args.wm_steps}: expected at least 1")
        preset = replace(preset, wm=replace(preset.wm, steps=args.wm_steps))
    variants = tuple(int(v) for v in args.variants.split(",")) if args.variants else None
    if variants:
        preset = replace(preset, variants=variants)
    out = Path(args.out).resolve()
    if preset.name == "smoke" and out == (simdata.repo_root() / "onnx" / "models").resolve():
        raise SystemExit("the smoke preset never writes onnx/models; pass a temporary --out")
    fx = Path(args.fixtures) if args.fixtures else (out / "fixtures" if preset.name == "smoke" else None)
    log = lambda s: print(s, flush=True)  # noqa: E731
    if args.requantize:
        return requantize(preset, out, fx, log)
    if args.cards_only:
        return rewrite_cards(preset, out, log)
    if args.world_model_only:
        wm_cfg = None
        if args.wm_cfg:
            wm_cfg = {k: int(v) for k, v in (kv.split("=") for kv in args.wm_cfg.split(","))}
        return retrain_world_model(preset, out, fx, log, wm_cfg)
    tokenizers = {}
    for spec in args.tokenizer:
        n, _, path = spec.partition("=")
        if not n.isdigit() or not Path(path).is_file():
            raise SystemExit(f"--tokenizer {spec}: expected N=CHECKPOINT with an existing file")
        tokenizers[int(n)] = Path(path)
    run(preset, out, fx, log, tokenizers, variants)


if __name__ == "__main__":
    main()
