"""What the ranking audit's candidates say about the world model's errors.

`plan8-sim eval --audit-ranking --audit-candidates FILE` writes one JSON line per CEM iteration:
the plan's start and goal poses, every candidate's composed displacement, and its three costs
(the world model's, the exact final frame's tokens', the true final pose's). This reads such
files and prints, over all iterations:

  - the pose-cost regret of the candidate each cost puts first (and of a random choice);
  - where the chosen candidates end: distance and heading error to the goal, by how far the
    plan started from it;
  - the world model's cost error (model minus exact tokens) by the candidate's turn, and its
    spread within an iteration against the exact costs' spread and slope;
  - choices that would average away errors that vary from candidate to candidate: the model's
    costs smoothed over each candidate's nearest neighbours in action space (k-NN, Gaussian
    kernels), and the candidate nearest the model's elite mean. Errors that are smooth in
    action space (bias, not noise) are not averaged away, and these regrets stay as they are.

  python -m plan8_models.audit 'RUN/cand_*.jsonl' [--json]
  python -m plan8_models.audit 'RUN/cand_[34].jsonl' --debias-fit 'RUN/cand_[012].jsonl'
      # and the regret of the model's costs minus a multiple of their error, fitted on other
      # files as linear in the candidate's turn and distance (a bias by turn, removed)

Only numpy; minutes of work for a 150-episode audit (~1,800 iterations of 80 candidates).
"""

import argparse
import glob
import json
import sys

import numpy as np

from .metric import wrap

#: The closed-loop search's initial spread of a whole plan's displacement (dx m, dy m, dyaw rad)
#: times its horizon of 2 steps: the scale of the action-space distances for smoothing.
ACTION_SCALE = np.array([3.0, 2.0, 3.0])


def load(pattern):
    """Every iteration of every file matching `pattern` (sorted), as dicts of numpy arrays."""
    files = sorted(glob.glob(pattern))
    if not files:
        raise SystemExit(f"audit: no file matches {pattern!r}")
    rows = []
    for f in files:
        with open(f) as fh:
            for n, line in enumerate(fh, 1):
                try:
                    r = json.loads(line)
                    row = {k: np.asarray(r[k], dtype=np.float64) for k in ("jump", "model", "tokens", "pose")}
                    row["start"] = np.asarray(r["start"], dtype=np.float64)
                    row["goal"] = np.asarray(r["goal"], dtype=np.float64)
                except (ValueError, KeyError, TypeError) as e:
                    raise SystemExit(f"audit: {f}:{n}: not an audit line ({e})")
                m = len(row["model"])
                if row["jump"].shape != (m, 3) or len(row["tokens"]) != m or len(row["pose"]) != m or m == 0:
                    raise SystemExit(f"audit: {f}:{n}: candidates of unequal counts")
                rows.append(row)
    return rows


def ends(start, jump):
    """Final poses of displacements `jump` (robot frame) from `start`, ignoring collisions."""
    x, y, th = start
    c, s = np.cos(th), np.sin(th)
    return np.c_[x + c * jump[:, 0] - s * jump[:, 1], y + s * jump[:, 0] + c * jump[:, 1], th + jump[:, 2]]


def pose_errors(poses, goal):
    """Distance (m) and absolute heading error (rad) of `poses` to `goal`."""
    d = np.hypot(poses[:, 0] - goal[0], poses[:, 1] - goal[1])
    yaw = np.abs(wrap(poses[:, 2] - goal[2]))
    return d, yaw


def smoothed_choices(row, ks=(3, 8), bandwidths=(0.1, 0.2)):
    """Indices chosen by smoothed model costs: {name: index}."""
    J = row["jump"] / ACTION_SCALE
    D = ((J[:, None, :] - J[None, :, :]) ** 2).sum(-1)
    m = row["model"]
    out = {}
    order = np.argsort(D, axis=1, kind="stable")
    for k in ks:
        out[f"model, {k}-NN mean"] = int(np.argmin(m[order[:, :k]].mean(1)))
    for bw in bandwidths:
        W = np.exp(-D / (2 * bw**2))
        out[f"model, kernel {bw}"] = int(np.argmin(W @ m / W.sum(1)))
    elites = np.argsort(m, kind="stable")[:5]
    out["nearest the model's elite mean"] = int(np.argmin(((J - J[elites].mean(0)) ** 2).sum(1)))
    return out


