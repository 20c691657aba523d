"""The planning-cost ranking loss and its proxy (plan8_models.metric)."""

import numpy as np
import pytest
import torch

from plan8_models import data as simdata
from plan8_models import metric


def _trajectories(n=2, length=20, seed=0):
    """Straight trajectories with a slow turn; frames are unused by the metric functions."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        t = np.arange(length, dtype=np.float32)
        poses.append(np.stack([0.2 * t, 0.05 * t ** 1.2, 0.03 * t], 1) + rng.normal(0, 1e-3, (length, 3)))
    poses = np.concatenate(poses).astype(np.float32)
    F = len(poses)
    return simdata.Trajectories(np.zeros((F, 2, 2, 3), np.uint8), poses, np.zeros((F, 3), np.float32),
                                np.arange(n) * length, np.full(n, length))


def test_pose_distance_weighs_yaw_half_a_metre_per_radian_and_wraps():
    a = np.array([0.0, 0.0, 3.1])
    b = np.array([3.0, 4.0, -3.1])
    d = metric.pose_distance(a, b)
    assert abs(d - (5.0 + 0.5 * (2 * np.pi - 6.2))) < 1e-6
    t = metric.pose_distance(torch.tensor(a), torch.tensor(b))
    assert abs(float(t) - d) < 1e-6


def test_group_indices_stay_in_the_anchors_trajectory_and_window():
    data = _trajectories()
    g = metric.group_indices(data, 200, 5, 3, np.random.default_rng(1))
    assert g.shape == (200, 6)
    traj = np.searchsorted(data.start, g, side="right") - 1
    assert (traj == traj[:, :1]).all()
    assert (np.abs(g[:, 1:] - g[:, :1]) <= 3).all()
    inner = (g[:, :1] >= data.start[traj[:, :1]] + 3) & (g[:, :1] < data.start[traj[:, :1]] + 17)
    assert (g[inner[:, 0], 1:] != g[inner[:, 0], :1]).all()  # only clipped at the ends


def test_rank_loss_is_small_when_code_distance_follows_pose_distance_and_large_when_reversed():
    dpose = torch.tensor([[0.2, 1.0, 2.0, 3.0]])
    codes = torch.zeros(1, 5, 1, 6)
    codes[0, 1:, 0, 0] = dpose[0]         # code L1 to the anchor = pose distance
    good = metric.rank_loss(codes, dpose)
    codes[0, 1:, 0, 0] = dpose[0].flip(0)
    bad = metric.rank_loss(codes, dpose)
    assert good < 0.01 < 5 < bad


def test_a_gradient_step_on_the_rank_loss_orders_the_codes_by_pose():
    torch.manual_seed(0)
    dpose = torch.tensor([[0.2, 1.0, 2.0, 3.0]] * 4)
    codes = torch.randn(4, 5, 2, 6, requires_grad=True)
    opt = torch.optim.SGD([codes], lr=0.05)
    first = None
    for _ in range(200):
        loss = metric.rank_loss(codes, dpose)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    dist = metric.code_l1(codes[:, :1], codes[:, 1:]).detach()
    assert loss.item() < 0.2 * first
    assert (dist.argsort(1) == torch.arange(4)).all(), dist


def test_ranking_report_is_perfect_for_the_pose_cost_and_worse_for_a_shuffled_one():
    data = _trajectories()
    exact = metric.ranking_report(data, lambda a, idx: metric.pose_distance(data.poses[a], data.poses[idx]),
                                  window=5, stride=2)
    assert exact["spearman"] > 0.999
    assert abs(exact["picked_pose_distance"] - exact["nearest_pose_distance"]) < 1e-9
    rng = np.random.default_rng(0)
    noise = metric.ranking_report(data, lambda a, idx: rng.random(len(idx)), window=5, stride=2)
    assert noise["spearman"] < 0.5
    assert noise["picked_pose_distance"] > exact["picked_pose_distance"]
    assert exact["anchors"] == noise["anchors"] == 20


def test_spread_loss_is_high_for_a_collapsed_code_and_zero_for_a_spread_one():
    from plan8_models import fsq
    collapsed = torch.zeros(64, 8, 6)
    spread = torch.randn(64, 8, 6, generator=torch.Generator().manual_seed(0)) * 3
    assert metric.spread_loss(collapsed, fsq.LEVELS) > 0.35
    assert metric.spread_loss(spread, fsq.LEVELS) < 0.02
    z = collapsed.clone().requires_grad_(True)
    metric.spread_loss(z + 0.01 * torch.randn(64, 8, 6), fsq.LEVELS).backward()
    assert z.grad.abs().sum() > 0


def test_a_file_that_is_not_a_tokenizer_checkpoint_is_refused_with_its_name(tmp_path):
    import pytest

    from plan8_models.train_tokenizer import load_tokenizer
    bad = tmp_path / "not_a_checkpoint.pt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(SystemExit, match="not_a_checkpoint.pt: not a checkpoint"):
        load_tokenizer(bad)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, str(other))
    with pytest.raises(SystemExit, match="expected the keys"):
        load_tokenizer(other)


def test_group_targets_are_pose_or_pixel_distances_to_the_anchor():
    data = _trajectories()
    data.frames[:] = np.random.default_rng(1).integers(0, 256, data.frames.shape, dtype=np.uint8)
    g = np.array([[0, 1, 2], [3, 3, 5]])
    pose = metric.group_targets(data, g, "pose")
    assert torch.allclose(pose, metric.pose_distance(torch.from_numpy(data.poses[g[:, :1]]),
                                                     torch.from_numpy(data.poses[g[:, 1:]])))
    pix = metric.group_targets(data, g, "pixels")
    assert pix.shape == (2, 2)
    assert pix[1, 0] == 0                      # the anchor itself
    want = np.abs(data.frames[1].astype(np.float64) - data.frames[0]).mean() / 255
    assert abs(float(pix[0, 0]) - want) < 1e-6
    assert ((pix >= 0) & (pix <= 1)).all()
    with pytest.raises(ValueError):
        metric.group_targets(data, g, "tokens")
