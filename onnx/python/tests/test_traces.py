"""The trace report (python -m plan8_models.traces) on hand-made traces whose answers are known."""

import json
import math

import pytest

from plan8_models import traces


def tick(seed, index, step, pose, goal_world, located, moved, success):
    """A trace line of plan8-sim eval --trace: the goal given in the world, put in the robot
    frame of `pose` as the Rust side does."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = goal_world[0] - pose[0], goal_world[1] - pose[1]
    goal = [c * dx + s * dy, -s * dx + c * dy,
            math.atan2(math.sin(goal_world[2] - pose[2]), math.cos(goal_world[2] - pose[2]))]
    return {"world_seed": seed, "index": index, "step": step, "pose": list(pose), "goal": goal,
            "located": located, "cost": 1.0, "moved": moved, "success": success}


def write(path, ticks):
    path.write_text("".join(json.dumps(t) + "\n" for t in ticks))
    return path


def test_a_scan_episode_carries_the_first_reading_and_a_lost_one_reports_its_closest(tmp_path):
    goal = (2.0, 0.0, math.pi / 2)
    # Episode 0: the locator reads the goal exactly at the start, the robot turns twice in place
    # (0.5 rad each), then reads it 1 m off; the episode is lost, closest 2 m from the goal.
    scan = [
        tick(1, 0, 0, (0.0, 0.0, 0.0), goal, [2.0, 0.0, math.pi / 2], [0.0, 0.0, 0.5], False),
        tick(1, 0, 1, (0.0, 0.0, 0.5), goal, None, [0.0, 0.0, 0.5], False),
    ]
    after = tick(1, 0, 2, (0.0, 0.0, 1.0), goal, None, None, False)
    after["located"] = [after["goal"][0] + 1.0, after["goal"][1], after["goal"][2]]
    # Episode 1: no scan, reached, came within 0.3 m.
    other = [
        tick(1, 1, 0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), [1.0, 0.0, 0.0], [0.5, 0.0, 0.0], True),
        tick(1, 1, 1, (0.7, 0.0, 0.0), (1.0, 0.0, 0.0), [0.3, 0.0, 0.0], None, True),
    ]
    # Lines out of order and split over two files are read back by episode and step.
    a = write(tmp_path / "a.jsonl", [after, other[1]])
    b = write(tmp_path / "b.jsonl", [other[0], *scan])
    r = traces.summarise(traces.load([a, b]))
    assert (r["episodes"], r["reached"], r["lost"]) == (2, 1, 1)
    assert r["lost_closest"] == {"within_0.5_m": 0, "0.5_to_1_m": 0, "farther": 1}
    assert (r["scanned"], r["scanned_reached"]) == (1, 0)
    [row] = r["after_scan"]
    assert row["ticks_after"] == 0 and row["n"] == 1
    # The first reading was exact, and the poses carry it exactly; the fresh one is 1 m off.
    assert row["carried_m_median"] == pytest.approx(0.0, abs=1e-6)
    assert row["carried_rad_median"] == pytest.approx(0.0, abs=1e-6)
    assert row["fresh_m_median"] == pytest.approx(1.0, abs=1e-6)
    assert row["distance_m_median"] == pytest.approx(2.0, abs=1e-6)


def test_a_line_that_is_not_a_trace_is_refused_with_its_place(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"world_seed": 1}\n')
    with pytest.raises(SystemExit, match="bad.jsonl:1"):
        traces.load([bad])
    garbage = tmp_path / "garbage.jsonl"
    garbage.write_text("not json\n")
    with pytest.raises(SystemExit, match="garbage.jsonl:1"):
        traces.load([garbage])
