"""The goal locator: where the goal's camera pose lies from the robot's, read off two token
frames (the newest observation's and the goal's). A ReLU MLP on the two frames' FSQ codes,
trained by regression on pairs of frames of the simulator's recordings whose poses are known;
the closed-loop planner centres its first candidates on the arc towards where it says the goal
is (`plan8_core::locate`), and the world model still ranks every candidate.

  python -m plan8_models.goal_locator --encoder onnx/models/encoder_8tok.onnx --out DIR

writes goal_locator_<N>tok.onnx (onnx/CONTRACT.md, "Goal locator") and its .pt into DIR, and
prints its errors on the held-out worlds. The input features, the layer layout and the probe
batch are the Rust side's (core/src/locate.rs, onnx/src/locator.rs): change them together."""

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import fsq
from .schedule import cosine_lr

# Rows of the parity probe the exporter records (plan8.reference_pose) and the runtime checks.
PROBE_ROWS = 5
REFERENCE_KEY = "plan8.reference_pose"


@dataclass
class LocatorConfig:
    tokens: int = 8
    levels: tuple = fsq.LEVELS
    hidden: tuple = (256, 256, 256)


@dataclass
class LocatorTrainConfig:
    steps: int = 4000
    batch: int = 512
    lr: float = 2e-3
    max_pair_steps: int = 16   # pairs of one trajectory's frames up to this many steps apart
    seed: int = 0
    log_every: int = 500
    # bf16 autocast: off by default. On the AMD EPYC 2-vCPU machines here (no AMX, no AVX-512
    # BF16) torch runs a bf16 matmul at ~1 GFLOP/s against ~160 in fp32, and the shipped
    # locator's 4,000 steps took 798 s in bf16 against 24 s in fp32 for the same held-out errors
    # (0.447 vs 0.444 m median on the goal views; docs/results.md, "Session 30"). Turn it on
    # (--bf16) on a CPU with AMX, where it was ~6x faster than fp32.
    bf16: bool = False


class GoalLocator(nn.Module):
    """(now ids [B, N], goal ids [B, N]) -> [B, 4]: the goal's (x, y) in metres in the robot
    frame of `now` (x ahead, y left) and the cosine and sine of its heading relative to now's."""

    def __init__(self, cfg: LocatorConfig):
        super().__init__()
        self.cfg = cfg
        widths = (2 * cfg.tokens * len(cfg.levels),) + tuple(cfg.hidden) + (4,)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        basis = torch.as_tensor(fsq.basis(cfg.levels))
        self.register_buffer("basis", basis, persistent=False)
        self.register_buffer("lv", torch.as_tensor(cfg.levels, dtype=torch.int64), persistent=False)
        self.register_buffer("scale", torch.as_tensor([2.0 / (l - 1) for l in cfg.levels]), persistent=False)

    def codes(self, ids):
        """Token ids [..., N] -> FSQ codes [..., N * D] in [-1, 1]: digit * 2 / (L - 1) - 1,
        token by token, first dimension first (as plan8_core::locate); the exported graph's
        and training's one computation."""
        d = (ids.unsqueeze(-1) // self.basis) % self.lv
        return (d.float() * self.scale - 1.0).flatten(-2)

    def forward_features(self, x):
        for i, l in enumerate(self.layers):
            x = l(x)
            if i + 1 < len(self.layers):
                x = F.relu(x)
        return x

    def forward(self, now, goal):
        return self.forward_features(torch.cat([self.codes(now), self.codes(goal)], -1))


def relative_pose(p0, p1):
    """Pose p1 [K, 3] in the robot frame of p0 [K, 3]: (x ahead, y left, heading difference
    wrapped to (-pi, pi])."""
    d = p1[:, :2] - p0[:, :2]
    c, s = np.cos(p0[:, 2]), np.sin(p0[:, 2])
    yaw = np.arctan2(np.sin(p1[:, 2] - p0[:, 2]), np.cos(p1[:, 2] - p0[:, 2]))
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], yaw], 1).astype(np.float32)


