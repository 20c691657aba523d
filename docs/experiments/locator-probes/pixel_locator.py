"""A goal locator on pixels instead of tokens, for `plan8-sim eval --locator pixels=FILE`: how
much of the goal locator's loss in closed loop is the 8-token code's?

Trains fov_probe.py's CNN on the rows the shipped token locator trains on (every frame with its
goal view, and every pair of one trajectory's frames 1..16 steps apart; 3,000 steps x 256,
AdamW 1e-3, fp32, seed 0), prints its held-out errors beside the token locator's card, and
exports it as ONNX: `now` u8 [B,64,64,3], `goal` u8 [B,64,64,3] -> `pose` f32 [B,4] (x m
ahead, y m left, cos, sin of the goal's heading in now's robot frame, as the token locator).
From onnx/python with its venv:

  python ../../docs/experiments/locator-probes/pixel_locator.py \\
      --train DATA/s0-500_t2_f64_g12 --heldout DATA/s900000-900060_t2_f64_g12 --out pixel_locator.onnx

DATA is $PLAN8_CACHE/data (default ~/.cache/plan8/data). The eval runs the file on the
camera's rendered frames, which a deployed planner never sees: an attribution row, not a
planner. docs/results.md, "Session 38", has what it measured."""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from plan8_models import data as simdata
from plan8_models.goal_locator import loss_fn, relative_pose
from plan8_models.schedule import cosine_lr

import fov_probe  # this folder (a script's own folder is on sys.path)

MAX_STEPS = 16


def rows(d):
    """(now index, goal index, goal from goal_frames?, target, section): indices into d.frames
    (now) and d.frames or d.goal_frames (goal)."""
    n = len(d.frames)
    now, goal, from_goal, tgt, sec = [np.arange(n)], [np.arange(n)], [np.ones(n, bool)], \
        [relative_pose(d.poses, d.goal_poses)], [np.zeros(n, np.int64)]
    for k in range(1, MAX_STEPS + 1):
        i = d.windows(k + 1)
        now.append(i)
        goal.append(i + k)
        from_goal.append(np.zeros(len(i), bool))
        tgt.append(relative_pose(d.poses[i], d.poses[i + k]))
        sec.append(np.ones(len(i), np.int64))
    return tuple(np.concatenate(v) for v in (now, goal, from_goal, tgt, sec))


class Images:
    """Frames and goal frames as (K, 3, H, W) uint8 tensors, gathered by `rows`' indices."""

    def __init__(self, d):
        self.frames, self.goals = fov_probe.chw(d.frames), fov_probe.chw(d.goal_frames)

    def batch(self, now, goal, from_goal):
        g = torch.where(torch.from_numpy(from_goal)[:, None, None, None],
                        self.goals[goal], self.frames[goal])
        return self.frames[now], g


class Exported(torch.nn.Module):
    """The CNN with the eval's input layout: HWC uint8 images."""

    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, now, goal):
        return self.m(now.permute(0, 3, 1, 2), goal.permute(0, 3, 1, 2))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True, help="training dataset folder (with goal views)")
    ap.add_argument("--heldout", required=True, help="held-out dataset folder (with goal views)")
    ap.add_argument("--steps", type=int, default=3000, help="training steps (default 3000)")
    ap.add_argument("--out", required=True, help="the ONNX file to write")
    args = ap.parse_args()
    torch.set_num_threads(2)
    d, h = simdata.load(args.train), simdata.load(args.heldout)
    tr, he = rows(d), rows(h)
    imgs, himgs = Images(d), Images(h)
    y = torch.from_numpy(tr[3])
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    m = fov_probe.CNN()
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=0.01)
    t0 = time.time()
    for s in range(args.steps):
        cosine_lr(opt, 1e-3, s, args.steps, warmup=150)
        j = rng.integers(0, len(y), 256)
        loss = loss_fn(m(*imgs.batch(tr[0][j], tr[1][j], tr[2][j])), y[torch.from_numpy(j)])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if s % 500 == 0:
            print(f"  step {s} loss {loss.item():.3f} ({time.time() - t0:.0f} s)", flush=True)
    m.eval()
    with torch.no_grad():
        out = torch.cat([m(*himgs.batch(he[0][i:i + 1024], he[1][i:i + 1024], he[2][i:i + 1024]))
                         for i in range(0, len(he[0]), 1024)]).numpy()
    res = fov_probe.heldout_errors(out, he[3], he[4], ("goal_views", "pairs"))
    print(f"held-out: {json.dumps(res)} ({time.time() - t0:.0f} s)", flush=True)
    x = torch.zeros(2, 64, 64, 3, dtype=torch.uint8)
    torch.onnx.export(Exported(m), (x, x), args.out, input_names=["now", "goal"], output_names=["pose"],
                      dynamic_axes={k: {0: "B"} for k in ("now", "goal", "pose")}, opset_version=17,
                      dynamo=False)
    print(f"wrote {Path(args.out).resolve()}", flush=True)


if __name__ == "__main__":
    main()
