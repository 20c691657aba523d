"""The ranking audit's analysis on hand-made audit lines."""

import json

import numpy as np
import pytest

from plan8_models import audit


def write_lines(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def line(model, tokens, pose, jump=None, start=(0.0, 0.0, 0.0), goal=(1.0, 0.0, 0.0)):
    n = len(model)
    jump = jump if jump is not None else [[0.1 * i, 0.0, 0.2 * i] for i in range(n)]
    return {"episode": 0, "iteration": 0, "start": list(start), "goal": list(goal), "jump": jump,
            "model": model, "tokens": tokens, "pose": pose}


def test_regrets_are_zero_when_every_cost_agrees_with_the_pose_and_positive_when_the_model_errs(tmp_path):
    f = tmp_path / "a.jsonl"
    pose = [0.9, 0.5, 0.1, 0.7]
    write_lines(f, [line(pose, pose, pose), line([0.1, 0.5, 0.9, 0.7], pose, pose)])
    s = audit.summarise(audit.load(str(f)))
    assert s["iterations"] == 2
    assert s["regret"]["pose"] == 0.0
    assert s["regret"]["tokens"] == 0.0
    # The second iteration's model puts candidate 0 first: 0.9 - 0.1 = 0.8, over 2 iterations.
    assert s["regret"]["model"] == pytest.approx(0.4)
    assert s["regret"]["random"] == pytest.approx(np.mean(pose) - 0.1)


def test_end_poses_compose_the_displacement_in_the_robot_frame():
    e = audit.ends(np.array([1.0, 2.0, np.pi / 2]), np.array([[1.0, 0.0, 0.5]]))
    assert e[0] == pytest.approx([1.0, 3.0, np.pi / 2 + 0.5])


def test_bad_lines_are_refused_with_the_file_and_line(tmp_path):
    f = tmp_path / "bad.jsonl"
    write_lines(f, [line([0.1, 0.2], [0.1], [0.1, 0.2])])
    with pytest.raises(SystemExit, match=r"bad.jsonl:1: candidates of unequal counts"):
        audit.load(str(f))
    f.write_text("not json\n")
    with pytest.raises(SystemExit, match=r"bad.jsonl:1: not an audit line"):
        audit.load(str(f))
    with pytest.raises(SystemExit, match="no file matches"):
        audit.load(str(tmp_path / "none*.jsonl"))


def test_debiasing_recovers_a_bias_that_is_linear_in_the_turn(tmp_path):
    # The model's cost is the exact one minus 0.5 per radian of turn: removing the fitted bias
    # at scale 1 chooses as the exact tokens do.
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(20):
        jump = rng.uniform(-1, 1, size=(16, 3))
        tokens = rng.uniform(0, 2, size=16)
        model = tokens - 0.5 * np.abs(jump[:, 2])
        rows.append(line(model.tolist(), tokens.tolist(), tokens.tolist(), jump=jump.tolist()))
    f = tmp_path / "b.jsonl"
    write_lines(f, rows)
    loaded = audit.load(str(f))
    w, regrets = audit.debias(loaded, loaded, scales=(0.0, 1.0))
    assert w == pytest.approx([-0.5, 0.0, 0.0], abs=1e-9)
    assert regrets[1.0] == 0.0
    assert regrets[0.0] > 0.0