def summarise(rows):
    """The audit's numbers (a dict; see the module docs)."""
    regrets = {}
    chosen = {"model": [], "tokens": [], "pose": []}
    starts, errs, yaws, slopes, sd_exact, sd_err = [], [], [], [], [], []
    for r in rows:
        p = r["pose"]
        best = p.min()
        picks = {"model": int(np.argmin(r["model"])), "tokens": int(np.argmin(r["tokens"])), "pose": int(np.argmin(p))}
        picks.update(smoothed_choices(r))
        for name, j in picks.items():
            regrets.setdefault(name, []).append(p[j] - best)
        regrets.setdefault("random", []).append(p.mean() - best)
        d, yaw = pose_errors(ends(r["start"], r["jump"]), r["goal"])
        for name in chosen:
            chosen[name].append((d[picks[name]], yaw[picks[name]]))
        sd, _ = pose_errors(r["start"][None, :], r["goal"])
        starts.append(sd[0])
        e = r["model"] - r["tokens"]
        errs.append(e)
        yaws.append(np.abs(r["jump"][:, 2]))
        sd_exact.append(r["tokens"].std())
        sd_err.append((e - e.mean()).std())
        if r["tokens"].std() > 0:
            slopes.append(np.polyfit(r["tokens"], r["model"], 1)[0])
    starts = np.array(starts)
    err, yaw = np.concatenate(errs), np.concatenate(yaws)
    bins = [(0.0, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 9.0)]
    by_start = []
    for lo, hi in [(0.0, 0.7), (0.7, 1.5), (1.5, 3.0), (3.0, np.inf)]:
        s = (starts >= lo) & (starts < hi)
        if s.any():
            by_start.append(
                {"from_m": lo, "to_m": hi, "iterations": int(s.sum())}
                | {k: np.array(v)[s].mean(0).round(3).tolist() for k, v in chosen.items()}
            )
    return {
        "iterations": len(rows),
        "regret": {k: round(float(np.mean(v)), 3) for k, v in regrets.items()},
        "chosen_end_error_m_rad": {k: np.array(v).mean(0).round(3).tolist() for k, v in chosen.items()},
        "chosen_by_start_distance": by_start,
        "model_error_by_turn": [
            {
                "turn_rad": [lo, hi],
                "candidates": int(((yaw >= lo) & (yaw < hi)).sum()),
                "mean": round(float(err[(yaw >= lo) & (yaw < hi)].mean()), 4),
                "sd": round(float(err[(yaw >= lo) & (yaw < hi)].std()), 4),
            }
            for lo, hi in bins
            if ((yaw >= lo) & (yaw < hi)).any()
        ],
        "within_iteration": {
            "exact_sd": round(float(np.mean(sd_exact)), 3),
            "model_error_sd": round(float(np.mean(sd_err)), 3),
            "slope_model_on_exact": round(float(np.mean(slopes)), 3) if slopes else None,
        },
    }


def bias_features(row):
    """Per candidate: |turn| (rad), distance (m), 1 — the debias fit's features."""
    J = row["jump"]
    return np.c_[np.abs(J[:, 2]), np.hypot(J[:, 0], J[:, 1]), np.ones(len(J))]


def debias(fit_rows, rows, scales=(0.0, 0.5, 1.0, 1.5, 2.0, 3.0)):
    """Fits the model's cost error (model minus exact tokens) on `fit_rows` as linear in
    `bias_features`, and returns the weights and the regret on `rows` of the model's costs minus
    each multiple of the fitted error: {scale: regret}."""
    X = np.concatenate([bias_features(r) for r in fit_rows])
    y = np.concatenate([r["model"] - r["tokens"] for r in fit_rows])
    w = np.linalg.lstsq(X, y, rcond=None)[0]
    out = {}
    for c in scales:
        reg = [r["pose"][np.argmin(r["model"] - c * (bias_features(r) @ w))] - r["pose"].min() for r in rows]
        out[c] = round(float(np.mean(reg)), 3)
    return w, out


def print_report(s, out=sys.stdout):
    """`s` (from `summarise`) as text."""
    w = lambda *a: print(*a, file=out)
    w(f"{s['iterations']} iterations")
    w("regret (pose cost of the candidate put first minus the best there was, m):")
    for k, v in s["regret"].items():
        w(f"  {k:<34} {v:.3f}")
    w("where the chosen candidates end (distance m, heading error rad):")
    for k, (d, y) in s["chosen_end_error_m_rad"].items():
        w(f"  chosen by {k:<8} {d:.3f} m {y:.3f} rad")
    for b in s["chosen_by_start_distance"]:
        parts = " | ".join(f"{k} {b[k][0]:.2f} m {b[k][1]:.2f} rad" for k in ("model", "tokens", "pose"))
        w(f"  plans starting {b['from_m']}-{b['to_m']} m away ({b['iterations']}): {parts}")
    w("world-model cost minus exact-token cost, by the candidate's turn:")
    for b in s["model_error_by_turn"]:
        w(f"  |dyaw| {b['turn_rad'][0]}-{b['turn_rad'][1]} rad: {b['candidates']} candidates, mean {b['mean']:+.4f}, sd {b['sd']:.4f}")
    wi = s["within_iteration"]
    w(
        f"within an iteration: exact costs sd {wi['exact_sd']:.3f}, model error sd {wi['model_error_sd']:.3f}, "
        f"slope of model on exact {wi['slope_model_on_exact']}"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", help="glob of the audit's JSON-lines files (quote it)")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--debias-fit", metavar="GLOB", help="fit the model's cost error on these files and score its removal on FILES")
    a = ap.parse_args(argv)
    rows = load(a.files)
    s = summarise(rows)
    if a.debias_fit:
        w, regrets = debias(load(a.debias_fit), rows)
        s["debias"] = {"weights_turn_distance_const": np.round(w, 4).tolist(), "regret_by_scale": regrets}
    if a.json:
        print(json.dumps(s))
    else:
        print_report(s)
        if "debias" in s:
            d = s["debias"]
            print(f"debiased (error fitted as {d['weights_turn_distance_const']} x (|turn|, distance, 1)):")
            for c, r in d["regret_by_scale"].items():
                print(f"  model cost minus {c} x the fitted error: regret {r:.3f}")


if __name__ == "__main__":
    main()
