"""A learned planning cost on the shipped tokens: an embedding of a whole token frame whose L1
distance follows the pose distance between frames of one world.

The latent L1 on FSQ codes ranks frames by position worse than raw pixels do (Spearman with the
pose distance 0.535 against 0.592 on the held-out worlds, `diagnose ranking`), and retraining
the tokenizer to rank better made the world model's job harder (docs/models.md). This keeps the
tokens and the world model and learns the cost instead: phi, an MLP from a frame's normalised
codes [N * 6] to an embedding, trained on frame pairs of the training worlds at most 16 steps
apart so that |phi(a) - phi(b)|_1 regresses their pose distance (||dp|| + 0.5 m/rad |dyaw|,
the evaluation's pose cost). The cost of a predicted frame is then the L1 of its embedding to
the goal's, computed once per plan.

  python -m plan8_models.learned_cost --out docs/experiments/learned-cost/cost_8tok.json

writes the weights as JSON (read by plan8-sim's `eval --dynamics oracle --cost learned
--cost-model FILE`), with the tokenizer id of the encoder it was trained on, a probe (three
frames and their embeddings, which the Rust reader checks at load) and the ranking proxy on the
held-out worlds beside pixels and the latent L1.

Measured (session 17, docs/models.md "A learned cost on the shipped tokens"): the proxy rises
from 0.535 to 0.642 (pixels 0.592), but on oracle dynamics the closed loop reached 41 / 60 with
it, as with the latent L1 (pixels 53 / 60); trained also on the planner's own comparisons
(--candidates, recorded by `plan8-sim eval --dynamics oracle --cost tokens --record-candidates
DIR` on training worlds), 41 / 60, and 44 / 60 with --rank-weight 4 (p ≈ 0.58 against the
latent L1). It is an experiment, not part of the planner.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import data as simdata
from . import export, fsq, metric
from .pipeline import PRESETS, run_encoder

FORMAT = "plan8-learned-cost-v1"


def frame_codes(ids):
    """Token ids [F, N] -> normalised codes [F, N * 6] (float32), as plan8-core's Fsq::code."""
    c = fsq.indices_to_codes(ids)
    return c.reshape(len(ids), -1).astype(np.float32)


def pairs(d, window=16):
    """(anchor, other, pose distance) for every frame and the frames at most `window` steps
    away in its trajectory."""
    a, b, y = [], [], []
    for s, length in zip(d.start, d.length):
        for i in range(length):
            idx = np.array([s + j for j in range(max(0, i - window), min(length, i + window + 1)) if j != i])
            a.append(np.full(len(idx), s + i))
            b.append(idx)
            y.append(metric.pose_distance(d.poses[s + i], d.poses[idx]))
    return np.concatenate(a), np.concatenate(b), np.concatenate(y).astype(np.float32)


class Embedding(torch.nn.Module):
    """phi: Linear, ReLU, Linear."""

    def __init__(self, inputs, hidden, dim):
        super().__init__()
        self.fc = torch.nn.Linear(inputs, hidden)
        self.out = torch.nn.Linear(hidden, dim)

    def forward(self, x):
        return self.out(torch.relu(self.fc(x)))


def load_candidates(folder):
    """A record of `plan8-sim eval --dynamics oracle --cost tokens --record-candidates DIR`:
    (goal codes [P, N*6], candidate codes [P, C, N*6], pose distances [P, C])."""
    folder = Path(folder)
    try:
        g = np.load(folder / "goal_tokens.npy").astype(np.int64)
        c = np.load(folder / "candidate_tokens.npy").astype(np.int64)
        d = np.load(folder / "candidate_pose_distance.npy").astype(np.float32)
    except (OSError, ValueError) as e:
        raise SystemExit(f"--candidates {folder}: {e}") from e
    if c.ndim != 3 or g.shape != (c.shape[0], c.shape[2]) or d.shape != c.shape[:2] or len(g) == 0:
        raise SystemExit(f"--candidates {folder}: shapes {g.shape}, {c.shape}, {d.shape} do not fit "
                         "[plans, N], [plans, C, N], [plans, C]")
    P, C, N = c.shape
    return frame_codes(g), frame_codes(c.reshape(P * C, N)).reshape(P, C, -1), d


