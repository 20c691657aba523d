"""Reference CEM planner over the world model, in plain numpy around a world-model backend.

The NWM/CompACT protocol (DESIGN.md, "CEM planning", "MaskGIT sampling"): population 80,
top-5 elites, 1 iteration, 3 stochastic rollouts per candidate, horizon 8 steps of 0.25 s,
straight-line candidates (u_x, u_y, phi): H-1 actions (u_x/H, u_y/H, 0), then
(u_x/H, u_y/H, phi); initial mean (1, 0, 0), std (1.5, 1.0, 0.3); per-step bounds
dx in [-0.25, 0.5], dy in [-0.25, 0.25], dyaw in [-0.5, 0.5] (u bounds are H times those).
Each rollout step is S MaskGIT calls (cosine schedule, temperature and Gumbel noise annealed
t(1-r), g(1-r)), history masked floor(0.2 N) tokens per frame, redrawn per call. The cost is
the L1 distance between normalised FSQ codes of the final predicted frame and the goal's,
mean over tokens. All 240 rollouts are one batch per call.

Backends: `TorchBackend` (PyTorch eager, a .pt checkpoint) and `OrtBackend` (onnxruntime,
the exported .onnx). CLI:
  python -m plan8_models.planner --models onnx/models --tokens 8 --backend ort
"""

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import fsq


@dataclass
class PlannerConfig:
    population: int = 80
    elites: int = 5
    iterations: int = 1
    rollouts: int = 3
    horizon: int = 8
    steps: int = 4                 # MaskGIT steps per rollout step (8 for 16 tokens)
    temperature: float = 1.0
    gumbel: float = 1.0
    history_mask_ratio: float = 0.2
    mean: tuple = (1.0, 0.0, 0.0)
    std: tuple = (1.5, 1.0, 0.3)
    step_min: tuple = (-0.25, -0.25, -0.5)
    step_max: tuple = (0.5, 0.25, 0.5)
    levels: tuple = fsq.LEVELS


class OrtBackend:
    """onnxruntime's CPU provider, `threads` intra-op threads, all graph optimisations; its
    worker threads spin between calls only when `spinning` (faster per call, but a spinning
    thread holds a core that the planner's own sampling then waits for)."""

    def __init__(self, path, threads=2, spinning=False):
        import onnxruntime as ort
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
        self.session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        self.meta = self.session.get_modelmeta().custom_metadata_map
        refuse_goal_conditioned(path, self.meta.get("plan8.goal_in_history") == "1")

    def __call__(self, history, action, targets):
        return self.session.run(["logits"], {"history": history, "action": action, "targets": targets})[0]


def refuse_goal_conditioned(path, goal_in_history):
    """This reference planner feeds a plain history: a goal-conditioned world model
    (train_world_model --goal-view, plan8.goal_in_history) would plan on a past frame where it
    expects the goal, so it is refused (plan8-sim eval --models plans with one)."""
    if goal_in_history:
        raise ValueError(f"{path}: a goal-conditioned world model (plan8.goal_in_history); the Python "
                         "reference planner does not put the goal in the history: plan with plan8-sim eval")


class TorchBackend:
    def __init__(self, path, threads=2):
        import torch
        from .world_model import WorldModel, WorldModelConfig
        torch.set_num_threads(threads)
        ck = torch.load(str(path), map_location="cpu", weights_only=False)
        cfg = WorldModelConfig(**ck["config"])
        refuse_goal_conditioned(path, cfg.goal_in_history)
        self.model = WorldModel(cfg).eval()
        self.model.load_state_dict(ck["state_dict"])
        self.torch = torch

    def __call__(self, history, action, targets):
        t = self.torch
        with t.inference_mode():
            return self.model(t.from_numpy(history), t.from_numpy(action), t.from_numpy(targets)).numpy()


def masked_after(step, steps, n, masked_before=None):
    """Cosine schedule: tokens still masked after MaskGIT step `step` (0 after the last), at
    least one fewer than before the step (as plan8-core's MaskGitConfig::masked_after)."""
    if step >= steps - 1:
        return 0
    r = (step + 1) / steps
    k = int(math.floor(n * math.cos(math.pi / 2 * r)))
    return min(k, (n if masked_before is None else masked_before) - 1)


