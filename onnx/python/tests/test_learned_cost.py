"""The learned planning cost (plan8_models.learned_cost) and the file of its experiment
(docs/experiments/learned-cost)."""

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from plan8_models import data as simdata
from plan8_models import export, fsq, learned_cost

ROOT = Path(__file__).resolve().parents[3]
EXPERIMENT = ROOT / "docs" / "experiments" / "learned-cost" / "cost_8tok.json"


def _trajectories(n=2, length=10):
    t = np.arange(length, dtype=np.float32)
    poses = np.concatenate([np.stack([0.2 * t + k, 0 * t, 0.1 * t], 1) for k in range(n)]).astype(np.float32)
    F = len(poses)
    return simdata.Trajectories(np.zeros((F, 2, 2, 3), np.uint8), poses, np.zeros((F, 3), np.float32),
                                np.arange(n) * length, np.full(n, length))


def test_frame_codes_are_the_fsq_codes_token_major():
    ids = np.array([[0, fsq.codebook_size() - 1]])
    c = learned_cost.frame_codes(ids)
    assert c.shape == (1, 12) and c.dtype == np.float32
    assert np.array_equal(c[0, :6], [-1.0] * 6)
    assert np.array_equal(c[0, 6:], [0.75, 0.75, 0.75, 1.0, 1.0, 1.0])


def test_pairs_stay_in_their_trajectory_and_window():
    d = _trajectories()
    a, b, y = learned_cost.pairs(d, window=3)
    traj = lambda i: np.searchsorted(d.start, i, side="right") - 1  # noqa: E731
    assert (traj(a) == traj(b)).all() and (a != b).all() and (np.abs(a - b) <= 3).all()
    # Frame 0 has 3 partners, frame 5 six: every frame is an anchor once per partner.
    assert (a == 0).sum() == 3 and (a == 5).sum() == 6
    assert np.allclose(y[(a == 0) & (b == 1)], 0.2 + 0.5 * 0.1, atol=1e-6)


def test_training_learns_the_pose_distance_of_a_code_that_holds_it():
    # Frames whose first code number is their position: the L1 of a good embedding is |dx|.
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, 512).astype(np.float32)
    codes = np.zeros((512, 48), np.float32)
    codes[:, 0] = x
    a, b = rng.integers(0, 512, 4096), rng.integers(0, 512, 4096)
    y = np.abs(x[a] - x[b]).astype(np.float32)
    phi, _ = learned_cost.train(codes, a, b, y, hidden=16, dim=4, steps=400, batch=256, seed=0,
                                log=lambda s: None)
    with torch.no_grad():
        e = phi(torch.from_numpy(codes)).numpy()
    pred = np.abs(e[a] - e[b]).sum(-1)
    assert np.abs(pred - y).mean() < 0.1 * y.mean()


def test_the_experiments_cost_fits_its_encoder_and_its_probe():
    # The cost was trained on the 8 tokens shipped until session 23, kept in docs/experiments/recon8.
    cost = json.loads(EXPERIMENT.read_text())
    assert cost["format"] == learned_cost.FORMAT and cost["activation"] == "relu"
    enc = onnx.load(str(ROOT / "docs" / "experiments" / "recon8" / "encoder_8tok.onnx"), load_external_data=False)
    assert cost["tokenizer_id"] == export.metadata(enc)["plan8.tokenizer_id"]
    assert cost["tokens"] == 8 and cost["levels"] == list(fsq.LEVELS)
    got = learned_cost.embed(cost, cost["probe"]["ids"])
    assert np.allclose(got, np.asarray(cost["probe"]["embeddings"]), atol=1e-5)
    # The held-out ranking it was shipped for: above the latent L1 and the pixels.
    p = cost["proxy_heldout"]
    assert p["learned"]["spearman"] > p["pixels"]["spearman"] > p["latent_l1"]["spearman"]


def test_candidates_are_read_and_checked(tmp_path):
    np.save(tmp_path / "goal_tokens.npy", np.array([[0, 1]], np.uint16))
    np.save(tmp_path / "candidate_tokens.npy", np.array([[[0, 1], [2, 3], [4, 5]]], np.uint16))
    np.save(tmp_path / "candidate_pose_distance.npy", np.array([[0.0, 1.0, 2.0]], np.float32))
    g, c, d = learned_cost.load_candidates(tmp_path)
    assert g.shape == (1, 12) and c.shape == (1, 3, 12) and d.shape == (1, 3)
    assert np.array_equal(c[0, 0], g[0])
    np.save(tmp_path / "candidate_pose_distance.npy", np.array([[0.0, 1.0]], np.float32))
    with pytest.raises(SystemExit, match="do not fit"):
        learned_cost.load_candidates(tmp_path)
    with pytest.raises(SystemExit, match="candidates"):
        learned_cost.load_candidates(tmp_path / "missing")


def test_the_ranking_loss_orders_a_plans_candidates():
    # Goal and candidates whose first code number is their position; trajectory pairs hold
    # nothing useful (all distances 1), so the order can only come from the candidates.
    rng = np.random.default_rng(1)
    P, C = 64, 8
    x = rng.uniform(-1, 1, (P, C)).astype(np.float32)
    cand = np.zeros((P, C, 48), np.float32)
    cand[..., 0] = x
    goal = np.zeros((P, 48), np.float32)
    codes = rng.uniform(-1, 1, (16, 48)).astype(np.float32)
    a, b = rng.integers(0, 16, 256), rng.integers(0, 16, 256)
    phi, _ = learned_cost.train(codes, a, b, np.ones(256, np.float32), hidden=16, dim=4, steps=300,
                                batch=256, seed=0, log=lambda s: None,
                                candidates=(goal, cand, np.abs(x)))
    with torch.no_grad():
        c = (phi(torch.from_numpy(goal))[:, None] - phi(torch.from_numpy(cand))).abs().sum(-1).numpy()
    order = [np.corrcoef(np.argsort(np.argsort(c[p])), np.argsort(np.argsort(np.abs(x[p]))))[0, 1]
             for p in range(P)]
    assert np.mean(order) > 0.8, np.mean(order)
