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
    change_weight: float = 1.0      # weight of a target digit that differs from the newest history frame's
    ordinal_weight: float = 0.0     # weight of each digit's expected L1 distance (FSQ code units) to the truth
    seed: int = 0
    log_every: int = 200


def windows(ids, data, tau):
    """Returns (history [K,tau,N], action [K,3], target [K,N]) for every window in `data`: the
    one-step windows, `jump_windows` of one step (one action composed is that action)."""
    return jump_windows(ids, data, tau, 1)


def compose(steps):
    """The displacement of consecutive actions `steps` [K, k, 3] as one action [K, 3] in the
    robot frame where they start: each step's translation is taken in the heading reached so
    far, then its turn added (the robot's motion model, sim-host/src/robot.rs, without
    obstacles; the heading is not wrapped). `plan8_core`'s jump rollouts compose alike."""
    x = np.zeros(len(steps), np.float32)
    y = np.zeros(len(steps), np.float32)
    yaw = np.zeros(len(steps), np.float32)
    for j in range(steps.shape[1]):
        dx, dy, dr = steps[:, j, 0], steps[:, j, 1], steps[:, j, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        x, y, yaw = x + c * dx - s * dy, y + s * dx + c * dy, yaw + dr
    return np.stack([x, y, yaw], 1).astype(np.float32)


def jump_windows(ids, data, tau, k, goal_ids=None):
    """Like `windows`, for the frame `k` steps past the newest history frame: the action is the
    commanded actions of those `k` steps composed (`compose`). With `goal_ids` (the tokens of
    the dataset's goal views, `data.goal_frames`), the oldest history slot holds the goal view
    taken from the newest history frame's pose instead of a past frame (a model with
    `goal_in_history`): the view's explorer is not the trajectory's, so it says nothing of where
    the trajectory, and so the target, went."""
    f = data.windows(tau + k)
    hist = np.stack([ids[f + j] for j in range(tau)], 1)
    if goal_ids is not None:
        hist[:, 0] = goal_ids[f + tau - 1]
    act = compose(np.stack([data.actions[f + tau - 1 + j] for j in range(k)], 1))
    return hist, act, ids[f + tau - 1 + k]


def training_windows(ids, data, tau, jump_steps, goal_ids=None):
    """The windows a model trains on: one step (`jump_steps` 0), or every jump of 1..K steps."""
    if not jump_steps:
        return jump_windows(ids, data, tau, 1, goal_ids)
    parts = [jump_windows(ids, data, tau, k, goal_ids) for k in range(1, jump_steps + 1)]
    return tuple(np.concatenate(p) for p in zip(*parts))


def train(cfg: WorldModelConfig, tc: WorldModelTrainConfig, ids, data, log=print, goal_ids=None):
    """Trains a world model on the windows of `ids` (the tokens of `data`'s frames); a model
    with `cfg.goal_in_history` needs `goal_ids`, the tokens of the data's goal views."""
    if cfg.goal_in_history and goal_ids is None:
        raise ValueError("a world model with goal_in_history trains on goal views: pass goal_ids")
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    hist, act, tgt = (torch.from_numpy(x) for x in training_windows(
        ids, data, cfg.history, cfg.jump_steps, goal_ids if cfg.goal_in_history else None))
    wm = WorldModel(cfg)
    opt = torch.optim.AdamW(wm.parameters(), lr=tc.lr, betas=(0.9, 0.95), weight_decay=0.01)
    t0 = time.time()
    warm = max(1, tc.steps // 20)
    for step in range(tc.steps):
        cosine_lr(opt, tc.lr, step, tc.steps, warm)
        j = torch.from_numpy(rng.integers(0, len(tgt), tc.batch))
        B = len(j)
        h = hist[j]
        last = h[:, -1]
        h = torch.where(history_mask(B, cfg.history, cfg.tokens, tc.history_mask_max), cfg.mask_id, h)
        loss = wm.loss(h, act[j], tgt[j], cosine_target_mask(B, cfg.tokens), last=last,
                       change_weight=tc.change_weight, ordinal_weight=tc.ordinal_weight)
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
def next_frame_accuracy(wm, ids, data, history_mask_ratio=0.0, seed=0, batch=1024, ahead=None,
                        goal_ids=None):
    """Greedy one-shot prediction of the whole frame `ahead` steps past the newest history frame
    (all targets masked) vs the truth: accuracy per FSQ dimension and per whole token, plus the
    copy-last-frame baseline. `ahead` defaults to 1, and to K for a jump model (`jump_steps` K).
    A model with `goal_in_history` is given `goal_ids` (the goal views' tokens) as it trained."""
    cfg = wm.cfg
    if cfg.goal_in_history and goal_ids is None:
        raise ValueError("a world model with goal_in_history is scored with goal views: pass goal_ids")
    hist, act, tgt = jump_windows(ids, data, cfg.history, ahead or cfg.jump_steps or 1,
                                  goal_ids if cfg.goal_in_history else None)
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
    # On the digits that differ from the newest history frame's (where copying is always wrong).
    changed = d_copy != d_true
    out["acc_changed_digits"] = float((d_pred == d_true)[changed].mean()) if changed.any() else float("nan")
    out["changed_digit_fraction"] = float(changed.mean())
    out["acc_token"] = float((pred == tgt).mean())
    out["copy_acc_token"] = float((hist[:, -1] == tgt).mean())
    out["windows"] = int(len(tgt))
    return out


def data_range_text():
    """The training world seeds, as `--train-worlds` reads them."""
    from . import data as simdata
    return f"{simdata.TRAIN_SEEDS[0]}-{simdata.TRAIN_SEEDS[1] - 1}"


MODES = ("cruise", "turn", "stop", "strafe", "reverse", "arc")


def check_mode_mix(text):
    """`text` if it is a mode mix that `plan8-sim dataset --mode-mix` takes (every mode named at
    most once, whole percentages summing to 100), else SystemExit before any work."""
    seen = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, eq, value = part.partition("=")
        if not eq or key.strip() not in MODES or key.strip() in seen or not value.strip().isdigit():
            raise SystemExit(f"--mode-mix {text!r}: {part!r} is not MODE=PERCENT with MODE one of "
                             f"{', '.join(MODES)}, each at most once")
        seen[key.strip()] = int(value)
    if sum(seen.values()) != 100:
        raise SystemExit(f"--mode-mix {text!r}: the percentages sum to {sum(seen.values())}, not 100")
    return text


def parse_train_worlds(text):
    """`FIRST-LAST` (both included) -> (first, last + 1), inside the training seed range;
    SystemExit with the reason otherwise."""
    from . import data as simdata
    try:
        first, last = (int(v) for v in text.split("-"))
    except ValueError:
        raise SystemExit(f"--train-worlds wants FIRST-LAST (two integers), got {text!r}") from None
    lo, hi = simdata.TRAIN_SEEDS
    if not lo <= first <= last < hi:
        raise SystemExit(f"--train-worlds {text}: must be FIRST <= LAST within the training seeds "
                         f"{data_range_text()} (development and held-out seeds are never trained on)")
    return first, last + 1


def main(argv=None):
    """python -m plan8_models.train_world_model: trains a world model on the tokens of an
    exported encoder (or of a tokenizer checkpoint, whose encoder it exports) and exports it next
    to the checkpoint, with a copy of the encoder, so that `plan8-sim eval --models OUT` runs the
    pair (no int8, cards or fixtures: the pipeline's `--world-model-only` does those)."""
    import argparse
    import json
    import shutil
    from dataclasses import asdict, replace
    from pathlib import Path

    from . import data as simdata
    from . import export
    from .pipeline import PRESETS, run_encoder
    from .train_tokenizer import latents_to_ids
    ap = argparse.ArgumentParser(
        description="Train plan8's world model on the tokens of an exported encoder (the data, size and "
                    "steps are the preset's) and write world_model_<N>tok.onnx and .pt into --out, with the "
                    "encoder's tokenizer id and the next-frame accuracy on the held-out worlds.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--encoder", help="the exported f32 encoder (.onnx) whose tokens to model")
    src.add_argument("--tokenizer", help="a checkpoint of python -m plan8_models.train_tokenizer: its encoder is "
                                         "exported into --out (encoder_<N>tok.onnx) and its tokens modelled")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="full", help="data, size and steps (default full)")
    ap.add_argument("--steps", type=int, help="training steps (default: the preset's)")
    ap.add_argument("--change-weight", type=float, default=1.0,
                    help="weight of a target FSQ digit that differs from the newest history frame's, "
                         "the others 1 (default 1: the plain MaskGIT loss); for tokens that seldom change")
    ap.add_argument("--ordinal-weight", type=float, default=0.0,
                    help="add this weight times each masked FSQ digit's expected L1 distance to the truth, "
                         "in FSQ code units as the planner's latent cost counts it, to its cross-entropy "
                         "(factorized head; default 0: the plain MaskGIT loss)")
    ap.add_argument("--size", metavar="D,HEADS,DEPTH",
                    help="model width, attention heads and blocks (default: the preset's, 32,2,2 for full); "
                         "a larger one plans slower (onnx/models/world_model_8tok.md)")
    ap.add_argument("--train-worlds", metavar="FIRST-LAST",
                    help="training world seeds, both ends included (default: the preset's, 0-499 for full; "
                         f"within the training range {data_range_text()}); the trajectories per world and "
                         "frames per trajectory stay the preset's")
    ap.add_argument("--mode-mix", metavar="MIX",
                    help="the explorer's mode mix of the training worlds' recordings, as plan8-sim dataset "
                         "--mode-mix reads it (e.g. cruise=35,turn=25,stop=5,strafe=25,reverse=10; default: the "
                         "preset's, the mix of the shipped models' data); the held-out worlds keep the default")
    ap.add_argument("--jump-steps", type=int, metavar="K",
                    help="train a jump model: the action is the displacement of 1..K steps composed into "
                         "one, the target the frame that many steps ahead, so that the planner's jump "
                         "rollout scores a K-step candidate in one prediction; 0: a one-step model "
                         "(default: the preset's, 8 for full)")
    ap.add_argument("--goal-view", type=int, metavar="K", default=0,
                    help="train a goal-conditioned model: the oldest history slot holds the tokens of a goal "
                         "view (the camera image an explorer of its own reached 1..K steps from the newest "
                         "history frame; plan8-sim dataset --goal-view-steps K) and the planner puts its "
                         "goal's tokens there (plan8.goal_in_history); 0: a plain history (default)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the initialisation, the batch order and the history masks (default 0, "
                         "the shipped models'); another seed trains another member of an ensemble")
    ap.add_argument("--out", required=True, help="folder to write into")
    args = ap.parse_args(argv)
    train_worlds = parse_train_worlds(args.train_worlds) if args.train_worlds else None
    if args.mode_mix:
        check_mode_mix(args.mode_mix)
    size = {}
    if args.size:
        try:
            d, heads, depth = (int(v) for v in args.size.split(","))
        except ValueError:
            raise SystemExit(f"--size wants D,HEADS,DEPTH (three integers), got {args.size!r}") from None
        if min(d, heads, depth) < 1 or d % heads:
            raise SystemExit(f"--size {args.size}: every value must be at least 1 and HEADS must divide D")
        size = dict(d=d, heads=heads, depth=depth)
    if not 0 <= args.goal_view <= 1000:
        raise SystemExit(f"--goal-view must be in 0..=1000, got {args.goal_view}")
    if args.jump_steps is not None and args.jump_steps < 0:
        raise SystemExit(f"--jump-steps must be 0 or more, got {args.jump_steps}")
    if not args.ordinal_weight >= 0:
        raise SystemExit(f"--ordinal-weight must be 0 or more, got {args.ordinal_weight}")
    if not args.change_weight > 0:
        raise SystemExit(f"--change-weight must be above 0, got {args.change_weight}")
    torch.set_num_threads(2)
    preset = PRESETS[args.preset]
    out = Path(args.out)
    if args.tokenizer:
        from .train_tokenizer import load_tokenizer
        tok = load_tokenizer(args.tokenizer)[0]
        # --out is made only once the checkpoint has loaded: a bad one leaves nothing behind.
        out.mkdir(parents=True, exist_ok=True)
        args.encoder = str(out / f"encoder_{tok.cfg.tokens}tok.onnx")
        export.export_encoder(tok.encoder, args.encoder, tok.cfg.tokens, tok.cfg.levels)
        print(f"exported the encoder of {args.tokenizer} to {args.encoder}", flush=True)
    meta = export.encoder_metadata(args.encoder)
    out.mkdir(parents=True, exist_ok=True)
    N, tok_id = int(meta["plan8.tokens"]), meta["plan8.tokenizer_id"]
    levels = tuple(int(v) for v in meta["plan8.levels"].split(","))
    beside = out / f"encoder_{N}tok.onnx"
    if Path(args.encoder).resolve() != beside.resolve():
        # So that `plan8-sim eval --models OUT` finds the pair (an older copy is replaced).
        shutil.copyfile(args.encoder, beside)
    train_spec = preset.train if train_worlds is None else replace(
        preset.train, seed_start=train_worlds[0], seed_end=train_worlds[1])
    if args.mode_mix:
        train_spec = replace(train_spec, mode_mix=args.mode_mix)
    heldout_spec = preset.heldout
    if args.goal_view:
        train_spec = replace(train_spec, goal_view_steps=args.goal_view)
        heldout_spec = replace(heldout_spec, goal_view_steps=args.goal_view)
    tr = simdata.load(simdata.make_dataset(train_spec))
    ho = simdata.load(simdata.make_dataset(heldout_spec))
    ids_tr, ids_ho = (latents_to_ids(run_encoder(args.encoder, d.frames), levels) for d in (tr, ho))
    goal_tr = goal_ho = None
    if args.goal_view:
        goal_tr, goal_ho = (latents_to_ids(run_encoder(args.encoder, d.goal_frames), levels) for d in (tr, ho))
    jump = {} if args.jump_steps is None else {"jump_steps": args.jump_steps}
    cfg = WorldModelConfig(tokens=N, levels=levels, goal_in_history=bool(args.goal_view),
                           **{**preset.wm_cfg, **size, **jump})
    tc = WorldModelTrainConfig(**{**asdict(preset.wm), **({"steps": args.steps} if args.steps else {}),
                                  "change_weight": args.change_weight, "seed": args.seed,
                                  "ordinal_weight": args.ordinal_weight})
    wm, stats = train(cfg, tc, ids_tr, tr, log=lambda s: print(s, flush=True), goal_ids=goal_tr)
    export.export_world_model(wm, out / f"world_model_{N}tok.onnx", tok_id)
    torch.save({"config": asdict(cfg), "state_dict": wm.state_dict(), "tokenizer_id": tok_id},
               out / f"world_model_{N}tok.pt")
    acc = next_frame_accuracy(wm, ids_ho, ho, goal_ids=goal_ho)
    ahead = cfg.jump_steps or 1
    (out / f"world_model_{N}tok_train.json").write_text(json.dumps(
        {"encoder_tokenizer_id": tok_id, "preset": args.preset, "train_data": asdict(train_spec),
         "config": asdict(cfg), "train": asdict(tc), "heldout_data": asdict(heldout_spec),
         **stats, "heldout_next_frame_accuracy": acc,
         "heldout_accuracy_steps_ahead": ahead}, indent=1) + "\n")
    print(f"wrote world_model_{N}tok.onnx and .pt to {out}: whole-token accuracy {ahead} step(s) ahead "
          f"{100 * acc['acc_token']:.1f} % (copy-last-frame {100 * acc['copy_acc_token']:.1f} %), "
          f"{100 * acc['acc_changed_digits']:.1f} % on the {100 * acc['changed_digit_fraction']:.1f} % of digits "
          f"that change, "
          f"{stats['wm_wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
