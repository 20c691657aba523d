"""Does a goal locator that also reads the previous frame and the motion since it read the goal
better than the shipped one-view locator, and is what it gains parallax or momentum?

Trains four token-MLP locators of the shipped recipe (256 x 3, 4,000 steps x 512, fp32, seed 0)
on the same rows, each frame i >= 1 of a trajectory with its goal view and with the trajectory's
frames 1..16 steps on:

  one view        (now, goal)                              the shipped locator's inputs
  prev + motion   (now, goal, prev, motion prev -> now)    the two-frame locator
  motion only     (now, goal, now again, motion)           no second view: only the motion
  prev only       (now, goal, prev, zero motion)           a second view, no motion

and prints their held-out errors. Run from onnx/python with its venv:

  python ../../docs/experiments/locator-probes/motion_probe.py --encoder ../models/encoder_8tok.onnx \\
      --train DATA/s0-500_t2_f64_g12 --heldout DATA/s900000-900060_t2_f64_g12

DATA is $PLAN8_CACHE/data (default ~/.cache/plan8/data), where `python -m
plan8_models.goal_locator` records these datasets. docs/results.md, "Session 38", has what it
printed."""

import argparse
import json
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from plan8_models import data as simdata
from plan8_models.goal_locator import GoalLocator, LocatorConfig, loss_fn, relative_pose
from plan8_models.pipeline import run_encoder
from plan8_models.schedule import cosine_lr
from plan8_models.train_tokenizer import latents_to_ids

import fov_probe  # this folder (a script's own folder is on sys.path)

MAX_STEPS = 16


def encode(encoder, folder):
    d = simdata.load(folder)
    ids = latents_to_ids(run_encoder(encoder, d.frames))
    gids = latents_to_ids(run_encoder(encoder, d.goal_frames))
    return d, ids, gids


def rows(d, ids, gids):
    """prev, now, goal ids; motion (now's pose in prev's frame); target (goal in now's frame);
    section (0 goal views, 1 trajectory pairs)."""
    def win(span):
        return np.concatenate([s + np.arange(n - span + 1) for s, n in zip(d.start, d.length)])
    out = {k: [] for k in ("prev", "now", "goal", "motion", "target", "section")}

    def add(i, goal, goal_pose, section):
        out["prev"].append(ids[i - 1])
        out["now"].append(ids[i])
        out["goal"].append(goal)
        out["motion"].append(relative_pose(d.poses[i - 1], d.poses[i]))
        out["target"].append(relative_pose(d.poses[i], goal_pose))
        out["section"].append(np.full(len(i), section))
    i = win(2) + 1
    add(i, gids[i], d.goal_poses[i], 0)
    for k in range(1, MAX_STEPS + 1):
        i = win(k + 2) + 1
        add(i, ids[i + k], d.poses[i + k], 1)
    return {k: np.concatenate(v) for k, v in out.items()}


class Locator(nn.Module):
    """The shipped locator's MLP on (now, goal) codes, with (prev codes, motion) appended."""

    def __init__(self, two_frame, hidden=(256, 256, 256)):
        super().__init__()
        self.codes = GoalLocator(LocatorConfig()).codes
        self.two_frame = two_frame
        width = (3 if two_frame else 2) * 8 * len(LocatorConfig().levels) + (3 if two_frame else 0)
        widths = (width,) + hidden + (4,)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))

    def features(self, r):
        x = [self.codes(torch.as_tensor(r["now"])), self.codes(torch.as_tensor(r["goal"]))]
        if self.two_frame:
            x += [self.codes(torch.as_tensor(r["prev"])), torch.as_tensor(r["motion"])]
        return torch.cat(x, -1)

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i + 1 < len(self.layers):
                x = F.relu(x)
        return x


def train(r, two_frame, steps=4000, batch=512, lr=2e-3, seed=0):
    torch.manual_seed(seed)
    m = Locator(two_frame)
    with torch.no_grad():
        x = m.features(r)
    y = torch.from_numpy(r["target"])
    opt = torch.optim.AdamW(m.parameters(), lr=lr, weight_decay=0.01)
    rng = np.random.default_rng(seed)
    for s in range(steps):
        cosine_lr(opt, lr, s, steps, warmup=150)
        j = torch.from_numpy(rng.integers(0, len(y), batch))
        loss = loss_fn(m(x[j]), y[j])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return m


@torch.no_grad()
def errors(m, r):
    return fov_probe.heldout_errors(m(m.features(r)).numpy(), r["target"], r["section"],
                                    ("goal_views", "pairs"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--encoder", required=True, help="the exported f32 encoder (.onnx)")
    ap.add_argument("--train", required=True, help="training dataset folder (with goal views)")
    ap.add_argument("--heldout", required=True, help="held-out dataset folder (with goal views)")
    args = ap.parse_args()
    torch.set_num_threads(2)
    tr, he = rows(*encode(args.encoder, args.train)), rows(*encode(args.encoder, args.heldout))
    print(f"{len(tr['target'])} training rows, {len(he['target'])} held-out", flush=True)
    for name, two_frame, same, zero in (("one view", False, False, False),
                                        ("prev + motion", True, False, False),
                                        ("motion only", True, True, False),
                                        ("prev only", True, False, True)):
        t0 = time.time()
        a, b = (dict(r) for r in (tr, he))
        for r in (a, b):
            if same:
                r["prev"] = r["now"]
            if zero:
                r["motion"] = np.zeros_like(r["motion"])
        m = train(a, two_frame)
        print(f"{name}: {json.dumps(errors(m, b))} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
