"""Simulator datasets: make them with the plan8-sim binary (reproducible from world seeds) and
load them into memory as flat arrays.

The world seed ranges come from sim-host/seeds.json, the one definition the simulator is built
from too: seeds 0..899,999 are for training, 900,000..999,999 for development / held-out
metrics; seeds >= 1,000,000 are the final evaluation's and are refused here.
"""

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np



def repo_root():
    return Path(__file__).resolve().parents[3]


def _seed_ranges():
    """(train, dev, held_out_from) from sim-host/seeds.json, with an error that says where."""
    path = repo_root() / "sim-host" / "seeds.json"
    try:
        s = json.loads(path.read_text())
        train, dev, held = tuple(s["train"]), tuple(s["dev"]), int(s["held_out_from"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise RuntimeError(f"{path}: cannot read plan8's world seed ranges ({e}); "
                           "plan8_models runs from a plan8 checkout") from e
    return train, dev, held


TRAIN_SEEDS, HELDOUT_SEEDS, RESERVED_FROM = _seed_ranges()


def cache_dir():
    return Path(os.environ.get("PLAN8_CACHE", Path.home() / ".cache" / "plan8"))


def sim_binary():
    """The plan8-sim binary: $PLAN8_SIM, else built with cargo into $PLAN8_CACHE/target-host."""
    if os.environ.get("PLAN8_SIM"):
        return Path(os.environ["PLAN8_SIM"])
    target = cache_dir() / "target-host"
    exe = target / "release" / "plan8-sim"
    if not exe.exists():
        print(f"building plan8-sim (cargo build --release -p plan8-sim-host) into {target}", flush=True)
        subprocess.run(["cargo", "build", "--release", "-p", "plan8-sim-host"], cwd=repo_root(),
                       env={**os.environ, "CARGO_TARGET_DIR": str(target)}, check=True)
    return exe


@dataclass
class DataSpec:
    seed_start: int
    seed_end: int
    trajectories_per_world: int
    frames_per_trajectory: int
    mode_mix: str | None = None   # plan8-sim dataset --mode-mix; None: the default mix
    goal_view_steps: int = 0      # plan8-sim dataset --goal-view-steps; 0: no goal views
    near_view_radius: float = 0.0  # plan8-sim dataset --near-view-radius (m); 0: no near views

    def name(self):
        mix = "" if self.mode_mix is None else "_mix" + "-".join(
            kv.split("=")[1] for kv in self.mode_mix.split(","))
        goal = f"_g{self.goal_view_steps}" if self.goal_view_steps else ""
        near = f"_n{self.near_view_radius:g}" if self.near_view_radius else ""
        return (f"s{self.seed_start}-{self.seed_end}_t{self.trajectories_per_world}"
                f"_f{self.frames_per_trajectory}{mix}{goal}{near}")


def make_dataset(spec: DataSpec, root=None):
    """Writes the dataset once (under $PLAN8_CACHE/data/<name>) and returns its folder."""
    if spec.seed_end > RESERVED_FROM:
        raise ValueError(f"world seeds >= {RESERVED_FROM} are reserved for the final evaluation, "
                         f"got {spec.seed_start}..{spec.seed_end}")
    out = Path(root or cache_dir() / "data") / spec.name()
    if (out / "manifest.json").exists():
        return out
    print(f"simulating {spec.name()} -> {out}", flush=True)
    subprocess.run([str(sim_binary()), "dataset", "--seeds", f"{spec.seed_start}..{spec.seed_end}",
                    "--trajectories-per-world", str(spec.trajectories_per_world),
                    "--frames-per-trajectory", str(spec.frames_per_trajectory),
                    *(["--mode-mix", spec.mode_mix] if spec.mode_mix else []),
                    *(["--goal-view-steps", str(spec.goal_view_steps)] if spec.goal_view_steps else []),
                    *(["--near-view-radius", repr(float(spec.near_view_radius))] if spec.near_view_radius else []),
                    "--threads", "2", "--out", str(out)], check=True, stdout=subprocess.DEVNULL)
    return out


@dataclass
class Trajectories:
    """All trajectories of a dataset, concatenated: frame i of trajectory k is
    frames[start[k] + i]; actions[j] goes from frame j to j+1 (invalid at a trajectory end)."""
    frames: np.ndarray   # (F, H, W, 3) uint8
    poses: np.ndarray    # (F, 3) float32
    actions: np.ndarray  # (F, 3) float32, last row of each trajectory zero
    start: np.ndarray    # (K,) int64
    length: np.ndarray   # (K,) int64
    # With goal views (plan8-sim dataset --goal-view-steps K): goal_frames[j] is the view an
    # explorer of its own reached 1..K steps from pose j (goal_poses[j] where), else None.
    goal_frames: np.ndarray | None = None   # (F, H, W, 3) uint8
    goal_poses: np.ndarray | None = None    # (F, 3) float32
    # With near views as well (plan8-sim dataset --near-view-radius R): near_frames[j] is a view
    # within R m of goal view j (near_poses[j] where), else None.
    near_frames: np.ndarray | None = None   # (F, H, W, 3) uint8
    near_poses: np.ndarray | None = None    # (F, 3) float32

    def windows(self, span):
        """Indices f such that frames f..f+span-1 lie in one trajectory."""
        return np.concatenate([s + np.arange(l - span + 1) for s, l in zip(self.start, self.length)])


def load(folder):
    folder = Path(folder)
    m = json.loads((folder / "manifest.json").read_text())
    frames, poses, actions, start, length = [], [], [], [], []
    goal = bool(m.get("goal_view_steps"))
    near = bool(m.get("near_view_radius_m"))
    goal_frames, goal_poses, near_frames, near_poses = [], [], [], []
    n = 0
    for t in m["trajectories"]:
        p = Path(t["path"])
        p = p if p.is_absolute() else folder / p
        f = np.load(p / "frames.npy")
        if goal:
            goal_frames.append(np.load(p / "goal_frames.npy"))
            goal_poses.append(np.load(p / "goal_poses.npy"))
        if near:
            near_frames.append(np.load(p / "near_frames.npy"))
            near_poses.append(np.load(p / "near_poses.npy"))
        a = np.load(p / "actions.npy")
        frames.append(f)
        poses.append(np.load(p / "poses.npy"))
        actions.append(np.concatenate([a, np.zeros((1, 3), np.float32)]))
        start.append(n)
        length.append(len(f))
        n += len(f)
    return Trajectories(np.concatenate(frames), np.concatenate(poses), np.concatenate(actions),
                        np.array(start), np.array(length),
                        np.concatenate(goal_frames) if goal else None,
                        np.concatenate(goal_poses) if goal else None,
                        np.concatenate(near_frames) if near else None,
                        np.concatenate(near_poses) if near else None)
