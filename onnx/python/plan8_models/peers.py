"""Peers, side by side: plan8's Rust planner (its native world-model runtime, the default, and
tract) against the Python reference planner with onnxruntime (worker threads spinning and not)
and with PyTorch eager (`torch.inference_mode`), on the same models, the same NWM configuration (80 x 3 x 8,
4 MaskGIT steps for 8 tokens), the same history and goal tokens and the same number of
world-model calls per plan.

Each peer is its own process, run in turn round after round so that the machine's drift hits
all of them alike. Each process's peak RSS is its own VmHWM (/proc/self/status), which it
reports at the end: wait4's ru_maxrss of a child spawned from this Python process starts from
this process's own ~28 MB (the kernel carries the pre-exec high-water mark over), a floor that
hid the Rust planner's figure; ru_maxrss stays the fallback where VmHWM is missing. The
tokens every plan starts from are made once, before the rounds, by `plan8-sim bench-plan
--json --with-inputs` (which renders and encodes frames of the world); every peer then plans
from exactly those tokens, the Rust ones as `plan8-sim bench-plan --inputs FILE`, a process
that loads only the world model (no encoder, renderer or peak probe), as the Python ones do.

  python -m plan8_models.peers --sim target/release/plan8-sim --rounds 3 --plans 5

(scripts/peers.sh builds plan8-sim and the Python environment, then runs this.)
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PEERS = ("rust-native", "rust-tract", "python-onnxruntime", "python-onnxruntime-spin",
         "python-torch-eager")


def child(args):
    """One Python peer: plans from the inputs file, prints one JSON line."""
    import numpy as np

    from . import planner
    inputs = json.loads(Path(args.inputs).read_text())
    m = Path(args.models)
    n = len(inputs[0]["goal"])
    if args.child in ("ort", "ort-spin"):
        model = planner.OrtBackend(m / f"world_model_{n}tok.onnx", threads=args.threads,
                                   spinning=args.child == "ort-spin")
    else:
        model = planner.TorchBackend(m / f"world_model_{n}tok.pt", threads=args.threads)
    cfg = planner.PlannerConfig(steps=4 if n <= 8 else 8)
    times, calls = [], 0
    for k, inp in enumerate(inputs):
        hist = np.array(inp["history"], dtype=np.int64)
        goal = np.array(inp["goal"], dtype=np.int64)
        t0 = time.perf_counter()
        res = planner.plan(model, hist, goal, cfg, seed=k)
        dt = (time.perf_counter() - t0) * 1e3
        calls = res["calls"]
        if inp["timed"]:
            times.append(dt)
    print(json.dumps({"times_ms": times, "model_calls_per_plan": calls,
                      "torch_imported": "torch" in sys.modules, "peak_rss_mb": own_peak_rss_mb()}))


def own_peak_rss_mb():
    """This process's peak resident memory in MB (VmHWM of /proc/self/status), or None."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def run_peer_rusage(argv):
    """Runs one peer process; returns (its last stdout line as JSON, its peak RSS in MB: the
    `peak_rss_mb` it reports, else wait4's ru_maxrss, and wall seconds)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        pid = os.posix_spawn(argv[0], argv, dict(os.environ),
                             file_actions=[(os.POSIX_SPAWN_DUP2, out.fileno(), 1),
                                           (os.POSIX_SPAWN_DUP2, err.fileno(), 2)])
        _, status, ru = os.wait4(pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        o, e = out.read(), err.read()
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"peers: `{' '.join(argv)}` exited with {code}:\n{e[-3000:]}")
    lines = [l for l in o.splitlines() if l.strip()]
    if not lines:
        raise SystemExit(f"peers: `{' '.join(argv)}` printed nothing:\n{e[-3000:]}")
    rep = json.loads(lines[-1])
    own = rep.get("peak_rss_mb")
    return rep, own if own is not None else ru.ru_maxrss / 1024, wall


def pct(v, q):
    s = sorted(v)
    return s[round((len(s) - 1) * q)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--sim", default=os.environ.get("PLAN8_SIM", "target/release/plan8-sim"),
                    help="the plan8-sim binary (default $PLAN8_SIM or target/release/plan8-sim)")
    ap.add_argument("--models", default=str(Path(__file__).resolve().parents[2] / "models"))
    ap.add_argument("--tokens", type=int, default=8, choices=(8, 16))
    ap.add_argument("--rounds", type=int, default=3, help="rounds; each runs every peer once")
    ap.add_argument("--plans", type=int, default=5, help="timed plans per peer per round")
    ap.add_argument("--warmup", type=int, default=1, help="untimed plans first, per process")
    ap.add_argument("--world-seed", type=int, default=900_000)
    ap.add_argument("--threads", type=int, default=2, help="threads (Rust lanes) of every peer")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    ap.add_argument("--child", choices=("ort", "ort-spin", "torch"), help=argparse.SUPPRESS)
    ap.add_argument("--inputs", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    from .data import RESERVED_FROM
    if args.world_seed >= RESERVED_FROM:
        raise SystemExit(f"peers: world seeds of {RESERVED_FROM:,} and above are reserved for the final evaluation")
    sim = str(Path(args.sim).resolve())
    if not Path(sim).is_file():
        raise SystemExit(f"peers: no plan8-sim binary at {sim}; build it (cargo build --release -p plan8-sim-host) or pass --sim")
    times = {p: [] for p in PEERS}
    rss = {p: [] for p in PEERS}
    calls = {}
    inputs_file = Path(tempfile.mkdtemp(prefix="plan8-peers-")) / "inputs.json"
    py = [sys.executable, "-m", "plan8_models.peers", "--models", args.models,
          "--threads", str(args.threads), "--inputs", str(inputs_file)]
    # The inputs: frames of the world, rendered and encoded once (not a peer's figure).
    make = [sim, "bench-plan", "--json", "--with-inputs", "--world-seed", str(args.world_seed),
            "--plans", str(args.plans), "--warmup", str(args.warmup), "--lanes", str(args.threads),
            "--tokens", str(args.tokens), "--models", args.models]
    rep, mb, wall = run_peer_rusage(make)
    machine = rep.get("machine") or f"{platform.processor() or platform.machine()}, {os.cpu_count()} logical cores"
    inputs_file.write_text(json.dumps(rep["inputs"]))
    print(f"inputs: {len(rep['inputs'])} plans' tokens from world {args.world_seed} "
          f"(that process, with encoder, renderer and peak probe: peak RSS {mb:.0f} MB)", file=sys.stderr)
    for r in range(args.rounds):
        for peer, runtime in (("rust-native", "native"), ("rust-tract", "tract")):
            rust = [sim, "bench-plan", "--json", "--with-inputs", "--inputs", str(inputs_file),
                    "--lanes", str(args.threads), "--tokens", str(args.tokens), "--models", args.models,
                    "--runtime", runtime]
            rep, mb, wall = run_peer_rusage(rust)
            times[peer] += rep["plan_times_ms"]
            rss[peer].append(mb)
            calls[peer] = rep["model_calls_per_plan"]
            print(f"round {r + 1}/{args.rounds}: {peer} median {rep['plan_latency_ms']['median']:.0f} ms, "
                  f"peak RSS {mb:.0f} MB ({wall:.0f} s)", file=sys.stderr)
        for peer, kind in (("python-onnxruntime", "ort"), ("python-onnxruntime-spin", "ort-spin"),
                           ("python-torch-eager", "torch")):
            rep, mb, wall = run_peer_rusage(py + ["--child", kind])
            times[peer] += rep["times_ms"]
            rss[peer].append(mb)
            calls[peer] = rep["model_calls_per_plan"]
            print(f"round {r + 1}/{args.rounds}: {peer} median {statistics.median(rep['times_ms']):.0f} ms, "
                  f"peak RSS {mb:.0f} MB ({wall:.0f} s){' [torch imported]' if rep['torch_imported'] else ''}",
                  file=sys.stderr)
    base = statistics.median(times["rust-native"])
    base_rss = max(rss["rust-native"])
    # The CPU model as plan8-sim reads it (Python's platform names only the architecture here).
    summary = {"machine": machine,
               "tokens": args.tokens, "rounds": args.rounds, "plans_per_round": args.plans,
               "threads": args.threads, "world_seed": args.world_seed, "peers": {}}
    print(f"\n{'peer':<20} {'plan median':>12} {'p95':>9} {'x rust':>7} {'peak RSS':>10} {'x rust':>7} {'calls':>6}")
    for p in PEERS:
        med = statistics.median(times[p])
        p95 = pct(times[p], 0.95)
        peak = max(rss[p])
        summary["peers"][p] = {"plan_latency_ms": {"median": med, "p95": p95, "n": len(times[p])},
                               "latency_ratio_vs_rust": med / base, "peak_rss_mb": peak,
                               "rss_ratio_vs_rust": peak / base_rss, "model_calls_per_plan": calls[p]}
        print(f"{p:<20} {med:>9.1f} ms {p95:>6.0f} ms {med / base:>6.2f}x {peak:>7.0f} MB {peak / base_rss:>6.2f}x {calls[p]:>6}")
    if len(set(calls.values())) != 1:
        print(f"peers: WARNING: world-model calls per plan differ: {calls}", file=sys.stderr)
    print("(every figure pools all rounds; 'x rust' is against rust-native; every peer plans from the\n"
          " same tokens, read from a file, and loads only its world model)")
    if args.json:
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