def log_softmax(x):
    x = x - x.max(-1, keepdims=True)
    return x - np.log(np.exp(x).sum(-1, keepdims=True))


def sample_categorical(logits, temperature, rng):
    """logits [..., L] -> (choice [...], log-prob of the choice under the tempered softmax)."""
    if temperature <= 0:
        lp = log_softmax(logits)
        k = lp.argmax(-1)
    else:
        lp = log_softmax(logits / temperature)
        g = rng.gumbel(size=lp.shape)
        k = (lp + g).argmax(-1)
    return k, np.take_along_axis(lp, k[..., None], -1)[..., 0]


def maskgit_sample(model, history, action, cfg: PlannerConfig, rng):
    """One next frame for each of B rollouts. history [B,tau,N] int64, action [B,3] f32."""
    B, tau, N = history.shape
    mask_id = fsq.codebook_size(cfg.levels)
    k_hist = int(math.floor(cfg.history_mask_ratio * N))
    basis = fsq.basis(cfg.levels)
    targets = np.full((B, N), mask_id, np.int64)
    masked_now = N
    for s in range(cfg.steps):
        h = history.copy()
        if k_hist:
            pos = rng.random((B, tau, N)).argsort(-1)[..., :k_hist]
            np.put_along_axis(h, pos, mask_id, -1)
        logits = model(h, action, targets)
        r = (s + 1) / cfg.steps
        temp, noise = cfg.temperature * (1 - r), cfg.gumbel * (1 - r)
        was_masked = targets == mask_id
        if logits.shape[-1] == mask_id:      # joint head
            tok, logp = sample_categorical(logits, temp, rng)
        else:                                 # factorized head: one categorical per dimension
            tok, logp, start = 0, 0.0, 0
            for L, b in zip(cfg.levels, basis):
                d, lp = sample_categorical(logits[..., start:start + L], temp, rng)
                tok, logp, start = tok + d * b, logp + lp, start + L
        conf = np.where(was_masked, logp + noise * rng.gumbel(size=logp.shape), np.inf)
        targets = np.where(was_masked, tok, targets)
        keep = masked_after(s, cfg.steps, N, masked_now)
        masked_now = keep
        if keep:
            order = np.argsort(conf, axis=-1, kind="stable")[:, :keep]
            np.put_along_axis(targets, order, mask_id, -1)
    return targets


def candidate_actions(u, cfg: PlannerConfig):
    """Straight-line candidates u [P,3] = (u_x, u_y, phi) -> per-step actions [P,H,3]."""
    H = cfg.horizon
    a = np.repeat((np.stack([u[:, 0] / H, u[:, 1] / H, np.zeros(len(u))], -1))[:, None], H, 1)
    a[:, -1, 2] = u[:, 2]
    return a.astype(np.float32)


def latent_l1(ids, goal_ids, levels=fsq.LEVELS):
    """Mean over tokens of the L1 distance between normalised FSQ codes. ids [..., N]."""
    return np.abs(fsq.indices_to_codes(ids, levels) - fsq.indices_to_codes(goal_ids, levels)).sum(-1).mean(-1)


def plan(model, history_ids, goal_ids, cfg: PlannerConfig, seed=0):
    """history_ids [tau,N], goal_ids [N] -> dict with the best (u_x, u_y, phi), its actions,
    its cost, and the number of world-model calls."""
    rng = np.random.default_rng(seed)
    H, P, M = cfg.horizon, cfg.population, cfg.rollouts
    lo = np.array([cfg.step_min[0] * H, cfg.step_min[1] * H, cfg.step_min[2]])
    hi = np.array([cfg.step_max[0] * H, cfg.step_max[1] * H, cfg.step_max[2]])
    mean, std = np.array(cfg.mean, float), np.array(cfg.std, float)
    calls = 0
    for _ in range(cfg.iterations):
        u = np.clip(mean + std * rng.standard_normal((P, 3)), lo, hi)
        acts = np.repeat(candidate_actions(u, cfg), M, 0)                # [P*M,H,3]
        hist = np.repeat(history_ids[None].astype(np.int64), P * M, 0)   # [P*M,tau,N]
        for k in range(H):
            nxt = maskgit_sample(model, hist, np.ascontiguousarray(acts[:, k]), cfg, rng)
            hist = np.concatenate([hist[:, 1:], nxt[:, None]], 1)
            calls += cfg.steps
        cost = latent_l1(hist[:, -1], goal_ids[None], cfg.levels).reshape(P, M).mean(1)
        elite = np.argsort(cost, kind="stable")[:cfg.elites]
        mean, std = u[elite].mean(0), u[elite].std(0)
        best = int(np.argmin(cost))
        result = {"u": u[best].tolist(), "cost": float(cost[best]), "actions": candidate_actions(u[best:best + 1], cfg)[0]}
    result["calls"] = calls
    return result


