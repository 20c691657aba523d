"""The camera client against the real plan8-planner (the shipped 8-token world model) over a
pty pair: handshake, goal, plans, refusals, bad input, a burst, and the counters over the wire.

The planner binary is $PLAN8_PLANNER, else the release build in
$PLAN8_CACHE/target-host (scripts/py-smoke.sh builds it before pytest runs)."""

import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from plan8_camera import (CameraClient, Encoder, FaultCode, HandshakeRefused, PlanStatus,
                          PtyPort, wire)
from plan8_camera.wire import ActionReply, Fault, Hello, Observation

ROOT = Path(__file__).resolve().parents[4]
MODELS = ROOT / "onnx" / "models"


def planner_binary() -> Path:
    if os.environ.get("PLAN8_PLANNER"):
        return Path(os.environ["PLAN8_PLANNER"])
    cache = Path(os.environ.get("PLAN8_CACHE", Path.home() / ".cache" / "plan8"))
    return cache / "target-host" / "release" / "plan8-planner"


@pytest.fixture(scope="module")
def encoder():
    return Encoder(MODELS / "encoder_8tok.onnx")


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    exe = planner_binary()
    if not exe.is_file():
        pytest.fail(f"{exe} does not exist: build it with `cargo build --release -p "
                    "plan8-firmware-host --bin plan8-planner` or set PLAN8_PLANNER")
    port = PtyPort()
    log = tmp_path_factory.mktemp("planner") / "stderr.log"
    with open(log, "wb") as err:
        # A long staleness bound: a loaded test machine must not turn plans into stale stops.
        proc = subprocess.Popen(
            [str(exe), "--link", f"pty:{port.slave_path}", "--world-model",
             str(MODELS / "world_model_8tok.onnx"), "--stale-ms", "10000", "--log-level", "debug",
             "--run-seconds", "600"], stdout=subprocess.DEVNULL, stderr=err)
    yield port, proc, log
    proc.terminate()
    proc.wait(10)
    port.close()


def client(planner, encoder, **kw):
    port, proc, log = planner
    assert proc.poll() is None, f"plan8-planner exited: {log.read_text()[-2000:]}"
    return CameraClient(port, tokens=encoder.info.tokens, levels=encoder.info.levels,
                        tokenizer_id=encoder.info.tokenizer_id, reply_timeout=20.0, **kw)


def images(n, seed):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(n)]


def replies(cam, seconds):
    """Every message the planner sends for `seconds`."""
    out, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        m = cam.recv(left)
        if m is not None:
            out.append(m)
    return out


def test_1_counters_before_the_handshake_then_goal_and_plans(planner, encoder):
    cam = client(planner, encoder)
    s = cam.planner_stats(timeout=30.0)  # the planner may still be loading its model
    assert s.frames_ok >= 1 and s.observations == 0
    hello = cam.handshake()
    assert (hello.protocol_version, hello.token_count, hello.tokenizer_id) == (
        wire.PROTOCOL_VERSION, 8, encoder.info.tokenizer_id)
    goal, *frames = [encoder.encode(im) for im in images(5, 0)]
    cam.set_goal(goal)
    statuses = [cam.observe(f) for f in frames]
    assert [r.status for r in statuses] == [PlanStatus.HISTORY_FILLING] * 3 + [PlanStatus.PLANNED]
    plan = statuses[-1]
    assert len(plan.actions) == 1 and plan.goal_id == cam.goal.goal_id
    a = plan.actions[0]
    assert -0.25 <= a.dx_m <= 0.5 and abs(a.dy_m) <= 0.25 and abs(a.dyaw_rad) <= 0.5, a
    s = cam.planner_stats()
    assert (s.goals, s.observations, s.plans) == (1, 4, 1), s


