"""The plots of docs/results.md and docs/performance.md, from the JSON lines that scripts/results.sh keeps:

- success_vs_goal.png: closed-loop success rate against goal distance (eval-k{K}-{clean,faulty}.json),
  with the issue's targets (90 % at 8 steps, 75 % at 16);
- latency_vs_tokens.png: plan latency (median, p95 whisker) against tokens per frame, f32 and int8,
  split into world model and the rest (bench-{N}tok-{precision}.json), with the 250 ms target.

    python -m plan8_models.plots RESULTS_DIR OUT_DIR

Needs matplotlib (scripts/results.sh installs it); everything else of the package does not.
"""

import argparse
import json
import re
from pathlib import Path


def _load(folder: Path, pattern: str):
    out = {}
    for f in sorted(folder.glob("*.json")):
        m = re.fullmatch(pattern, f.stem)
        if m:
            lines = [ln for ln in f.read_text().splitlines() if ln.startswith("{")]
            if not lines:
                raise SystemExit(f"{f}: no JSON line (expected the last stdout line of plan8-sim --json)")
            out[m.groups()] = json.loads(lines[-1])
    return out


def success_vs_goal(results: Path, out: Path, plt) -> Path | None:
    runs = _load(results, r"eval-k(\d+)-(clean|faulty)")
    if not runs:
        return None
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for tag, style in (("clean", "o-"), ("faulty", "s--")):
        pts = sorted((int(k), r) for (k, t), r in runs.items() if t == tag)
        if not pts:
            continue
        xs = [k for k, _ in pts]
        ys = [100 * r["success_rate"] for _, r in pts]
        faults = ",".join(f for f in pts[0][1]["link_faults"].split(",") if not f.endswith("=0"))
        label = "clean link" if tag == "clean" else f"faulty link ({faults})"
        ax.plot(xs, ys, style, label=label)
        for (k, r), y in zip(pts, ys):
            ax.annotate(f"{r['successes']}/{r['episodes']}", (k, y), textcoords="offset points",
                        xytext=(4, 6), fontsize=8)
    ax.plot([8, 16], [90, 75], "k_", markersize=18, mew=2, label="target (90 % / 75 %)")
    any_run = next(iter(runs.values()))
    ax.set_xlabel("goal distance (exploration steps of 0.25 s)")
    ax.set_ylabel("success rate (%)")
    ax.set_xticks(sorted({int(k) for k, _ in runs}))
    ax.set_ylim(0, 100)
    # Reports from before session 26 have no "scan" field: they did not scan.
    scan = "" if any_run.get("scan", "off") == "off" else ", scan in place first"
    # Since session 29 the search names the goal locator's prior when it planned with one.
    prior = ", goal-locator prior" if "goal prior" in any_run.get("search", "") else ""
    # Since session 33 the scan's description says when the goal memory was on.
    memory = ", goal memory" if "goal remembered" in any_run.get("scan", "") else ""
    title = (f"closed loop, worlds {any_run['world_seeds']}, {any_run['tokens']} tokens "
             f"{any_run['precision']}, {any_run['parametrisation']}")
    features = f"{scan}{prior}{memory}".removeprefix(", ")
    ax.set_title(f"{title}\n{features}" if features else title, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    path = out / "success_vs_goal.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def latency_vs_tokens(results: Path, out: Path, plt) -> Path | None:
    runs = _load(results, r"bench-(\d+)tok-(f32|int8)")
    if not runs:
        return None
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    tokens = sorted({int(n) for n, _ in runs})
    width = 0.35
    for i, prec in enumerate(("f32", "int8")):
        for j, n in enumerate(tokens):
            r = runs.get((str(n), prec))
            if r is None:
                continue
            x = j + (i - 0.5) * width
            wm, total = r["rollout_model_ms"]["median"], r["plan_latency_ms"]["median"]
            p95 = r["plan_latency_ms"]["p95"]
            # Runs from before the native runtime carry no "runtime": they ran on tract.
            name = f"{prec} ({r.get('runtime', 'tract')})"
            ax.bar(x, wm, width, color="C0" if prec == "f32" else "C1",
                   label=f"{name}: world model" if j == 0 else None)
            ax.bar(x, max(total - wm, 0), width, bottom=wm, color="C0" if prec == "f32" else "C1",
                   alpha=0.45, label=f"{name}: MaskGIT + CEM + cost" if j == 0 else None)
            ax.errorbar(x, total, yerr=[[0], [max(p95 - total, 0)]], fmt="none", ecolor="k", capsize=3)
            ax.annotate(f"{total:.0f}", (x, total), textcoords="offset points", xytext=(0, 3),
                        ha="center", fontsize=8)
    ax.axhline(250, color="r", ls="--", lw=1, label="target 250 ms (4 Hz)")
    ax.axhline(100, color="g", ls=":", lw=1, label="aim 100 ms")
    ax.set_xticks(range(len(tokens)), [f"{n} tokens\n({4 if n <= 8 else 8} MaskGIT steps)" for n in tokens])
    # int8 on tract runs 20-80x the f32 native plan: a log axis keeps both readable.
    ax.set_yscale("log")
    ax.set_ylim(10, 4 * max(r["plan_latency_ms"]["p95"] for r in runs.values()))
    ax.set_ylabel("one plan, ms, log scale (median; whisker: p95)")
    any_run = next(iter(runs.values()))
    ax.set_title(f"NWM plan (80 x 3 x 8), {any_run['machine']}", fontsize=8)
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = out / "latency_vs_tokens.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path, help="folder of the JSON lines (scripts/results.sh)")
    ap.add_argument("out", type=Path, help="folder for the PNGs")
    a = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not a.results.is_dir():
        raise SystemExit(f"{a.results}: not a folder of results")
    a.out.mkdir(parents=True, exist_ok=True)
    made = [p for p in (success_vs_goal(a.results, a.out, plt), latency_vs_tokens(a.results, a.out, plt)) if p]
    if not made:
        raise SystemExit(f"{a.results}: no eval-k*-*.json or bench-*tok-*.json to plot")
    for p in made:
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