def pairs(ids, data, goal_ids, max_steps, near_ids=None):
    """(now ids, goal ids, relative pose [K, 3], sections): every frame with its goal view (the
    dataset's goal_frames, from an explorer of its own); with `near_ids` (the tokens of the
    dataset's near_frames), every near view with the goal view it was drawn around; then every
    pair of one trajectory's frames 1..max_steps apart. `sections` maps "goal_views",
    "near_views" (when given) and "pairs" to their row counts, in that order."""
    now, goal = [ids], [goal_ids]
    p0, p1 = [data.poses], [data.goal_poses]
    sections = {"goal_views": len(ids)}
    if near_ids is not None:
        now.append(near_ids)
        goal.append(goal_ids)
        p0.append(data.near_poses)
        p1.append(data.goal_poses)
        sections["near_views"] = len(near_ids)
    n = 0
    for k in range(1, max_steps + 1):
        i = data.windows(k + 1)
        now.append(ids[i])
        goal.append(ids[i + k])
        p0.append(data.poses[i])
        p1.append(data.poses[i + k])
        n += len(i)
    sections["pairs"] = n
    return (np.concatenate(now), np.concatenate(goal),
            relative_pose(np.concatenate(p0), np.concatenate(p1)), sections)


def loss_fn(out, target):
    yaw = target[:, 2]
    return (F.smooth_l1_loss(out[:, :2], target[:, :2], beta=0.2)
            + F.smooth_l1_loss(out[:, 2:], torch.stack([yaw.cos(), yaw.sin()], 1), beta=0.2))


def train(cfg, tc, now, goal, pose, log=print):
    torch.manual_seed(tc.seed)
    m = GoalLocator(cfg)
    with torch.no_grad():
        x = torch.cat([m.codes(torch.as_tensor(now)), m.codes(torch.as_tensor(goal))], -1)
    y = torch.from_numpy(pose)
    opt = torch.optim.AdamW(m.parameters(), lr=tc.lr, weight_decay=0.01)
    rng = np.random.default_rng(tc.seed)
    t0 = time.time()
    for s in range(tc.steps):
        cosine_lr(opt, tc.lr, s, tc.steps, warmup=150)
        j = torch.from_numpy(rng.integers(0, len(y), tc.batch))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=tc.bf16):
            out = m.forward_features(x[j])
        loss = loss_fn(out.float(), y[j])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if s % tc.log_every == 0 or s + 1 == tc.steps:
            log(f"  goal locator step {s + 1}/{tc.steps} loss {loss.item():.4f} ({time.time() - t0:.0f} s)")
    m.eval()
    return m, {"locator_wall_s": time.time() - t0}


@torch.no_grad()
def errors(m, now, goal, pose, sections):
    """Held-out errors: median / mean position error (m) and heading error (rad), for each of
    `pairs`' sections (goal views, near views when there are any, in-trajectory pairs), beside a
    locator that always says the goal views' mean goal (position) and no turn (heading); and
    how often it puts a goal close beside the robot (0.3-1 m away, more to the side than ahead
    or behind) on the right side."""
    out = m(torch.as_tensor(now), torch.as_tensor(goal)).numpy()
    yaw = np.arctan2(out[:, 3], out[:, 2])
    pe = np.linalg.norm(out[:, :2] - pose[:, :2], axis=1)
    ye = np.abs(np.arctan2(np.sin(yaw - pose[:, 2]), np.cos(yaw - pose[:, 2])))
    dist = np.linalg.norm(pose[:, :2], axis=1)
    beside = (np.abs(pose[:, 1]) > np.abs(pose[:, 0])) & (dist >= 0.3) & (dist <= 1.0)
    side_ok = np.sign(out[:, 1]) == np.sign(pose[:, 1])
    mean_xy = pose[:sections["goal_views"], :2].mean(0)
    res, start = {}, 0
    for name, n in sections.items():
        sl = slice(start, start + n)
        start += n
        res[name] = {
            "n": int(len(pe[sl])),
            "distance_mean_m": float(np.linalg.norm(pose[sl, :2], axis=1).mean()),
            "position_error_median_m": float(np.median(pe[sl])),
            "position_error_mean_m": float(pe[sl].mean()),
            "position_error_mean_baseline_m": float(np.linalg.norm(pose[sl, :2] - mean_xy, axis=1).mean()),
            "heading_error_median_rad": float(np.median(ye[sl])),
            "heading_error_mean_rad": float(ye[sl].mean()),
            "heading_error_mean_baseline_rad": float(np.abs(pose[sl, 2]).mean()),
            "beside_n": int(beside[sl].sum()),
            "beside_side_correct": float(side_ok[sl][beside[sl]].mean()) if beside[sl].any() else None,
        }
    return res


def probe_batch(tokens, levels):
    """The parity probe: PROBE_ROWS rows of (now, goal) ids, now[r][t] = (r * 7919 + t * 104729
    + 13) mod K and goal[r][t] = (r * 15485863 + t * 32452843 + 7) mod K, K the codebook size
    (as plan8_onnx's locator)."""
    k = fsq.codebook_size(levels)
    r = np.arange(PROBE_ROWS)[:, None]
    t = np.arange(tokens)[None, :]
    return ((r * 7919 + t * 104729 + 13) % k).astype(np.int64), ((r * 15485863 + t * 32452843 + 7) % k).astype(np.int64)


