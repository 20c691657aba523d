"""The reference planner: schedule, parametrisation, cost, and both backends."""

import numpy as np

from plan8_models import fsq, planner


def test_cosine_schedule_for_8_and_16_tokens():
    assert [planner.masked_after(s, 4, 8) for s in range(4)] == [7, 5, 3, 0]
    assert [planner.masked_after(s, 8, 16) for s in range(8)] == [15, 14, 13, 11, 8, 6, 3, 0]


def test_straight_line_candidates_turn_only_at_the_last_step():
    a = planner.candidate_actions(np.array([[2.0, -0.8, 0.3]]), planner.PlannerConfig())
    assert a.shape == (1, 8, 3)
    assert np.allclose(a[0, :, 0], 0.25) and np.allclose(a[0, :, 1], -0.1)
    assert np.allclose(a[0, :-1, 2], 0) and np.isclose(a[0, -1, 2], 0.3)


def test_latent_l1_is_zero_for_equal_frames_and_uses_normalised_codes():
    ids = np.array([[0, 63999]])
    assert planner.latent_l1(ids, ids) == 0
    # digit 0 -> 7 of an 8-level dim is 1.75 in codes (-1 -> 0.75); token 1 is unchanged
    assert np.isclose(planner.latent_l1(np.array([[7, 0]]), np.array([[0, 0]])), 1.75 / 2)


def test_greedy_maskgit_gives_the_same_tokens_on_torch_and_onnxruntime(tiny):
    cfg = planner.PlannerConfig(temperature=0.0, gumbel=0.0, history_mask_ratio=0.0)
    rng = np.random.default_rng(0)
    hist = rng.integers(0, 64000, (16, 4, 8)).astype(np.int64)
    act = rng.normal(size=(16, 3)).astype(np.float32) * 0.2
    ort_b = planner.OrtBackend(tiny["dir"] / "wm_factorized.onnx")
    th_b = planner.TorchBackend(tiny["dir"] / "wm.pt")
    a = planner.maskgit_sample(ort_b, hist, act, cfg, np.random.default_rng(1))
    b = planner.maskgit_sample(th_b, hist, act, cfg, np.random.default_rng(1))
    assert np.array_equal(a, b) and (a < fsq.codebook_size()).all()


def test_plan_makes_32_batched_calls_and_respects_bounds(tiny):
    calls = []
    be = planner.OrtBackend(tiny["dir"] / "wm_factorized.onnx")

    def model(h, a, t):
        calls.append(len(t))
        return be(h, a, t)

    rng = np.random.default_rng(3)
    cfg = planner.PlannerConfig()
    res = planner.plan(model, rng.integers(0, 64000, (4, 8)), rng.integers(0, 64000, 8), cfg)
    assert res["calls"] == 32 and calls == [240] * 32
    a = res["actions"]
    assert (a >= np.array(cfg.step_min) - 1e-6).all() and (a <= np.array(cfg.step_max) + 1e-6).all()
    assert np.isfinite(res["cost"])


def test_joint_head_sampling_runs(tiny):
    cfg = planner.PlannerConfig()
    be = planner.OrtBackend(tiny["dir"] / "wm_joint.onnx")
    rng = np.random.default_rng(4)
    out = planner.maskgit_sample(be, rng.integers(0, 64000, (2, 4, 8)).astype(np.int64),
                                 np.zeros((2, 3), np.float32), cfg, rng)
    assert out.shape == (2, 8) and (out < 64000).all()


def test_the_reference_planner_refuses_a_goal_conditioned_world_model(tmp_path):
    import pytest
    import torch

    from plan8_models import export
    from plan8_models.planner import OrtBackend, TorchBackend
    from plan8_models.world_model import WorldModel, WorldModelConfig

    cfg = WorldModelConfig(d=8, depth=1, heads=2, goal_in_history=True)
    wm = WorldModel(cfg)
    export.export_world_model(wm, tmp_path / "goal.onnx", "0123456789abcdef")
    torch.save({"config": cfg.__dict__, "state_dict": wm.state_dict()}, tmp_path / "goal.pt")
    for backend, name in ((OrtBackend, "goal.onnx"), (TorchBackend, "goal.pt")):
        with pytest.raises(ValueError, match="goal-conditioned"):
            backend(tmp_path / name)
