"""Can a small CNN on the two frames' pixels say where a goal close by lies, and does a wider
field of view help it? An upper-bound probe of what the camera image holds, beside the token
locator: no tokens, no world model.

Trains one CNN (4 strided convolutions 32-64-128-128, then 256 -> 4; 2,500 steps x 256, AdamW
1e-3, fp32, seed 0) per dataset on every frame with its goal view and every near view with the
goal view it was drawn around (the shipped locator's loss), and prints its held-out errors on
the same two kinds of pairs. Make the datasets with the camera's field of view as the flag:

  plan8-sim dataset --seeds 0..500 --trajectories-per-world 2 --frames-per-trajectory 64 \\
      --goal-view-steps 12 --near-view-radius 1.25 --hfov-deg 120 --out TRAIN
  (and --seeds 900000..900060 into HELDOUT)

then, from onnx/python with its venv:

  python ../../docs/experiments/locator-probes/fov_probe.py --train TRAIN --heldout HELDOUT

docs/results.md, "Session 38", has what it printed for 90 (the shipped camera), 120 and 150
degrees."""

import argparse
import json
import time

import numpy as np
import torch
import torch.nn as nn

from plan8_models import data as simdata
from plan8_models.goal_locator import loss_fn, relative_pose
from plan8_models.schedule import cosine_lr


def rows(folder):
    """now and goal images, target (goal pose in now's frame), section (0 goal views, 1 near)."""
    d = simdata.load(folder)
    if d.near_frames is None:
        raise SystemExit(f"{folder} has no near views: record it with --near-view-radius")
    now = np.concatenate([d.frames, d.near_frames])
    goal = np.concatenate([d.goal_frames, d.goal_frames])
    target = np.concatenate([relative_pose(d.poses, d.goal_poses), relative_pose(d.near_poses, d.goal_poses)])
    section = np.concatenate([np.zeros(len(d.frames), np.int64), np.ones(len(d.frames), np.int64)])
    return now, goal, target, section


class CNN(nn.Module):
    def __init__(self):
        super().__init__()
        self.c = nn.Sequential(nn.Conv2d(6, 32, 5, 2, 2), nn.ReLU(), nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),
                               nn.Conv2d(64, 128, 3, 2, 1), nn.ReLU(), nn.Conv2d(128, 128, 3, 2, 1), nn.ReLU())
        self.h = nn.Sequential(nn.Flatten(), nn.Linear(128 * 16, 256), nn.ReLU(), nn.Linear(256, 4))

    def forward(self, a, b):
        x = torch.cat([a, b], 1).float() / 127.5 - 1.0
        return self.h(self.c(x))


def heldout_errors(out, target, section, names):
    """The probes' held-out figures, for each section (row k of `section` belongs to names[k]):
    position error median and mean, the median where the goal is within 1 m, and how often a
    goal close beside the robot (0.3-1 m away, more to the side than ahead) is put on the right
    side. `out` holds (x, y, ...) readings and `target` the true (x, y, yaw)."""
    pe = np.linalg.norm(out[:, :2] - target[:, :2], axis=1)
    dist = np.linalg.norm(target[:, :2], axis=1)
    beside = (np.abs(target[:, 1]) > np.abs(target[:, 0])) & (dist >= 0.3) & (dist <= 1.0)
    side = np.sign(out[:, 1]) == np.sign(target[:, 1])
    res = {}
    for k, name in enumerate(names):
        sel = section == k
        res[name] = {"position_error_median_m": round(float(np.median(pe[sel])), 3),
                     "position_error_mean_m": round(float(pe[sel].mean()), 3),
                     "within_1m_median_m": round(float(np.median(pe[sel & (dist < 1.0)])), 3),
                     "beside_side_correct": round(float(side[sel & beside].mean()), 3),
                     "beside_n": int((sel & beside).sum())}
    return res


def chw(x):
    """(K, H, W, 3) uint8 -> (K, 3, H, W) uint8 tensor."""
    return torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True, help="training dataset folder (goal and near views, 64 x 64)")
    ap.add_argument("--heldout", required=True, help="held-out dataset folder (the same kind)")
    ap.add_argument("--steps", type=int, default=2500, help="training steps (default 2500)")
    args = ap.parse_args()
    torch.set_num_threads(2)
    now, goal, target, _ = rows(args.train)
    h_now, h_goal, h_target, h_section = rows(args.heldout)
    now, goal, h_now, h_goal = map(chw, (now, goal, h_now, h_goal))
    y = torch.from_numpy(target)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    m = CNN()
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=0.01)
    t0 = time.time()
    for s in range(args.steps):
        cosine_lr(opt, 1e-3, s, args.steps, warmup=150)
        j = torch.from_numpy(rng.integers(0, len(y), 256))
        loss = loss_fn(m(now[j], goal[j]), y[j])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if s % 500 == 0:
            print(f"  step {s} loss {loss.item():.3f} ({time.time() - t0:.0f} s)", flush=True)
    m.eval()
    with torch.no_grad():
        out = torch.cat([m(h_now[i:i + 1024], h_goal[i:i + 1024]) for i in range(0, len(h_now), 1024)]).numpy()
    res = heldout_errors(out, h_target, h_section, ("goal_views", "near_views"))
    print(f"{args.train}: {json.dumps(res)} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
