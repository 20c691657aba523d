"""train_world_model's refusals: a clear error before anything is written into --out."""
import pytest

from plan8_models import train_world_model as twm


def test_train_worlds_are_parsed_inclusive_and_kept_inside_the_training_seeds():
    assert twm.parse_train_worlds("0-1499") == (0, 1500)
    assert twm.parse_train_worlds("7-7") == (7, 8)
    for bad in ["5", "10-3", "0-900000", "899999-900001", "a-b", "-3-4"]:
        with pytest.raises(SystemExit):
            twm.parse_train_worlds(bad)


@pytest.mark.parametrize("source", ["--tokenizer", "--encoder"])
def test_a_bad_model_file_is_refused_and_leaves_no_out_folder(tmp_path, source):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"not a model")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        twm.main([source, str(bad), "--preset", "smoke", "--out", str(out)])
    assert str(bad) in str(e.value)
    assert not out.exists()


def refused_before_any_work(tmp_path, flag, value):
    """train_world_model with `flag value` exits naming the flag and writes nothing."""
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        twm.main(["--encoder", str(tmp_path / "none.onnx"), flag, value, "--out", str(out)])
    assert flag in str(e.value)
    assert not out.exists()


def test_out_of_range_train_worlds_are_refused_before_any_work(tmp_path):
    refused_before_any_work(tmp_path, "--train-worlds", "0-950000")


def test_a_bad_mode_mix_is_refused_before_any_work(tmp_path):
    assert twm.check_mode_mix("cruise=20,turn=10,stop=5,strafe=5,reverse=5,arc=55")
    for bad in ["cruise=50", "walk=100", "cruise=x,turn=100", "cruise=50,cruise=50", "cruise"]:
        with pytest.raises(SystemExit):
            twm.check_mode_mix(bad)
    refused_before_any_work(tmp_path, "--mode-mix", "cruise=90")