def train(codes, a, b, y, hidden, dim, steps, batch, seed, log=print, candidates=None, rank_weight=1.0):
    """Regresses the pose distance of trajectory pairs (codes[a], codes[b], y) by the L1 of
    their embeddings; with `candidates` (load_candidates' triple) also the pose distance of each
    plan's goal and candidates, plus a ranking loss within each plan: for two candidates whose
    distances to the goal differ by more than 0.1 m, softplus((c_near - c_far) / 0.1)."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    c = torch.from_numpy(codes)
    at, bt, yt = torch.from_numpy(a), torch.from_numpy(b), torch.from_numpy(y)
    phi = Embedding(codes.shape[1], hidden, dim)
    opt = torch.optim.AdamW(phi.parameters(), lr=2e-3, weight_decay=1e-4)
    if candidates is not None:
        gc, cc, cd = (torch.from_numpy(x) for x in candidates)
        P, C = cd.shape
    t0 = time.time()
    for step in range(steps):
        i = torch.randint(0, len(at), (batch,), generator=gen)
        pred = (phi(c[at[i]]) - phi(c[bt[i]])).abs().sum(-1)
        loss = torch.nn.functional.smooth_l1_loss(pred, yt[i])
        if candidates is not None:
            p = torch.randint(0, P, (batch // 4,), generator=gen)
            j, k = (torch.randint(0, C, (batch // 4,), generator=gen) for _ in range(2))
            eg = phi(gc[p])
            cj = (eg - phi(cc[p, j])).abs().sum(-1)
            ck = (eg - phi(cc[p, k])).abs().sum(-1)
            dj, dk = cd[p, j], cd[p, k]
            loss = loss + torch.nn.functional.smooth_l1_loss(cj, dj)
            far = (dj - dk).abs() > 0.1
            if far.any():
                sign = torch.sign(dj - dk)[far]
                loss = loss + rank_weight * torch.nn.functional.softplus(-(cj - ck)[far] * sign / 0.1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 500 == 0 or step == steps - 1:
            log(f"  learned cost step {step:5d}/{steps} loss {loss.item():.4f} ({time.time() - t0:.0f} s)")
    phi.eval()
    return phi, time.time() - t0


def embed(cost, ids):
    """The embedding a cost file (its JSON as a dict) gives frames of token ids [F, N], in numpy
    (what plan8-sim's reader computes)."""
    (l0, l1) = cost["layers"]
    w0 = np.asarray(l0["weight"], np.float32).reshape(l0["outputs"], l0["inputs"])
    w1 = np.asarray(l1["weight"], np.float32).reshape(l1["outputs"], l1["inputs"])
    h = np.maximum(frame_codes(np.asarray(ids)) @ w0.T + np.asarray(l0["bias"], np.float32), 0)
    return h @ w1.T + np.asarray(l1["bias"], np.float32)


def ids_of(encoder, d):
    lat = run_encoder(encoder, d.frames)
    return fsq.codes_to_indices(fsq.quantize(torch.from_numpy(lat))).numpy().astype(np.int64)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--encoder", default=str(simdata.repo_root() / "onnx" / "models" / "encoder_8tok.onnx"),
                    help="the f32 encoder whose tokens the cost scores (default: the shipped 8-token one)")
    ap.add_argument("--out", required=True, help="the JSON file to write, e.g. docs/experiments/learned-cost/cost_8tok.json")
    ap.add_argument("--preset", default="full", choices=sorted(PRESETS),
                    help="which preset's training and held-out worlds (default full: 0..500, 900000..900060)")
    ap.add_argument("--hidden", type=int, default=128, help="hidden width of phi (default 128)")
    ap.add_argument("--dim", type=int, default=32, help="embedding size (default 32)")
    ap.add_argument("--steps", type=int, default=3000, help="training steps (default 3000)")
    ap.add_argument("--batch", type=int, default=1024, help="pairs per step (default 1024)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--candidates", help="comma-separated folders of `plan8-sim eval --dynamics oracle --cost tokens "
                    "--record-candidates DIR` on training worlds: also fit the planner's own comparisons")
    ap.add_argument("--rank-weight", type=float, default=1.0,
                    help="with --candidates: weight of the ranking loss within each plan (default 1)")
    args = ap.parse_args(argv)
    for name in ("hidden", "dim", "steps", "batch"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} must be at least 1, got {getattr(args, name)}")
    if not Path(args.encoder).is_file():
        raise SystemExit(f"--encoder {args.encoder}: no such file")
    torch.set_num_threads(2)
    log = lambda s: print(s, flush=True)  # noqa: E731
    t0 = time.time()
    preset = PRESETS[args.preset]
    tr = simdata.load(simdata.make_dataset(preset.train))
    ho = simdata.load(simdata.make_dataset(preset.heldout))
    log(f"encoding {len(tr.frames)} training and {len(ho.frames)} held-out frames with {args.encoder}")
    ids_tr, ids_ho = ids_of(args.encoder, tr), ids_of(args.encoder, ho)
    codes_tr, codes_ho = frame_codes(ids_tr), frame_codes(ids_ho)
    a, b, y = pairs(tr)
    log(f"{len(a)} training pairs from worlds {preset.train.seed_start}..{preset.train.seed_end}")
    cands = None
    if args.candidates:
        parts = [load_candidates(f) for f in args.candidates.split(",")]
        cands = tuple(np.concatenate([p[k] for p in parts]) for k in range(3))
        log(f"{len(cands[2])} recorded plans of {cands[2].shape[1]} candidates from {args.candidates}")
    phi, wall = train(codes_tr, a, b, y, args.hidden, args.dim, args.steps, args.batch, args.seed, log,
                      candidates=cands, rank_weight=args.rank_weight)
    with torch.no_grad():
        emb_ho = phi(torch.from_numpy(codes_ho)).numpy()
        probe_ids = ids_ho[:3]
        probe_emb = phi(torch.from_numpy(frame_codes(probe_ids))).numpy()

    def learned(i, idx):
        return np.abs(emb_ho[idx] - emb_ho[i]).sum(-1)

    proxy = {}
    for name, fn in [("pixels", metric.pixel_costs(ho.frames)),
                     ("latent_l1", metric.code_costs(codes_ho.reshape(len(codes_ho), -1, 6))),
                     ("learned", learned)]:
        r = metric.ranking_report(ho, fn)
        proxy[name] = {"spearman": r["spearman"], "picked_pose_distance_m": r["picked_pose_distance"]}
        log(f"  {name:10s} Spearman with pose distance {r['spearman']:.3f}, pose distance of the first "
            f"choice {r['picked_pose_distance']:.3f} m (nearest {r['nearest_pose_distance']:.3f} m)")
    import onnx
    tok_id = export.metadata(onnx.load(args.encoder, load_external_data=False))["plan8.tokenizer_id"]
    sd = {k: v.detach().numpy() for k, v in phi.state_dict().items()}
    out = {
        "format": FORMAT,
        "tokenizer_id": tok_id,
        "tokens": int(ids_tr.shape[1]),
        "levels": list(fsq.LEVELS),
        "activation": "relu",
        "layers": [
            {"inputs": int(sd["fc.weight"].shape[1]), "outputs": int(sd["fc.weight"].shape[0]),
             "weight": sd["fc.weight"].ravel().tolist(), "bias": sd["fc.bias"].tolist()},
            {"inputs": int(sd["out.weight"].shape[1]), "outputs": int(sd["out.weight"].shape[0]),
             "weight": sd["out.weight"].ravel().tolist(), "bias": sd["out.bias"].tolist()},
        ],
        "probe": {"ids": probe_ids.tolist(), "embeddings": probe_emb.tolist()},
        "training": {"command": "python -m plan8_models.learned_cost " + " ".join(sys.argv[1:] if argv is None else argv),
                     "preset": args.preset, "train_worlds": [preset.train.seed_start, preset.train.seed_end],
                     "pairs": int(len(a)), "window_steps": 16, "hidden": args.hidden, "dim": args.dim,
                     "steps": args.steps, "batch": args.batch, "seed": args.seed, "wall_s": round(wall, 1),
                     "candidates": args.candidates, "rank_weight": args.rank_weight,
                     "candidate_plans": 0 if cands is None else int(len(cands[2]))},
        "proxy_heldout": {"worlds": [preset.heldout.seed_start, preset.heldout.seed_end], **proxy},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out) + "\n")
    log(f"wrote {args.out} ({Path(args.out).stat().st_size} bytes) in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