def test_2_bad_input_is_refused_or_dropped_and_the_planner_goes_on(planner, encoder):
    cam = client(planner, encoder)
    cam.handshake()
    goal, *frames = [encoder.encode(im) for im in images(5, 1)]
    cam.set_goal(goal)
    before = cam.planner_stats()
    good = wire.encode_frame(Observation(cam.seq + 1, 0, frames[0]))
    cam.send_raw(b"\x13\x37\xff\x00")  # garbage: COBS fails
    cam.send_raw(good[:10] + b"\x00")  # truncated: CRC fails
    cam.send_raw(b"\x01" * 10_000 + b"\x00")  # 10 KB without a delimiter: overflow
    flipped = bytearray(good)
    flipped[8] ^= 0x04
    cam.send_raw(bytes(flipped))  # one bit flipped: CRC (or COBS) fails
    cam.send(Observation(cam.seq + 1, 0, (64000,) + frames[0][1:]))  # token out of range
    cam.send(Observation(cam.seq + 1, 0, frames[0] * 2))  # 16 tokens to an 8-token planner
    cam.send(ActionReply(1, 1, PlanStatus.PLANNED, 0.0))  # only the planner sends actions
    faults = [m for m in replies(cam, 1.0) if isinstance(m, Fault)]
    assert [(f.code, f.detail) for f in faults] == [
        (FaultCode.TOKEN_OUT_OF_RANGE, 64000), (FaultCode.TOKEN_COUNT, 16),
        (FaultCode.UNEXPECTED, wire.FAULT_ACTION_FROM_CAMERA)]
    after = cam.planner_stats()
    assert after.observations == before.observations, "refused observations are not kept"
    assert after.crc_failures + after.decode_failures >= before.crc_failures + before.decode_failures + 4
    assert after.faults_sent == before.faults_sent + 3
    # Still in session: the history is full, so an observation is planned at once.
    assert cam.observe(frames[1]).status == PlanStatus.PLANNED


def test_3_mismatched_handshakes_are_refused_with_the_fault_that_names_them(planner, encoder):
    info = encoder.info
    wrong_id = client(planner, encoder)
    wrong_id.hello = Hello(wire.PROTOCOL_VERSION, wire.Role.CAMERA, 8, info.levels,
                           info.tokenizer_id ^ 1)
    with pytest.raises(HandshakeRefused) as e:
        wrong_id.handshake(timeout=10.0)
    assert e.value.fault == Fault(FaultCode.TOKENIZER_ID, (info.tokenizer_id ^ 1) & 0xFFFFFFFF)
    old = client(planner, encoder)
    old.hello = Hello(1, wire.Role.CAMERA, 8, info.levels, info.tokenizer_id)
    with pytest.raises(HandshakeRefused) as e:
        old.handshake(timeout=10.0)
    assert e.value.fault == Fault(FaultCode.PROTOCOL_VERSION, 1)
    # Before a handshake, an observation is refused with "not ready".
    cam = client(planner, encoder)
    cam.send(Observation(1, 0, encoder.encode(images(1, 2)[0])))
    assert Fault(FaultCode.UNEXPECTED, wire.FAULT_NOT_READY) in replies(cam, 1.0)
    assert cam.handshake().role == wire.Role.PLANNER
    assert cam.planner_stats().session_drops >= 1, "the refused Hello dropped the session"


def test_4_a_burst_is_answered_once_on_its_newest_observation(planner, encoder):
    cam = client(planner, encoder)
    cam.handshake()
    goal, *frames = [encoder.encode(im) for im in images(25, 3)]
    cam.set_goal(goal)
    for f in frames[:4]:
        cam.observe(f)
    before = cam.planner_stats()
    first = cam.seq + 1
    burst = b"".join(wire.encode_frame(Observation(first + i, 1000 + i, f))
                     for i, f in enumerate(frames[4:]))
    cam.send_raw(burst)
    newest = first + len(frames[4:]) - 1
    got = [m for m in replies(cam, 6.0) if isinstance(m, ActionReply)]
    answered = [(r.answers_seq, r.status) for r in got]
    assert answered[-1] == (newest, PlanStatus.PLANNED), answered
    assert len(got) <= 2, f"a burst of {len(frames[4:])} costs at most two plans: {answered}"
    after = cam.planner_stats()
    assert after.observations - before.observations == len(frames[4:])
    assert after.superseded - before.superseded >= len(frames[4:]) - 2
    assert after.plans - before.plans == len(got)