def export(m, path, tok_id):
    """Exports per onnx/CONTRACT.md ("Goal locator") with the probe's outputs recorded."""
    import onnx
    import onnxruntime as ort

    from . import export as ex
    cfg = m.cfg
    args = (torch.zeros(2, cfg.tokens, dtype=torch.int64), torch.zeros(2, cfg.tokens, dtype=torch.int64))
    torch.onnx.export(m, args, str(path), input_names=["now", "goal"], output_names=["pose"],
                      dynamic_axes={k: {0: "B"} for k in ["now", "goal", "pose"]},
                      opset_version=ex.OPSET, dynamo=False)
    meta = {"plan8.contract": ex.CONTRACT, "plan8.kind": "goal_locator",
            "plan8.levels": ",".join(str(l) for l in cfg.levels), "plan8.tokens": str(cfg.tokens),
            "plan8.tokenizer_id": tok_id, "plan8.precision": "f32"}
    # Never quantised: its dense layers may stay Gemm nodes (the native runtime reads their
    # initializers, tract runs them in f32).
    ex._finish(path, meta, {"pose": ["B", 4]}, allow_gemm=True)
    now, goal = probe_batch(cfg.tokens, cfg.levels)
    out = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        ["pose"], {"now": now, "goal": goal})[0]
    model = onnx.load(str(path))
    p = model.metadata_props.add()
    p.key, p.value = REFERENCE_KEY, ",".join(repr(float(v)) for v in out.reshape(-1))
    onnx.save(model, str(path))


