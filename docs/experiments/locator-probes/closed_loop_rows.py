"""The shipped goal-locator recipe with rows from the planner's own closed-loop episodes: does
a locator trained on the views the planner drives through read them better in closed loop?

Record the rows with the shipped planner on training worlds (the trace's `tokens`,
`goal_tokens` and the true `goal` of every tick), e.g.

  plan8-sim eval --world-seeds 0-249 --trace a.jsonl --json
  plan8-sim eval --world-seeds 250-499 --trace b.jsonl --json

then train (from onnx/python with its venv; FRACTION of each batch of 512 is drawn from the
traces, the rest from the explorer rows the shipped locator trains on; 4,000 steps, fp32,
seed 0) and evaluate the export with `plan8-sim eval --goal-locator OUT/goal_locator_8tok.onnx`:

  python ../../docs/experiments/locator-probes/closed_loop_rows.py --encoder ../models/encoder_8tok.onnx \\
      --train DATA/s0-500_t2_f64_g12 --heldout DATA/s900000-900060_t2_f64_g12 --fraction 0.25 \\
      --out OUT a.jsonl b.jsonl

docs/results.md, "Session 38", has what it measured. (Its figures came from this code reading
encodings of the same encoder cached by an earlier step, not from a rerun of this file.)"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from plan8_models import data as simdata
from plan8_models import export as ex
from plan8_models.goal_locator import GoalLocator, LocatorConfig, errors, export, loss_fn, pairs
from plan8_models.pipeline import run_encoder
from plan8_models.schedule import cosine_lr
from plan8_models.train_tokenizer import latents_to_ids


def explorer_rows(encoder, folder):
    d = simdata.load(folder)
    ids = latents_to_ids(run_encoder(encoder, d.frames))
    gids = latents_to_ids(run_encoder(encoder, d.goal_frames))
    return pairs(ids, d, gids, 16)


def trace_rows(files):
    now, goal, target = [], [], []
    for f in files:
        for line in Path(f).read_text().splitlines():
            t = json.loads(line)
            now.append(t["tokens"])
            goal.append(t["goal_tokens"])
            target.append(t["goal"])
    return np.array(now, np.int64), np.array(goal, np.int64), np.array(target, np.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--encoder", required=True)
    ap.add_argument("--train", required=True, help="the explorer rows' dataset folder (with goal views)")
    ap.add_argument("--heldout", required=True, help="held-out dataset folder (with goal views)")
    ap.add_argument("--fraction", type=float, required=True, help="share of each batch from the traces")
    ap.add_argument("--out", required=True, help="folder for goal_locator_8tok.onnx")
    ap.add_argument("traces", nargs="+", help="plan8-sim eval --trace files")
    args = ap.parse_args()
    if not 0.0 <= args.fraction <= 1.0:
        raise SystemExit(f"--fraction must be in 0..=1, got {args.fraction}")
    torch.set_num_threads(2)
    now, goal, pose, _ = explorer_rows(args.encoder, args.train)
    held = explorer_rows(args.encoder, args.heldout)
    tn, tg, tt = trace_rows(args.traces)
    print(f"explorer rows {len(pose)}, closed-loop rows {len(tt)}", flush=True)
    steps, batch, lr = 4000, 512, 2e-3
    torch.manual_seed(0)
    m = GoalLocator(LocatorConfig())
    with torch.no_grad():
        x = torch.cat([m.codes(torch.as_tensor(now)), m.codes(torch.as_tensor(goal))], -1)
        xt = torch.cat([m.codes(torch.as_tensor(tn)), m.codes(torch.as_tensor(tg))], -1)
    y, yt = torch.from_numpy(pose), torch.from_numpy(tt)
    opt = torch.optim.AdamW(m.parameters(), lr=lr, weight_decay=0.01)
    rng = np.random.default_rng(0)
    kt = int(round(batch * args.fraction))
    t0 = time.time()
    for s in range(steps):
        cosine_lr(opt, lr, s, steps, warmup=150)
        j = torch.from_numpy(rng.integers(0, len(y), batch - kt))
        jt = torch.from_numpy(rng.integers(0, len(yt), kt))
        loss = loss_fn(m.forward_features(torch.cat([x[j], xt[jt]])), torch.cat([y[j], yt[jt]]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    err = errors(m, *held)
    print(f"trained in {time.time() - t0:.0f} s; held-out goal views median "
          f"{err['goal_views']['position_error_median_m']:.3f} m, pairs "
          f"{err['pairs']['position_error_median_m']:.3f} m", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    export(m, out / "goal_locator_8tok.onnx", ex.encoder_metadata(args.encoder)["plan8.tokenizer_id"])
    print(f"wrote {out / 'goal_locator_8tok.onnx'}", flush=True)


if __name__ == "__main__":
    main()
