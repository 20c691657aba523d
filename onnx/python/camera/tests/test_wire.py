"""The Python wire codec against the specification's test vectors (generated from the Rust code
by core/tests/wire_spec.rs) and against malformed input."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import serial

from plan8_camera import fsq, wire
from plan8_camera.client import CameraClient
from plan8_camera.wire import (Action, ActionReply, Fault, FaultCode, Goal, Heartbeat, Hello,
                               Observation, PlanStatus, Role, Stats, StatsRequest)

ROOT = Path(__file__).resolve().parents[4]
SPEC = ROOT / "docs" / "wire.md"
TOKENS8 = (0, 1, 255, 256, 4096, 32000, 63999, 7)


def vectors():
    """name -> (payload, crc, frame) from docs/wire.md."""
    text = SPEC.read_text()
    out = {}
    for m in re.finditer(r"#### `([^`]+)`\n\n```text\nmessage .*\npayload (.*)\ncrc32c  (.*)\nframe   (.*)\n```", text):
        name, *hexes = m.groups()
        out[name] = tuple(bytes.fromhex(h) for h in hexes)
    return out


def test_the_spec_has_vectors_of_every_message_and_the_protocol_version():
    v = vectors()
    assert len(v) == 15, sorted(v)
    assert f"Protocol version {wire.PROTOCOL_VERSION};" in SPEC.read_text()
    assert f"the longest frame is {wire.MAX_FRAME_LEN} bytes" in SPEC.read_text()
    kinds = {type(wire.decode_frame(f[:-1])) for _, _, f in v.values()}
    assert kinds == {Hello, Observation, Goal, ActionReply, Heartbeat, Fault, StatsRequest, Stats}


@pytest.mark.parametrize("name", sorted(vectors()))
def test_every_vector_decodes_and_reencodes_to_the_same_bytes(name):
    payload, crc, frame = vectors()[name]
    assert frame[-1] == 0 and 0 not in frame[:-1]
    msg = wire.decode_frame(frame[:-1])
    assert wire.encode_payload(msg) == payload
    assert wire.crc32c(payload).to_bytes(4, "little") == crc
    assert wire.encode_frame(msg) == frame


def test_messages_built_in_python_are_the_vectors():
    v = vectors()
    levels = (8, 8, 8, 5, 5, 5)
    built = {
        "hello-camera": Hello(2, Role.CAMERA, 8, levels, 0x123456789ABCDEF0),
        "observation-8": Observation(1, 250, TOKENS8),
        "observation-8-wrapping": Observation(65535, 2**32 - 1, (63999,) * 8),
        "goal-8": Goal(1, TOKENS8),
        "action-planned-1": ActionReply(1, 1, PlanStatus.PLANNED, 0.5, (Action(0.25, 0.0, -0.125),)),
        "action-stop-stale": ActionReply(9, 1, PlanStatus.STALE_OBSERVATION, 0.0),
        "heartbeat": Heartbeat(500),
        "fault-token-count": Fault(FaultCode.TOKEN_COUNT, 16),
        "stats-request": StatsRequest(),
    }
    for name, msg in built.items():
        assert wire.encode_frame(msg) == v[name][2], name
        assert wire.decode_frame(v[name][2][:-1]) == msg, name


def test_crc32c_check_value():
    assert wire.crc32c(b"123456789") == 0xE3069283


def _frame_with_payload(payload: bytes) -> bytes:
    from cobs import cobs
    return cobs.encode(payload + wire.crc32c(payload).to_bytes(4, "little")) + b"\x00"


def test_the_decoder_rejects_corruption_and_resynchronises_at_the_next_delimiter():
    good = wire.encode_frame(Observation(3, 750, TOKENS8))
    from cobs import cobs
    raw = bytearray(cobs.decode(good[:-1]))
    raw[5] ^= 0x10  # a token bit flipped on the link, CRC unchanged
    flipped = cobs.encode(bytes(raw))
    stream = (b"\x13\x37\xff\x00" + bytes(flipped) + b"\x00\x00"
              + _frame_with_payload(b"\xc8\x01\x01")  # variant 200: no such message
              + _frame_with_payload(b"\x04\xf4\x03\x99")  # a heartbeat with a trailing byte
              + _frame_with_payload(b"\x01\x01")  # an observation cut short
              + b"\x55" * 500 + b"\x00"  # longer than any frame
              + good)
    out = wire.FrameDecoder().feed(stream)
    errors = [type(o) for o in out if isinstance(o, wire.WireError)]
    assert errors == [wire.CobsError, wire.CrcError, wire.MalformedError, wire.MalformedError,
                      wire.MalformedError, wire.FrameOverflowError]
    assert out[-1] == Observation(3, 750, TOKENS8)


def test_out_of_range_fields_are_refused_before_anything_is_sent():
    for bad in (Observation(70000, 0, TOKENS8), Observation(1, 0, TOKENS8[:7]),
                Goal(1, (1 << 16,) * 8), Heartbeat(-1)):
        with pytest.raises(ValueError):
            wire.encode_frame(bad)
    with pytest.raises(wire.MalformedError):
        wire.decode_payload(b"\x04\xff\xff\xff\xff\x7f")  # a u32 varint past 32 bits


def test_fsq_matches_the_reference_vectors_of_plan8_core():
    d = json.loads((ROOT / "core" / "tests" / "data" / "fsq_vectors.json").read_text())
    z = np.array(d["latent_bits"], dtype=np.uint32).view(np.float32)
    got = fsq.quantize(z, d["levels"])
    same = (got == np.array(d["indices"])).mean()
    # numpy's float32 tanh and libm's may round differently at exact ties (fsq.py).
    assert same >= 0.999, same
    with pytest.raises(ValueError, match="NaN"):
        fsq.quantize(np.full((1, 6), np.nan, dtype=np.float32))


def test_the_client_speaks_through_a_pyserial_port():
    port = serial.serial_for_url("loop://", timeout=0.05)
    cam = CameraClient(port, tokens=8, levels=(8, 8, 8, 5, 5, 5), tokenizer_id=1)
    cam.send(Heartbeat(7))
    assert cam.recv(1.0) == Heartbeat(7)
    assert cam.stats.frames_received == 1


def test_the_command_line_explains_a_missing_encoder(tmp_path, capsys):
    from plan8_camera.__main__ import main
    assert main(["--port", "/dev/null", "--encoder", str(tmp_path / "none.onnx"), "stats"]) == 1
    assert "none.onnx: no such encoder file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "docs/wire.md" in capsys.readouterr().out
