"""One world-model call of the same ONNX graph in tract and in onnxruntime, side by side.

Alternating rounds: `plan8-sim bench-plan` (tract, its 2 lanes, the planner's real 240-row
calls; its `model_call_ms`) and onnxruntime on the same file with the same batch of 240 rows
(2 intra-op threads, every graph optimisation, thread spinning on and off), so that the
machine's drift hits both alike. This says how much of a plan's world-model time is tract's
and how much the graph's.

  python -m plan8_models.one_call --sim target/release/plan8-sim --rounds 3
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def ort_session(path, threads, spinning):
    import onnxruntime as ort
    o = ort.SessionOptions()
    o.intra_op_num_threads = threads
    o.inter_op_num_threads = 1
    o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    o.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    return ort.InferenceSession(str(path), o, providers=["CPUExecutionProvider"])


def inputs(batch, tokens, mask_id, seed=0):
    """A MaskGIT call's inputs: full histories, actions, targets with about half masked."""
    rng = np.random.default_rng(seed)
    targets = rng.integers(0, mask_id, (batch, tokens)).astype(np.int64)
    targets[rng.random((batch, tokens)) < 0.5] = mask_id
    return {"history": rng.integers(0, mask_id, (batch, 4, tokens)).astype(np.int64),
            "action": rng.normal(0, 0.2, (batch, 3)).astype(np.float32),
            "targets": targets}


def time_calls(sess, feed, calls):
    sess.run(["logits"], feed)  # warm-up
    out = []
    for _ in range(calls):
        t = time.perf_counter()
        sess.run(["logits"], feed)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", default=os.environ.get("PLAN8_SIM", "target/release/plan8-sim"))
    ap.add_argument("--models", default=str(Path(__file__).resolve().parents[2] / "models"))
    ap.add_argument("--tokens", type=int, default=8, choices=(8, 16))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--plans", type=int, default=3, help="bench-plan plans per round (32 calls each)")
    ap.add_argument("--calls", type=int, default=64, help="onnxruntime calls per round and setting")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sim = Path(args.sim)
    if not sim.is_file():
        raise SystemExit(f"one_call: no plan8-sim at {sim}; build it or pass --sim")
    wm = Path(args.models) / f"world_model_{args.tokens}tok.onnx"
    feed = inputs(240, args.tokens, 64_000)
    sessions = {"onnxruntime, spinning": ort_session(wm, args.threads, True),
                "onnxruntime, no spinning": ort_session(wm, args.threads, False)}
    times = {"tract (bench-plan)": [], **{k: [] for k in sessions}}
    for r in range(args.rounds):
        out = subprocess.run([str(sim), "bench-plan", "--json", "--plans", str(args.plans),
                              "--warmup", "1", "--lanes", str(args.threads), "--tokens",
                              str(args.tokens), "--models", args.models],
                             capture_output=True, text=True, check=True)
        rep = json.loads(out.stdout.strip().splitlines()[-1])
        times["tract (bench-plan)"].append(rep["model_call_ms"]["median"])
        for name, sess in sessions.items():
            times[name].append(statistics.median(time_calls(sess, feed, args.calls)))
        print(f"round {r + 1}/{args.rounds}: " + ", ".join(f"{k} {v[-1]:.2f} ms" for k, v in times.items()),
              file=sys.stderr)
    base = statistics.median(times["tract (bench-plan)"])
    print(f"\none world-model call, {wm.name}, 240 rows, {args.threads} threads ({args.rounds} rounds, median of round medians)")
    summary = {}
    for k, v in times.items():
        m = statistics.median(v)
        summary[k] = {"call_ms": m, "vs_tract": m / base}
        print(f"  {k:<26} {m:7.2f} ms  {m / base:5.2f}x tract")
    if args.json:
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
