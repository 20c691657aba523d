"""Generate the ATE/RPE cross-check vectors of plan8-sim-host from the `evo` package.

Writes ``sim-host/tests/data/evo_vectors.json``: pairs of 2-D trajectories (ground truth and
estimate) with the ATE and RPE that evo computes for them. ``sim-host/tests/metrics_evo.rs``
asserts that ``plan8_sim_host::metrics::{ate_m, rpe_m}`` agree to 1e-6. CI does not run this
script; it only reads the committed JSON.

Generated with evo 1.38.1 (numpy 2.4.6) from a virtual environment outside the
repository::

    python -m venv "$VENV" && "$VENV"/bin/pip install evo   # any venv outside the clone
    "$VENV"/bin/python scripts/evo/make_vectors.py

What is compared (the NWM protocol's definitions):

- ATE: ``evo.main_ape.ape(ref, est, PoseRelation.translation_part, align=False,
  correct_scale=False)``, statistic ``rmse`` -- RMSE over poses of ||p_est - p_ref||.
- RPE: ``evo.main_rpe.rpe(ref, est, PoseRelation.translation_part, delta=1,
  delta_unit=Unit.frames, all_pairs=False, align=False)``, statistic ``rmse`` -- RMSE over
  consecutive pairs of ||(p_est[i+1] - p_est[i]) - (p_ref[i+1] - p_ref[i])||.

evo's RPE expresses each relative error in the frame of the reference pose. That equals the
world-frame difference of displacements used by plan8 when both trajectories have the same
orientations; so most cases use identity orientations (positions only), and the "shared_yaw"
cases give estimate and reference the same non-trivial headings to show the equality holds
there too. Trajectories lie in the z = 0 plane.
"""

import json
import pathlib

import evo
import numpy as np
from evo import main_ape, main_rpe
from evo.core.metrics import PoseRelation, Unit
from evo.core.trajectory import PosePath3D

OUT = pathlib.Path(__file__).resolve().parents[2] / "sim-host" / "tests" / "data" / "evo_vectors.json"


def path(xy: np.ndarray, yaw: np.ndarray) -> PosePath3D:
    xyz = np.column_stack([xy, np.zeros(len(xy))])
    quat_wxyz = np.column_stack([np.cos(yaw / 2), np.zeros(len(xy)), np.zeros(len(xy)), np.sin(yaw / 2)])
    return PosePath3D(positions_xyz=xyz, orientations_quat_wxyz=quat_wxyz)


def evo_metrics(truth: np.ndarray, est: np.ndarray, yaw: np.ndarray) -> tuple[float, float]:
    ref_p, est_p = path(truth, yaw), path(est, yaw)
    ape = main_ape.ape(ref_p, est_p, PoseRelation.translation_part, align=False, correct_scale=False)
    ref_p, est_p = path(truth, yaw), path(est, yaw)
    rpe = main_rpe.rpe(
        ref_p, est_p, PoseRelation.translation_part, delta=1, delta_unit=Unit.frames, all_pairs=False, align=False
    )
    return float(ape.stats["rmse"]), float(rpe.stats["rmse"])


def random_walk(rng: np.random.Generator, n: int, step: float) -> np.ndarray:
    start = rng.uniform(0.0, 20.0, size=2)
    return start + np.cumsum(rng.normal(0.0, step, size=(n, 2)), axis=0)


def main() -> None:
    rng = np.random.default_rng(20260101)
    cases = []

    def add(name: str, truth: np.ndarray, est: np.ndarray, yaw: np.ndarray | None = None) -> None:
        yaw = np.zeros(len(truth)) if yaw is None else yaw
        ate, rpe = evo_metrics(truth, est, yaw)
        cases.append(
            {"name": name, "truth": truth.tolist(), "estimate": est.tolist(), "ate_m": ate, "rpe_m": rpe}
        )

    line = np.column_stack([np.linspace(1.0, 3.0, 9), np.full(9, 4.0)])
    add("identical", line, line.copy())
    add("constant_offset", line, line + np.array([3.0, -4.0]))
    add("two_poses", line[:2], line[:2] + np.array([[0.0, 0.0], [0.5, -0.25]]))
    for i in range(12):
        n = int(rng.integers(2, 25))
        truth = random_walk(rng, n, 0.3)
        est = truth + rng.normal(0.0, float(rng.choice([0.01, 0.2, 1.5])), size=truth.shape)
        add(f"noisy_{i}", truth, est)
    for i in range(6):
        # NWM-shaped: 8 poses (the horizon) of a smooth plan against the truth.
        truth = random_walk(rng, 8, 0.25)
        est = truth + np.cumsum(rng.normal(0.0, 0.1, size=truth.shape), axis=0)
        add(f"horizon8_{i}", truth, est)
    for i in range(4):
        n = int(rng.integers(3, 15))
        truth = random_walk(rng, n, 0.4)
        est = truth + rng.normal(0.0, 0.3, size=truth.shape)
        add(f"shared_yaw_{i}", truth, est, yaw=rng.uniform(-np.pi, np.pi, size=n))

    doc = {
        "generator": "scripts/evo/make_vectors.py",
        "evo_version": evo.__version__,
        "numpy_version": np.__version__,
        "definition": "ATE = evo APE translation_part rmse, no alignment; RPE = evo RPE translation_part rmse, delta 1 frame, no alignment",
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    # One case per line keeps the committed file small and its diffs readable.
    head = {k: v for k, v in doc.items() if k != "cases"}
    lines = [json.dumps(head, indent=1)[:-2] + ',\n "cases": [']
    lines.append(",\n".join("  " + json.dumps(c) for c in cases))
    lines.append(" ]\n}\n")
    OUT.write_text("\n".join(lines))
    print(f"wrote {len(cases)} cases to {OUT}")


if __name__ == "__main__":
    main()