def card(run):
    """The model card of a trained locator, from its `_train.json` (as `main` writes it)."""
    cfg, tc, g, p = run["config"], run["train"], run["heldout"]["goal_views"], run["heldout"]["pairs"]
    n = cfg["tokens"]
    widths = [2 * n * len(cfg["levels"])] + list(cfg["hidden"]) + [4]
    params = sum((a + 1) * b for a, b in zip(widths[:-1], widths[1:]))
    *train, held = run["data"]
    data = train[0]
    # Runs recorded before the flag existed trained in bf16 (they have no "bf16" key).
    bf16 = tc.get("bf16", True)
    # Runs recorded before near views existed had none (no "near_view_radius" key).
    near_r = data.get("near_view_radius", 0.0)
    ranges = [(d["seed_start"], d["seed_end"]) for d in train]
    worlds_flag = ("" if ranges == [(0, 500)] else
                   " --train-worlds " + ",".join(f"{a}-{b - 1}" for a, b in ranges))
    flag = (worlds_flag + (f" --near-views {near_r:g}" if near_r else "")
            + (" --bf16" if bf16 else ""))
    seeds = " and ".join(f"{a}..{b}" for a, b in ranges)
    near_data = (f", each goal view with a view near it (`--near-view-radius {near_r:g}`: within {near_r:g} m, "
                 f"turned up to 0.8 rad)" if near_r else "")
    nv = run["heldout"].get("near_views")
    near_row = (f'\n| near views (within {near_r:g} m of the goal view) | {nv["n"]:,} | {nv["distance_mean_m"]:.2f} m | '
                f'{nv["position_error_median_m"]:.2f} / {nv["position_error_mean_m"]:.2f} m | '
                f'{nv["position_error_mean_baseline_m"]:.2f} m | {nv["heading_error_median_rad"]:.3f} / '
                f'{nv["heading_error_mean_rad"]:.3f} rad | {nv["heading_error_mean_baseline_rad"]:.3f} rad |'
                if nv else "")
    return f"""# goal_locator_{n}tok — plan8 goal locator, {n} tokens

Trained by `python -m plan8_models.goal_locator --encoder onnx/models/encoder_{n}tok.onnx --out onnx/models{flag}`
(from `onnx/python`: `--encoder ../models/encoder_{n}tok.onnx --out ../models{flag}`) on the tokens of the
shipped encoder; this card is what that command writes. Runs only on tokens of the encoder with
tokenizer_id `{run["encoder_tokenizer_id"]}` (`encoder_{n}tok*.onnx`).

| | |
|---|---|
| files | `goal_locator_{n}tok.onnx`, `goal_locator_{n}tok.pt`, `goal_locator_{n}tok_train.json` |
| contract | onnx/CONTRACT.md, "Goal locator": `now` i64 [B,{n}], `goal` i64 [B,{n}] -> `pose` f32 [B,4] = (x m ahead, y m left, cos ψ, sin ψ) of the goal's camera pose in the robot frame of `now` |
| size | ReLU MLP {" → ".join(str(w) for w in widths)} on the two frames' FSQ codes (`digit · 2 / (L − 1) − 1`); {params:,} parameters ({params * 4 / 1000:.0f} KB of f32) |
| runtime | native (`plan8_core::locate::GoalLocator`, once per plan), checked at load against the outputs the exporter recorded on a probe batch (`plan8.reference_pose`) |
| training data | world seeds {seeds} with goal views (`plan8-sim dataset --goal-view-steps {data["goal_view_steps"]}`: from every pose, the view an explorer of its own reached 1..{data["goal_view_steps"]} steps on){near_data} and every pair of one trajectory's frames 1..{tc["max_pair_steps"]} steps apart: {run["train_pairs"]:,} pairs |
| objective | smooth L1 (β 0.2) on (x, y) in metres plus smooth L1 on (cos ψ, sin ψ) |
| steps | {tc["steps"]} x batch {tc["batch"]}, AdamW lr {tc["lr"]} (warm-up 150, cosine decay), {"bf16 autocast" if bf16 else "fp32"}, seed {tc["seed"]} |
| wall time | {run["locator_wall_s"]:.0f} s of training (x86_64, 2 threads of torch on a shared 2-core machine), after encoding the frames |

## Held-out errors (world seeds {held["seed_start"]}..{held["seed_end"]})

| pairs | n | mean distance | position error median / mean | always the mean goal (mean) | heading error median / mean | no turn (mean) |
|---|---|---|---|---|---|---|
| goal views (another explorer) | {g["n"]:,} | {g["distance_mean_m"]:.2f} m | **{g["position_error_median_m"]:.2f} / {g["position_error_mean_m"]:.2f} m** | {g["position_error_mean_baseline_m"]:.2f} m | **{g["heading_error_median_rad"]:.3f} / {g["heading_error_mean_rad"]:.3f} rad** | {g["heading_error_mean_baseline_rad"]:.3f} rad |{near_row}
| one trajectory's frames | {p["n"]:,} | {p["distance_mean_m"]:.2f} m | {p["position_error_median_m"]:.2f} / {p["position_error_mean_m"]:.2f} m | {p["position_error_mean_baseline_m"]:.2f} m | {p["heading_error_median_rad"]:.3f} / {p["heading_error_mean_rad"]:.3f} rad | {p["heading_error_mean_baseline_rad"]:.3f} rad |

## How the planner uses it

`CemConfig::goal_prior`: a plan's Gaussian is centred on the arc whose end pose is closest to the
located goal (`plan8_core::locate::best_towards`), with the configured spread; the world model
then ranks the candidates. docs/results.md, "Session 29", has what it measured in closed loop.
The planner heads for where the locator put the goal at the goal's first view (before a scan in
place, `plan8_core::scan`, or at the first plan), carried through the scan and the plans after it
(`plan8_core::memory`), and takes only the heading from its reading of each later view, until the
robot stands within 0.25 m of the carried position: after a scan its position reading was about
twice as far off as the carried one (docs/results.md, "Session 33"), and close beside the goal its
reading says "ahead" (docs/results.md, "Session 34").

## Limits

- It reads one view and the goal's: a goal out of view gives it little to go on, and its errors
  grow with the goal's distance (docs/results.md, "Session 29": fewer successes than the world
  model's search where the goal's heading is 1.5 rad or more from the start's, and at 16-step goals).
- Trained on the explorer's poses: it says where the goal is, not how to get there; the planner's
  arc drives straight at it.
- Not part of `scripts/train-models.sh` (the pipeline); the command above retrains it.
"""