def encode_ids(encoder_path, frames):
    import onnxruntime as ort
    import torch
    s = ort.InferenceSession(str(encoder_path), providers=["CPUExecutionProvider"])
    lat = s.run(["latents"], {"image": frames})[0]
    return fsq.latents_to_indices(torch.from_numpy(lat)).numpy()


def integrate(actions):
    """Robot-frame per-step actions [H,3] -> poses [H,3] relative to the start (x, y, yaw)."""
    x = y = th = 0.0
    out = []
    for dx, dy, dth in actions:
        x += math.cos(th) * dx - math.sin(th) * dy
        y += math.sin(th) * dx + math.cos(th) * dy
        th += dth
        out.append((x, y, th))
    return np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=str(Path(__file__).resolve().parents[2] / "models"))
    ap.add_argument("--tokens", type=int, default=8)
    ap.add_argument("--backend", choices=["ort", "torch", "both"], default="both")
    ap.add_argument("--precision", choices=["f32", "int8"], default="f32")
    ap.add_argument("--dataset", help="plan8-sim dataset folder (default: held-out seeds 900000..900004)")
    ap.add_argument("--trajectory", type=int, default=0)
    ap.add_argument("--start", type=int, default=10, help="index of the current frame")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    from . import data as simdata
    folder = args.dataset or simdata.make_dataset(simdata.DataSpec(simdata.HELDOUT_SEEDS[0], simdata.HELDOUT_SEEDS[0] + 4, 1, 64))
    d = simdata.load(folder)
    m = Path(args.models)
    tau, H = 4, 8
    s0 = d.start[args.trajectory] + args.start
    if args.start < tau - 1 or args.start + H >= d.length[args.trajectory]:
        raise SystemExit(f"--start must be in {tau - 1}..{d.length[args.trajectory] - H - 1}")
    frames = d.frames[s0 - tau + 1:s0 + 1]
    goal = d.frames[s0 + H:s0 + H + 1]
    enc = m / f"encoder_{args.tokens}tok{'' if args.precision == 'f32' else '_int8'}.onnx"
    hist_ids, goal_ids = encode_ids(enc, frames), encode_ids(enc, goal)[0]
    cfg = PlannerConfig(steps=4 if args.tokens <= 8 else 8)
    truth = d.actions[s0:s0 + H]
    backends = ["ort", "torch"] if args.backend == "both" else [args.backend]
    for b in backends:
        wm = m / f"world_model_{args.tokens}tok{'' if args.precision == 'f32' else '_int8'}.onnx"
        model = OrtBackend(wm) if b == "ort" else TorchBackend(m / f"world_model_{args.tokens}tok.pt")
        times = []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            res = plan(model, hist_ids, goal_ids, cfg, seed=args.seed + r)
            times.append(time.perf_counter() - t0)
        p_hat, p_true = integrate(res["actions"]), integrate(truth)
        ate = float(np.sqrt((np.linalg.norm(p_hat[:, :2] - p_true[:, :2], axis=1) ** 2).mean()))
        print(json.dumps({"backend": b, "precision": args.precision if b == "ort" else "f32",
                          "plan_latency_ms": round(1000 * min(times), 1), "calls": res["calls"],
                          "u": [round(v, 3) for v in res["u"]], "cost": round(res["cost"], 4),
                          "true_u": [round(float(truth[:, 0].sum()), 3), round(float(truth[:, 1].sum()), 3),
                                     round(float(truth[:, 2].sum()), 3)],
                          "ate_m": round(ate, 3)}))


if __name__ == "__main__":
    main()
