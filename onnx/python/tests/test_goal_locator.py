"""The goal locator: its features, training pairs, relative poses and export (a tiny untrained
one), as the Rust side reads them."""

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from plan8_models import fsq
from plan8_models import goal_locator as gl
from plan8_models.data import Trajectories

MODELS = Path(__file__).resolve().parents[2] / "models"


def test_the_graph_computes_the_features_it_documents():
    m = gl.GoalLocator(gl.LocatorConfig(tokens=2, hidden=(8,)))
    ids = torch.tensor([[0, 63999], [12345, 7]])
    a = m.codes(ids)
    digits = fsq.indices_to_digits(ids.numpy()).reshape(2, 12)
    scale = np.tile([2.0 / (l - 1) for l in fsq.LEVELS], 2)
    assert np.allclose(a.numpy(), digits * scale - 1.0)
    # Token 0 is every digit 0 (code -1); 63,999 every digit at its top level (code 1).
    assert torch.all(a[0, :6] == -1) and torch.all(a[0, 6:] == 1)


def test_relative_poses_are_in_the_robot_frame_and_wrap_the_heading():
    p0 = np.array([[1.0, 2.0, np.pi / 2], [0.0, 0.0, 3.0]], np.float32)
    p1 = np.array([[1.0, 3.0, np.pi / 2 + 0.1], [0.0, 0.0, -3.0]], np.float32)
    r = gl.relative_pose(p0, p1)
    # Facing +y, a goal 1 m further along +y is 1 m ahead.
    assert np.allclose(r[0], [1.0, 0.0, 0.1], atol=1e-6)
    assert np.isclose(r[1, 2], 2 * np.pi - 6.0, atol=1e-5)


def test_pairs_are_goal_views_then_near_views_then_frames_of_one_trajectory():
    poses = np.array([[i * 0.1, 0, 0] for i in range(5)] + [[5, 5, 0]] * 3, np.float32)
    goal_poses = poses + np.array([0.5, 0, 0], np.float32)
    d = Trajectories(frames=np.zeros((8, 2, 2, 3), np.uint8), poses=poses,
                     actions=np.zeros((8, 3), np.float32), start=np.array([0, 5]),
                     length=np.array([5, 3]), goal_frames=np.zeros((8, 2, 2, 3), np.uint8),
                     goal_poses=goal_poses, near_frames=np.zeros((8, 2, 2, 3), np.uint8),
                     near_poses=goal_poses + np.array([0, -0.3, 0], np.float32))
    ids = np.arange(8)[:, None].repeat(2, 1)
    now, goal, pose, sections = gl.pairs(ids, d, ids + 100, 2)
    assert sections == {"goal_views": 8, "pairs": 10}
    assert np.array_equal(goal[:8], ids + 100) and np.allclose(pose[:8, 0], 0.5)
    # One step apart: 4 + 2 pairs, never across the trajectories' boundary; two: 3 + 1.
    assert len(pose) == 8 + 6 + 4
    assert np.array_equal(now[8:14, 0], [0, 1, 2, 3, 5, 6])
    assert np.array_equal(goal[8:14, 0], [1, 2, 3, 4, 6, 7])
    assert np.allclose(pose[8:12, 0], 0.1)
    # With near views: each near view with its goal view, which lies 0.3 m to its left.
    now, goal, pose, sections = gl.pairs(ids, d, ids + 100, 2, ids + 200)
    assert list(sections.items()) == [("goal_views", 8), ("near_views", 8), ("pairs", 10)]
    assert np.array_equal(now[8:16], ids + 200) and np.array_equal(goal[8:16], ids + 100)
    assert np.allclose(pose[8:16], [0, 0.3, 0], atol=1e-6)
    assert np.array_equal(now[16:22, 0], [0, 1, 2, 3, 5, 6])


