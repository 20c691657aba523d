"""Tokens that rank position: a planning-cost objective for the resampler and the proxy that
measures it (issue "closed-loop planning that reaches the goal", item 4).

The planner ranks candidates by the latent L1 distance of their final frame to the goal's
frame. That ranking is only as good as the correlation of token distance with pose distance
between frames of one world. This module has:

- `pose_distance`: the pose oracle's distance, ||dp|| + 0.5 m/rad * |dyaw| (the same weighting
  as `plan8-sim eval --cost pose`);
- `rank_loss`: a pairwise logistic ranking loss on groups of frames from one trajectory: for an
  anchor (a goal) and K other frames, every pair whose pose distances to the anchor differ by
  more than a margin should be ordered the same way by the latent L1 distance (or, with
  `group_targets(..., "pixels")`, their pixel distances: the image cost that plans best);
- `ranking_report`: the proxy: per anchor, the Spearman correlation of a cost (token L1, or
  mean absolute RGB difference) with the pose distance over the frames within a window of the
  same trajectory, and the pose distance of the frame that the cost ranks first (what a
  planner that trusted the cost would pick), averaged over anchors of held-out trajectories.
"""

import numpy as np

YAW_WEIGHT = 0.5  # m per rad, as plan8-sim's pose cost


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def pose_distance(pa, pb):
    """Poses [..., 3] (x, y, yaw) -> ||dp|| + 0.5 |dyaw| [...] (numpy or torch)."""
    d = pb - pa
    if isinstance(d, np.ndarray):
        return np.hypot(d[..., 0], d[..., 1]) + YAW_WEIGHT * np.abs(wrap(d[..., 2]))
    import torch
    yaw = torch.remainder(d[..., 2] + np.pi, 2 * np.pi) - np.pi
    return torch.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + 1e-12) + YAW_WEIGHT * yaw.abs()


def pixel_distance(fa, fb):
    """Frames [..., H, W, 3] (uint8 torch tensors) -> their mean absolute RGB difference in
    [0, 1] [...], the image cost of `plan8-sim eval --cost pixels` up to its scale."""
    return (fa.float() - fb.float()).abs().mean((-3, -2, -1)) / 255


def group_targets(data, g, target="pose"):
    """What `rank_loss` orders the frames of groups `g` ([G, K+1] frame indices, anchor first)
    by: their pose distance (`pose_distance`) or pixel distance (`pixel_distance`) to the
    anchor, [G, K] (torch)."""
    import torch
    if target == "pixels":
        f = torch.from_numpy(data.frames[g])
        return pixel_distance(f[:, :1], f[:, 1:])
    if target == "pose":
        p = torch.from_numpy(data.poses[g])
        return pose_distance(p[:, :1], p[:, 1:])
    raise ValueError(f"rank target {target!r}: pose or pixels")


def group_indices(data, n_groups, k, window, rng):
    """Anchor frames and, for each, k other frames of its trajectory at most `window` steps
    away: [n_groups, k + 1] frame indices, the anchor first."""
    traj = rng.integers(0, len(data.start), n_groups)
    start, length = data.start[traj], data.length[traj]
    a = rng.integers(0, length)
    off = rng.integers(-window, window + 1, (n_groups, k))
    off = np.where(off == 0, 1, off)
    # Clipped at the trajectory's ends: a frame there may be the anchor itself, at pose distance
    # 0, which the loss ranks closest like any other.
    o = np.clip(a[:, None] + off, 0, length[:, None] - 1)
    return np.concatenate([(start + a)[:, None], start[:, None] + o], 1)


def code_l1(codes_a, codes_b):
    """Normalised codes [..., N, D] -> the planner's latent L1: sum over D, mean over N."""
    return (codes_a - codes_b).abs().sum(-1).mean(-1)


def rank_loss(codes, dpose, margin=0.1, temperature=0.1):
    """codes [G, K+1, N, D] (anchor first), dpose [G, K] pose distances of the K frames to the
    anchor. Mean softplus((D_j - D_k) / T) over pairs with dpose_j + margin < dpose_k."""
    import torch.nn.functional as F
    dist = code_l1(codes[:, :1], codes[:, 1:])               # [G, K]
    closer = (dpose[:, :, None] + margin) < dpose[:, None, :]  # j closer than k
    diff = (dist[:, :, None] - dist[:, None, :]) / temperature
    n = closer.sum().clamp(min=1)
    return (F.softplus(diff) * closer).sum() / n


def spread_loss(z, levels, floor=0.4):
    """Keeps the code from collapsing (VICReg's variance term on the FSQ codes): z [F, N, D]
    pre-quantisation latents of F frames; the mean over (token, dimension) of
    relu(floor - std over the frames of the bounded latent / (L // 2))."""
    import torch
    from . import fsq
    b = fsq.bound(z, levels) / fsq.half_width(levels, z)
    return torch.relu(floor - b.std(0)).mean()


def _spearman(x, y):
    rx = np.argsort(np.argsort(x)).astype(np.float64)
    ry = np.argsort(np.argsort(y)).astype(np.float64)
    rx -= rx.mean()
    ry -= ry.mean()
    den = np.sqrt((rx ** 2).sum() * (ry ** 2).sum())
    return float((rx * ry).sum() / den) if den > 0 else 0.0


def ranking_report(data, costs_fn, window=16, stride=4):
    """For anchors every `stride` frames of every trajectory: Spearman of costs_fn(anchor,
    others) with the pose distance over the frames within `window` steps, and the pose
    distance of the cost's first choice against the nearest other frame's. costs_fn(a, idx)
    returns the costs of frames idx against frame a. Returns a dict of means."""
    rho, pick, best = [], [], []
    for s, l in zip(data.start, data.length):
        for a in range(0, l, stride):
            lo, hi = max(0, a - window), min(l, a + window + 1)
            idx = np.array([s + i for i in range(lo, hi) if i != a])
            if len(idx) < 3:
                continue
            d = pose_distance(data.poses[s + a], data.poses[idx])
            c = costs_fn(s + a, idx)
            rho.append(_spearman(c, d))
            pick.append(d[np.argmin(c)])
            best.append(d.min())
    return {"spearman": float(np.mean(rho)), "picked_pose_distance": float(np.mean(pick)),
            "nearest_pose_distance": float(np.mean(best)), "anchors": len(rho)}


def pixel_costs(frames):
    """costs_fn for ranking_report: mean absolute RGB difference (plan8-sim's pixel cost)."""
    def f(a, idx):
        return np.abs(frames[idx].astype(np.int16) - frames[a].astype(np.int16)).mean((1, 2, 3))
    return f


def code_costs(codes):
    """costs_fn for ranking_report: the latent L1 on normalised codes [F, N, D]."""
    def f(a, idx):
        return np.abs(codes[idx] - codes[a]).sum(-1).mean(-1)
    return f
