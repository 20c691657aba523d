"""Dataset specs: names of cached datasets (a default-mix name must never change, or every
cache and card that names one would point elsewhere)."""

import pytest

from plan8_models.data import DataSpec, make_dataset


def test_default_mix_keeps_the_historic_name_and_a_mix_gets_its_own():
    assert DataSpec(0, 500, 2, 64).name() == "s0-500_t2_f64"
    mixed = DataSpec(0, 500, 2, 64, "cruise=45,turn=20,stop=5,strafe=25,reverse=5")
    assert mixed.name() == "s0-500_t2_f64_mix45-20-5-25-5"


def test_reserved_seeds_are_refused(tmp_path):
    with pytest.raises(ValueError, match="reserved"):
        make_dataset(DataSpec(999_990, 1_000_001, 1, 10), root=tmp_path)


def test_seed_ranges_are_the_ones_the_simulator_is_built_from():
    # sim-host/seeds.json is the one definition: sim-host's build script makes its constants
    # from it, this package reads it; the ranges must follow each other without overlap.
    import json

    from plan8_models import data

    s = json.loads((data.repo_root() / "sim-host" / "seeds.json").read_text())
    assert data.TRAIN_SEEDS == tuple(s["train"])
    assert data.HELDOUT_SEEDS == tuple(s["dev"])
    assert data.RESERVED_FROM == s["held_out_from"]
    assert data.TRAIN_SEEDS[1] <= data.HELDOUT_SEEDS[0] < data.HELDOUT_SEEDS[1] <= data.RESERVED_FROM


def test_a_spec_with_goal_views_gets_its_own_name():
    assert DataSpec(0, 500, 2, 64, goal_view_steps=12).name() == "s0-500_t2_f64_g12"
    assert DataSpec(0, 500, 2, 64, "cruise=45,turn=20,stop=5,strafe=25,reverse=5",
                    12).name() == "s0-500_t2_f64_mix45-20-5-25-5_g12"


def test_near_views_get_their_own_name_and_load_beside_their_goal_views(tmp_path):
    import numpy as np

    from plan8_models.data import load
    spec = DataSpec(0, 1, 1, 6, goal_view_steps=3, near_view_radius=1.0)
    assert spec.name() == "s0-1_t1_f6_g3_n1"
    d = load(make_dataset(spec, root=tmp_path))
    assert d.near_frames.shape == d.goal_frames.shape and d.near_poses.shape == (6, 3)
    gap = np.linalg.norm(d.near_poses[:, :2] - d.goal_poses[:, :2], axis=1)
    assert np.all(gap <= 1.0 + 1e-5) and np.any(gap > 0.05)
    # A dataset without them loads without them.
    plain = load(make_dataset(DataSpec(0, 1, 1, 6, goal_view_steps=3), root=tmp_path))
    assert plain.near_frames is None and np.array_equal(plain.goal_frames, d.goal_frames)
