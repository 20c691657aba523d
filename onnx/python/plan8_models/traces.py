"""Where closed-loop episodes are lost, from the per-tick traces of `plan8-sim eval --trace FILE`
(one JSON object a tick: the robot's pose, where the goal truly lies from it and where the goal
locator puts it, in the robot frame, the view's latent cost, the step taken, the episode's
outcome).

  python -m plan8_models.traces TRACE.jsonl [MORE.jsonl ...] [--json]

prints how close the lost episodes came to their goals, how the episodes that scanned in place
fared, and, after a scan, how far from the truth the locator's reading of each view is against
its reading at the goal's first observation carried along the poses the robot went through
(the goal memory of plan8_core::memory). Only the traces are read: no model runs."""

import argparse
import json
import math
from collections import defaultdict

# A step that turns in place by at least this much (and moves under a millimetre) is a scan's.
_TURN_RAD = 0.05
_STILL_M = 1e-3
# Ticks after a scan's end reported one by one; later ones pooled.
_TICKS_AFTER = 6
# What every trace line holds.
_KEYS = ("world_seed", "index", "step", "pose", "goal", "located", "moved", "success")


def load(paths):
    """{(world_seed, index): [tick, ...] by step} from trace files."""
    eps = defaultdict(list)
    for p in paths:
        with open(p) as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    t = json.loads(line)
                    missing = [k for k in _KEYS if k not in t]
                    if missing:
                        raise KeyError(", ".join(missing))
                    eps[(t["world_seed"], t["index"])].append(t)
                except (json.JSONDecodeError, KeyError, TypeError) as e:
                    raise SystemExit(f"{p}:{n}: not a trace line of plan8-sim eval --trace (missing or bad: {e})")
    for ts in eps.values():
        ts.sort(key=lambda t: t["step"])
    return dict(eps)


def _dist(g):
    return math.hypot(g[0], g[1])


def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def _turns_in_place(m):
    return (m is not None and abs(m[0]) < _STILL_M and abs(m[1]) < _STILL_M
            and abs(m[2]) > _TURN_RAD)


def _world(pose, rel):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (pose[0] + c * rel[0] - s * rel[1], pose[1] + s * rel[0] + c * rel[1], pose[2] + rel[2])


def _relative(pose, w):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = w[0] - pose[0], w[1] - pose[1]
    return (c * dx + s * dy, -s * dx + c * dy, _wrap(w[2] - pose[2]))


def _median(v):
    v = sorted(v)
    if not v:
        return None
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


def summarise(eps):
    """The report as a dict (see the module docs)."""
    n = len(eps)
    reached = sum(ts[0]["success"] for ts in eps.values())
    lost = [ts for ts in eps.values() if not ts[0]["success"]]
    closest = [min(_dist(t["goal"]) for t in ts) for ts in lost]
    scanned = [ts for ts in eps.values() if _turns_in_place(ts[0]["moved"])]
    after = defaultdict(lambda: defaultdict(list))
    for ts in scanned:
        first = ts[0]
        if first["located"] is None:
            continue
        remembered = _world(first["pose"], first["located"])
        i = 0
        while i < len(ts) and _turns_in_place(ts[i]["moved"]):
            i += 1
        for j in range(i, len(ts)):
            t, g = ts[j], ts[j]["goal"]
            c = _relative(t["pose"], remembered)
            row = after[min(j - i, _TICKS_AFTER)]
            row["carried_m"].append(math.hypot(c[0] - g[0], c[1] - g[1]))
            row["carried_rad"].append(abs(_wrap(c[2] - g[2])))
            if t["located"] is not None:
                loc = t["located"]
                row["fresh_m"].append(math.hypot(loc[0] - g[0], loc[1] - g[1]))
                row["fresh_rad"].append(abs(_wrap(loc[2] - g[2])))
            row["distance_m"].append(_dist(g))
    return {
        "episodes": n,
        "reached": reached,
        "lost": len(lost),
        "lost_closest": {
            "within_0.5_m": sum(c <= 0.5 for c in closest),
            "0.5_to_1_m": sum(0.5 < c <= 1.0 for c in closest),
            "farther": sum(c > 1.0 for c in closest),
        },
        "scanned": len(scanned),
        "scanned_reached": sum(ts[0]["success"] for ts in scanned),
        "after_scan": [
            {"ticks_after": k, "n": len(v["distance_m"]),
             **{f"{name}_median": _median(v[name]) for name in
                ("fresh_m", "carried_m", "fresh_rad", "carried_rad", "distance_m")}}
            for k, v in sorted(after.items())
        ],
    }


def _fmt(x, d=2):
    return "-" if x is None else f"{x:.{d}f}"


def main(argv=None):
    """python -m plan8_models.traces: the report of trace files."""
    ap = argparse.ArgumentParser(
        description="Where closed-loop episodes are lost, from the traces of `plan8-sim eval "
                    "--trace FILE`: how close the lost ones came, how the scans fared, and after a "
                    "scan the locator's fresh readings against its first one carried along the "
                    "robot's poses (the goal memory).")
    ap.add_argument("traces", nargs="+", help="trace files (JSON lines)")
    ap.add_argument("--json", action="store_true", help="print the report as JSON instead")
    args = ap.parse_args(argv)
    eps = load(args.traces)
    if not eps:
        raise SystemExit("no ticks in " + ", ".join(args.traces))
    r = summarise(eps)
    if args.json:
        print(json.dumps(r, indent=1))
        return
    lc = r["lost_closest"]
    print(f"{r['episodes']} episodes, {r['reached']} reached; of the {r['lost']} lost, the closest "
          f"the robot came: within 0.5 m (its heading wrong) {lc['within_0.5_m']}, 0.5-1 m "
          f"{lc['0.5_to_1_m']}, farther {lc['farther']}")
    print(f"{r['scanned']} episodes began with a scan in place; {r['scanned_reached']} reached")
    print("\nafter a scan: median error of the locator's reading of each view (fresh) and of its "
          "reading at the goal's first view carried along the robot's poses (carried)")
    print("| ticks after the scan | ticks | position fresh / carried (m) | heading fresh / carried "
          "(rad) | true distance (m) |")
    print("|---|---|---|---|---|")
    for row in r["after_scan"]:
        k = row["ticks_after"]
        label = f"{k}+" if k == _TICKS_AFTER else str(k)
        print(f"| {label} | {row['n']} | {_fmt(row['fresh_m_median'])} / "
              f"{_fmt(row['carried_m_median'])} | {_fmt(row['fresh_rad_median'])} / "
              f"{_fmt(row['carried_rad_median'])} | {_fmt(row['distance_m_median'])} |")


if __name__ == "__main__":
    main()