def main(argv=None):
    """python -m plan8_models.goal_locator: trains and exports the goal locator."""
    import argparse
    import json
    from dataclasses import replace
    from pathlib import Path

    from . import data as simdata
    from . import export as ex
    from .pipeline import PRESETS, run_encoder
    from .train_tokenizer import latents_to_ids
    from .train_world_model import data_range_text, parse_train_worlds
    ap = argparse.ArgumentParser(
        description="Train plan8's goal locator (where the goal's camera pose lies from the robot's, "
                    "from the two frames' tokens) on the tokens of an exported encoder and write "
                    "goal_locator_<N>tok.onnx and .pt into --out, with its held-out errors. The data is "
                    "the preset's, with goal views (plan8-sim dataset --goal-view-steps).")
    ap.add_argument("--encoder", required=True, help="the exported f32 encoder (.onnx) whose tokens to read")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="full", help="data (default full)")
    ap.add_argument("--steps", type=int, default=LocatorTrainConfig.steps,
                    help=f"training steps (default {LocatorTrainConfig.steps})")
    ap.add_argument("--goal-view", type=int, default=12, metavar="K",
                    help="goal views 1..K steps from each pose (default 12, the datasets of "
                         "train_world_model --goal-view 12)")
    ap.add_argument("--near-views", type=float, default=0.0, metavar="R",
                    help="also train on a view near each goal view, within R metres of it "
                         "(plan8-sim dataset --near-view-radius), paired with that goal view; "
                         "0: none (default 0)")
    ap.add_argument("--train-worlds", metavar="FIRST-LAST[,FIRST-LAST...]",
                    help="training world seeds, both ends of each range included, one recorded dataset "
                         "a range (default: the preset's, 0-499 for full; within the training range "
                         f"{data_range_text()}); the trajectories per world and frames per trajectory "
                         "stay the preset's")
    ap.add_argument("--seed", type=int, default=0, help="seed of the initialisation and batches (default 0)")
    ap.add_argument("--bf16", action="store_true",
                    help="bf16 autocast (off by default: ~33x slower than fp32 on a CPU without AMX, "
                         "e.g. 798 s against 24 s for the default steps on the 2-core AMD EPYC)")
    ap.add_argument("--out", required=True, help="folder to write into")
    args = ap.parse_args(argv)
    if args.steps < 1:
        raise SystemExit(f"--steps must be at least 1, got {args.steps}")
    if not 0.0 <= args.near_views <= 5.0:
        raise SystemExit(f"--near-views must be in 0..=5 m, got {args.near_views}")
    if not 1 <= args.goal_view <= 1000:
        raise SystemExit(f"--goal-view must be in 1..=1000, got {args.goal_view}")
    train_worlds = ([parse_train_worlds(r.strip()) for r in args.train_worlds.split(",")]
                    if args.train_worlds else None)
    meta = ex.encoder_metadata(args.encoder)
    torch.set_num_threads(2)
    N, tok_id = int(meta["plan8.tokens"]), meta["plan8.tokenizer_id"]
    levels = tuple(int(v) for v in meta["plan8.levels"].split(","))
    preset = PRESETS[args.preset]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    train_specs = ([preset.train] if train_worlds is None else
                   [replace(preset.train, seed_start=a, seed_end=b) for a, b in train_worlds])
    specs = [replace(s, goal_view_steps=args.goal_view, near_view_radius=args.near_views)
             for s in (*train_specs, preset.heldout)]
    sets = []
    for spec in specs:
        d = simdata.load(simdata.make_dataset(spec))
        views = [d.frames, d.goal_frames] + ([d.near_frames] if args.near_views else [])
        ids, gids, *nids = (latents_to_ids(run_encoder(args.encoder, f), levels) for f in views)
        near = " and near views" if nids else ""
        print(f"encoded {spec.name()}: {len(ids)} frames, their goal views{near}", flush=True)
        sets.append(pairs(ids, d, gids, LocatorTrainConfig.max_pair_steps, *nids))
    cfg = LocatorConfig(tokens=N, levels=levels)
    tc = LocatorTrainConfig(steps=args.steps, seed=args.seed, bf16=args.bf16)
    now, goal, pose = (np.concatenate(parts) for parts in zip(*(t[:3] for t in sets[:-1])))
    print(f"training on {len(pose)} pairs", flush=True)
    stats_pairs = len(pose)
    m, stats = train(cfg, tc, now, goal, pose, log=lambda s: print(s, flush=True))
    err = errors(m, *sets[-1])
    path = out / f"goal_locator_{N}tok.onnx"
    torch.save({"config": asdict(cfg), "state_dict": m.state_dict(), "tokenizer_id": tok_id},
               out / f"goal_locator_{N}tok.pt")
    export(m, path, tok_id)
    (out / f"goal_locator_{N}tok_train.json").write_text(json.dumps(
        {"encoder_tokenizer_id": tok_id, "preset": args.preset, "data": [asdict(s) for s in specs],
         "config": asdict(cfg), "train": asdict(tc), **stats, "train_pairs": stats_pairs,
         "heldout": err}, indent=1) + "\n")
    (out / f"goal_locator_{N}tok.md").write_text(
        card(json.loads((out / f"goal_locator_{N}tok_train.json").read_text())))
    g = err["goal_views"]
    print(f"wrote {path.name}, .pt, .md and _train.json to {out}: on the held-out goal views (mean {g['distance_mean_m']:.2f} m away) "
          f"position error median {g['position_error_median_m']:.2f} m (the mean goal: "
          f"{g['position_error_mean_baseline_m']:.2f} m mean), heading error median "
          f"{g['heading_error_median_rad']:.3f} rad ({stats['locator_wall_s']:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