def test_the_export_records_its_outputs_on_the_probe_batch(tmp_path):
    torch.manual_seed(0)
    m = gl.GoalLocator(gl.LocatorConfig(tokens=8, hidden=(16, 16))).eval()
    path = tmp_path / "goal_locator_8tok.onnx"
    gl.export(m, path, "0123456789abcdef")
    model = onnx.load(str(path))
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["plan8.kind"] == "goal_locator" and meta["plan8.tokenizer_id"] == "0123456789abcdef"
    names = {t.name for t in model.graph.initializer}
    assert {"layers.0.weight", "layers.2.bias"} <= names
    recorded = np.array([float(v) for v in meta[gl.REFERENCE_KEY].split(",")]).reshape(gl.PROBE_ROWS, 4)
    now, goal = gl.probe_batch(8, fsq.LEVELS)
    with torch.no_grad():
        expect = m(torch.from_numpy(now), torch.from_numpy(goal)).numpy()
    assert np.allclose(recorded, expect, atol=1e-5)
    out = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        ["pose"], {"now": now, "goal": goal})[0]
    assert out.shape == (gl.PROBE_ROWS, 4)


def test_the_command_refuses_a_file_that_is_not_an_encoder(tmp_path):
    bad = tmp_path / "x.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(SystemExit, match="cannot read it as an ONNX model"):
        gl.main(["--encoder", str(bad), "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match="--steps must be at least 1"):
        gl.main(["--encoder", str(bad), "--steps", "0", "--out", str(tmp_path / "out")])


def test_the_shipped_card_is_what_the_command_writes_from_its_run():
    import json
    run = json.loads((MODELS / "goal_locator_8tok_train.json").read_text())
    assert (MODELS / "goal_locator_8tok.md").read_text() == gl.card(run)
    # The card's parameter count is the shipped weights'.
    sd = torch.load(MODELS / "goal_locator_8tok.pt", weights_only=False)["state_dict"]
    assert f"{sum(v.numel() for v in sd.values()):,} parameters" in gl.card(run)


def test_a_card_of_several_training_ranges_names_them_and_the_flag_that_trains_on_them():
    import json
    run = json.loads((MODELS / "goal_locator_8tok_train.json").read_text())
    train, held = run["data"]
    run["data"] = [train, {**train, "seed_start": 500, "seed_end": 1500}, held]
    card = gl.card(run)
    assert "--train-worlds 0-499,500-1499" in card
    assert "world seeds 0..500 and 500..1500 with goal views" in card
    # The shipped run trained on the preset's worlds: no flag.
    assert "--train-worlds" not in (MODELS / "goal_locator_8tok.md").read_text()


def test_train_worlds_outside_the_training_seeds_are_refused_before_any_work(tmp_path):
    with pytest.raises(SystemExit, match="within the training seeds"):
        gl.main(["--encoder", str(tmp_path / "none.onnx"), "--train-worlds", "0-499,900000-900010",
                 "--out", str(tmp_path / "out")])


def test_a_few_training_steps_run_and_the_errors_split_the_sections():
    r = np.random.default_rng(0)
    now, goal = r.integers(0, 64000, (100, 8)), r.integers(0, 64000, (100, 8))
    pose = r.normal(size=(100, 3)).astype(np.float32)
    m, stats = gl.train(gl.LocatorConfig(hidden=(16,)), gl.LocatorTrainConfig(steps=3, batch=8, log_every=1),
                        now, goal, pose, log=lambda s: None)
    err = gl.errors(m, now, goal, pose, {"goal_views": 50, "near_views": 20, "pairs": 30})
    assert [(k, v["n"]) for k, v in err.items()] == [("goal_views", 50), ("near_views", 20), ("pairs", 30)]
    assert np.isfinite(err["goal_views"]["position_error_median_m"]) and stats["locator_wall_s"] >= 0


def test_the_side_of_a_goal_close_beside_is_scored_on_those_goals_only():
    # Goals 0.5 m left, 0.5 m right and 0.5 m ahead; the last is not beside.
    pose = np.array([[0, 0.5, 0], [0, -0.5, 0], [0.5, 0, 0]], np.float32)

    class Says(torch.nn.Module):
        def forward(self, now, goal):
            return torch.tensor([[0, 0.2, 1, 0], [0, 0.2, 1, 0], [0, -0.2, 1, 0]], dtype=torch.float32)
    ids = np.zeros((3, 8), np.int64)
    e = gl.errors(Says(), ids, ids, pose, {"goal_views": 3})["goal_views"]
    assert (e["beside_n"], e["beside_side_correct"]) == (2, 0.5)
