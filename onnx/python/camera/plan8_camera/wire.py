"""plan8's wire protocol (docs/wire.md): postcard messages, CRC-32C and COBS framing.

Encoding and decoding are pure functions over bytes; `FrameDecoder` collects a byte stream
into messages. Every decode error is a `WireError` subclass, never another exception.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields
from enum import IntEnum

import cobs.cobs as _cobs
import crc32c as _crc32c

PROTOCOL_VERSION = 2
MAX_PLAN_STEPS = 16
MAX_LEVELS = 8
#: Longest frame on the wire, delimiter included (docs/wire.md, above the test vectors).
MAX_FRAME_LEN = 211
CRC_BYTES = 4


class WireError(ValueError):
    """A frame or payload that is not a message of this protocol."""


class CrcError(WireError):
    """The frame's CRC did not match: it was corrupted on the link."""


class CobsError(WireError):
    """The bytes between two delimiters were not valid COBS."""


class MalformedError(WireError):
    """The CRC matched but the payload is no message (unknown variant, short, trailing bytes)."""


class FrameOverflowError(WireError):
    """A frame grew past MAX_FRAME_LEN before its delimiter."""


class Role(IntEnum):
    CAMERA = 0
    PLANNER = 1


class PlanStatus(IntEnum):
    PLANNED = 0
    NO_GOAL = 1
    HISTORY_FILLING = 2
    STALE_OBSERVATION = 3
    PLANNER_ERROR = 4


class FaultCode(IntEnum):
    PROTOCOL_VERSION = 0
    TOKEN_COUNT = 1
    LEVELS = 2
    TOKENIZER_ID = 3
    TOKEN_OUT_OF_RANGE = 4
    UNEXPECTED = 5


#: `Fault(UNEXPECTED, detail)` details the planner sends (docs/wire.md, "Faults").
FAULT_NOT_READY, FAULT_ACTION_FROM_CAMERA, FAULT_WRONG_ROLE, FAULT_SESSION_DROPPED = 0, 1, 2, 3


@dataclass(frozen=True)
class Hello:
    protocol_version: int
    role: Role
    token_count: int
    levels: tuple[int, ...]
    tokenizer_id: int


@dataclass(frozen=True)
class Observation:
    seq: int
    timestamp_ms: int
    tokens: tuple[int, ...]


@dataclass(frozen=True)
class Goal:
    goal_id: int
    tokens: tuple[int, ...]


@dataclass(frozen=True)
class Action:
    """One control step in the robot frame: metres forward, metres left, radians CCW."""
    dx_m: float
    dy_m: float
    dyaw_rad: float


@dataclass(frozen=True)
class ActionReply:
    answers_seq: int
    goal_id: int
    status: PlanStatus
    cost: float
    actions: tuple[Action, ...] = ()

    @property
    def is_stop(self) -> bool:
        return self.status != PlanStatus.PLANNED


@dataclass(frozen=True)
class Heartbeat:
    uptime_ms: int


@dataclass(frozen=True)
class Fault:
    code: FaultCode
    detail: int


@dataclass(frozen=True)
class StatsRequest:
    pass


@dataclass(frozen=True)
class Stats:
    """The planner's counters (docs/wire.md; plan8_core::wire::NodeStats), in wire order."""
    frames_ok: int = 0
    crc_failures: int = 0
    decode_failures: int = 0
    faults_sent: int = 0
    observations: int = 0
    superseded: int = 0
    plans: int = 0
    late_plans: int = 0
    stale_stops: int = 0
    replays: int = 0
    old_observations: int = 0
    stops: int = 0
    link_downs: int = 0
    link_timeouts: int = 0
    session_drops: int = 0
    goals: int = 0
    last_plan_us: int = 0


Message = Hello | Observation | Goal | ActionReply | Heartbeat | Fault | StatsRequest | Stats
_INDEX = {Hello: 0, Observation: 1, Goal: 2, ActionReply: 3, Heartbeat: 4, Fault: 5,
          StatsRequest: 6, Stats: 7}
