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


def test_out_of_range_train_worlds_are_refused_before_any_work(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        twm.main(["--encoder", str(tmp_path / "none.onnx"), "--train-worlds", "0-950000",
                  "--out", str(out)])
    assert "--train-worlds" in str(e.value)
    assert not out.exists()
