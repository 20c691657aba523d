"""The jump world model's training windows: composed displacements and the frames that far ahead."""
import numpy as np

from plan8_models import train_world_model as twm
from plan8_models.data import Trajectories


def test_compose_follows_the_heading_reached_so_far():
    # A quarter turn, then 0.5 m forward: the step goes to the robot's left, heading kept.
    steps = np.array([[[0.0, 0.0, np.pi / 2], [0.5, 0.0, 0.0]]], np.float32)
    np.testing.assert_allclose(twm.compose(steps), [[0.0, 0.5, np.pi / 2]], atol=1e-6)
    # Eight turns of 0.5 rad add up without wrapping; straight steps add up.
    np.testing.assert_allclose(twm.compose(np.tile([[[0.0, 0.0, 0.5]]], (1, 8, 1)))[0, 2], 4.0, atol=1e-6)
    np.testing.assert_allclose(twm.compose(np.tile([[[0.25, 0.1, 0.0]]], (1, 4, 1))), [[1.0, 0.4, 0.0]],
                               atol=1e-6)


def _two_trajectories():
    # Frames 0..5 and 6..9; frame i's tokens are all i, each action moves 0.1 m forward.
    length = np.array([6, 4])
    n = int(length.sum())
    actions = np.tile(np.array([[0.1, 0.0, 0.0]], np.float32), (n, 1))
    actions[[5, 9]] = 0  # the last row of a trajectory
    data = Trajectories(np.zeros((n, 1, 1, 3), np.uint8), np.zeros((n, 3), np.float32), actions,
                        np.array([0, 6]), length)
    ids = np.repeat(np.arange(n)[:, None], 8, 1)
    return ids, data


def test_jump_windows_stay_inside_a_trajectory_and_target_k_steps_ahead():
    ids, data = _two_trajectories()
    hist, act, tgt = twm.jump_windows(ids, data, tau=2, k=3)
    # Windows need tau + k = 5 frames of one trajectory: starts 0 and 1 of the first only.
    np.testing.assert_array_equal(hist[:, :, 0], [[0, 1], [1, 2]])
    np.testing.assert_array_equal(tgt[:, 0], [4, 5])
    np.testing.assert_allclose(act, [[0.3, 0.0, 0.0]] * 2, atol=1e-6)
    # One step ahead is the one-step window: every start of both trajectories, the action as
    # commanded at the newest history frame, the frame after it.
    hist, act, tgt = twm.jump_windows(ids, data, tau=2, k=1)
    np.testing.assert_array_equal(hist[:, :, 0], [[0, 1], [1, 2], [2, 3], [3, 4], [6, 7], [7, 8]])
    np.testing.assert_array_equal(tgt[:, 0], [2, 3, 4, 5, 8, 9])
    np.testing.assert_array_equal(act, data.actions[[1, 2, 3, 4, 7, 8]])


def test_training_windows_of_a_jump_model_hold_every_jump_up_to_k():
    ids, data = _two_trajectories()
    hist, act, tgt = twm.training_windows(ids, data, tau=2, jump_steps=3)
    # k = 1: 4 + 2 windows, k = 2: 3 + 1, k = 3: 2 + 0.
    assert len(tgt) == len(act) == len(hist) == 12
    ahead = tgt[:, 0] - hist[:, -1, 0]
    np.testing.assert_array_equal(np.bincount(ahead), [0, 6, 4, 2])
    np.testing.assert_allclose(act[:, 0], 0.1 * ahead, atol=1e-6)
    # A one-step model trains on one-step windows only.
    assert len(twm.training_windows(ids, data, tau=2, jump_steps=0)[2]) == 6


def test_a_goal_conditioned_models_windows_hold_the_newest_frames_goal_view_in_the_oldest_slot():
    ids, data = _two_trajectories()
    goal_ids = 100 + ids  # the goal view taken from frame i has tokens 100 + i
    hist, act, tgt = twm.jump_windows(ids, data, tau=3, k=2, goal_ids=goal_ids)
    plain = twm.jump_windows(ids, data, tau=3, k=2)
    # Slot 0 is the view from the newest history frame; the rest, the action and the target
    # are the plain window's.
    np.testing.assert_array_equal(hist[:, 0, 0], 100 + plain[0][:, -1, 0])
    np.testing.assert_array_equal(hist[:, 1:], plain[0][:, 1:])
    np.testing.assert_array_equal(act, plain[1])
    np.testing.assert_array_equal(tgt, plain[2])
    windows = twm.training_windows(ids, data, tau=3, jump_steps=2, goal_ids=goal_ids)
    np.testing.assert_array_equal(windows[0][:, 0, 0], 100 + windows[0][:, -1, 0])


def test_a_goal_conditioned_model_refuses_to_train_or_score_without_goal_views():
    import pytest
    from plan8_models.world_model import WorldModelConfig

    ids, data = _two_trajectories()
    cfg = WorldModelConfig(d=8, heads=2, depth=1, goal_in_history=True)
    with pytest.raises(ValueError, match="goal"):
        twm.train(cfg, twm.WorldModelTrainConfig(steps=1, batch=2), ids, data, log=lambda s: None)