_STATS_FIELDS = [f.name for f in fields(Stats)]

# --- encoding ---------------------------------------------------------------------------------


def _varint(value: int, bits: int) -> bytes:
    if not 0 <= value < (1 << bits):
        raise ValueError(f"{value} does not fit an unsigned {bits}-bit integer")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _tokens(tokens) -> bytes:
    tokens = tuple(int(t) for t in tokens)
    if len(tokens) not in (8, 16):
        raise ValueError(f"a token frame holds 8 or 16 tokens, not {len(tokens)}")
    if not all(0 <= t <= 0xFFFF for t in tokens):
        raise ValueError("tokens are 16-bit")
    return bytes([0 if len(tokens) == 8 else 1]) + struct.pack(f"<{len(tokens)}H", *tokens)


def _u8(v: int) -> bytes:
    if not 0 <= v <= 0xFF:
        raise ValueError(f"{v} does not fit a u8")
    return bytes([v])


def encode_payload(msg: Message) -> bytes:
    """The postcard payload of `msg` (no CRC, no COBS)."""
    try:
        out = bytearray(_varint(_INDEX[type(msg)], 32))
    except KeyError:
        raise TypeError(f"not a plan8 message: {msg!r}") from None
    if isinstance(msg, Hello):
        if len(msg.levels) > MAX_LEVELS:
            raise ValueError(f"at most {MAX_LEVELS} FSQ levels")
        out += _varint(msg.protocol_version, 16) + _varint(int(msg.role), 32)
        out += _u8(msg.token_count) + _varint(len(msg.levels), 32)
        out += b"".join(_u8(l) for l in msg.levels) + _varint(msg.tokenizer_id, 64)
    elif isinstance(msg, Observation):
        out += _varint(msg.seq, 16) + _varint(msg.timestamp_ms, 32) + _tokens(msg.tokens)
    elif isinstance(msg, Goal):
        out += _varint(msg.goal_id, 16) + _tokens(msg.tokens)
    elif isinstance(msg, ActionReply):
        if len(msg.actions) > MAX_PLAN_STEPS:
            raise ValueError(f"at most {MAX_PLAN_STEPS} actions")
        out += _varint(msg.answers_seq, 16) + _varint(msg.goal_id, 16)
        out += _varint(int(msg.status), 32) + struct.pack("<f", msg.cost)
        out += _varint(len(msg.actions), 32)
        out += b"".join(struct.pack("<3f", a.dx_m, a.dy_m, a.dyaw_rad) for a in msg.actions)
    elif isinstance(msg, Heartbeat):
        out += _varint(msg.uptime_ms, 32)
    elif isinstance(msg, Fault):
        out += _varint(int(msg.code), 32) + _varint(msg.detail, 32)
    elif isinstance(msg, Stats):
        out += b"".join(_varint(getattr(msg, n), 32) for n in _STATS_FIELDS)
    return bytes(out)


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of `data`."""
    return _crc32c.crc32c(data)


def encode_frame(msg: Message) -> bytes:
    """`msg` as one frame: COBS(payload ‖ CRC-32C little endian) ‖ 0x00."""
    payload = encode_payload(msg)
    return _cobs.encode(payload + crc32c(payload).to_bytes(CRC_BYTES, "little")) + b"\x00"


# --- decoding ---------------------------------------------------------------------------------


class _Reader:
    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise MalformedError("payload ends inside a field")
        b = self.data[self.pos:self.pos + n]
        self.pos += n
        return b

    def u8(self) -> int:
        return self.take(1)[0]

    def varint(self, bits: int) -> int:
        value, shift = 0, 0
        max_bytes = (bits + 6) // 7
        for _ in range(max_bytes):
            b = self.u8()
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                if value >= 1 << bits:
                    raise MalformedError(f"varint exceeds {bits} bits")
                return value
        raise MalformedError(f"varint longer than a {bits}-bit integer takes")

    def enum(self, cls):
        i = self.varint(32)
        try:
            return cls(i)
        except ValueError:
            raise MalformedError(f"{cls.__name__} has no variant {i}") from None

    def f32(self) -> float:
        return struct.unpack("<f", self.take(4))[0]

    def tokens(self) -> tuple[int, ...]:
        kind = self.varint(32)
        if kind not in (0, 1):
            raise MalformedError(f"Tokens has no variant {kind}")
        n = 8 if kind == 0 else 16
        return struct.unpack(f"<{n}H", self.take(2 * n))

    def length(self, cap: int) -> int:
        n = self.varint(32)
        if n > cap:
            raise MalformedError(f"list of {n} items; at most {cap}")
        return n


def decode_payload(payload: bytes) -> Message:
    """The message in a postcard payload; raises MalformedError."""
    r = _Reader(payload)
    kind = r.varint(32)
    if kind == 0:
        version, role, count = r.varint(16), r.enum(Role), r.u8()
        levels = tuple(r.u8() for _ in range(r.length(MAX_LEVELS)))
        msg = Hello(version, role, count, levels, r.varint(64))
    elif kind == 1:
        msg = Observation(r.varint(16), r.varint(32), r.tokens())
    elif kind == 2:
        msg = Goal(r.varint(16), r.tokens())
    elif kind == 3:
        seq, goal, status, cost = r.varint(16), r.varint(16), r.enum(PlanStatus), r.f32()
        actions = tuple(Action(r.f32(), r.f32(), r.f32()) for _ in range(r.length(MAX_PLAN_STEPS)))
        msg = ActionReply(seq, goal, status, cost, actions)
    elif kind == 4:
        msg = Heartbeat(r.varint(32))
    elif kind == 5:
        msg = Fault(r.enum(FaultCode), r.varint(32))
    elif kind == 6:
        msg = StatsRequest()
    elif kind == 7:
        msg = Stats(**{n: r.varint(32) for n in _STATS_FIELDS})
    else:
        raise MalformedError(f"no message has variant index {kind}")
    if r.pos != len(payload):
        raise MalformedError(f"{len(payload) - r.pos} bytes after the message")
    return msg


def decode_frame(frame: bytes) -> Message:
    """The message in one frame without its delimiter; raises a WireError."""
    try:
        raw = _cobs.decode(frame)
    except _cobs.DecodeError as e:
        raise CobsError(f"not valid COBS: {e}") from None
    if len(raw) < CRC_BYTES:
        raise CrcError("frame shorter than its CRC")
    payload, crc = raw[:-CRC_BYTES], raw[-CRC_BYTES:]
    if crc32c(payload).to_bytes(CRC_BYTES, "little") != crc:
        raise CrcError("frame failed its CRC check")
    return decode_payload(payload)


@dataclass
class FrameDecoder:
    """Collects a byte stream into frames; drops whatever it holds at every 0x00."""
    capacity: int = MAX_FRAME_LEN - 1
    _buf: bytearray = field(default_factory=bytearray)
    _overflowed: bool = False

    def feed(self, data: bytes) -> list[Message | WireError]:
        """Every message (or the WireError of every rejected frame) that `data` completes."""
        out: list[Message | WireError] = []
        for b in data:
            if b != 0:
                if len(self._buf) < self.capacity:
                    self._buf.append(b)
                else:
                    self._overflowed = True
                continue
            frame, overflowed = bytes(self._buf), self._overflowed
            self._buf.clear()
            self._overflowed = False
            if overflowed:
                out.append(FrameOverflowError("frame longer than MAX_FRAME_LEN"))
            elif frame:
                try:
                    out.append(decode_frame(frame))
                except WireError as e:
                    out.append(e)
        return out
