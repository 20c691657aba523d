"""The camera's end of plan8's protocol (docs/wire.md, section 3) over a pyserial-like port.

`CameraClient` greets the planner, sets the goal, sends observations and returns the planner's
replies, with the retries and resends a lossy link needs. It does no tokenizing: pass tokens
from `plan8_camera.Encoder`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from . import wire
from .wire import (ActionReply, Fault, FaultCode, Goal, Heartbeat, Hello, Observation,
                   PlanStatus, Role, Stats, StatsRequest)


class LinkError(RuntimeError):
    """The planner did not answer in time, or refused us."""


class HandshakeRefused(LinkError):
    """The planner refused our Hello; `fault` says why (docs/wire.md, "Faults")."""

    def __init__(self, fault: Fault):
        super().__init__(f"the planner refused the handshake: {fault.code.name} (detail {fault.detail})")
        self.fault = fault


class GoalRefused(LinkError):
    """The planner refused the goal's tokens."""

    def __init__(self, fault: Fault):
        super().__init__(f"the planner refused the goal: {fault.code.name} (detail {fault.detail})")
        self.fault = fault


@dataclass
class ClientStats:
    """What the client saw on the link."""
    frames_sent: int = 0
    frames_received: int = 0
    frames_rejected: int = 0
    observation_retries: int = 0
    goal_resends: int = 0
    rehandshakes: int = 0
    faults: list = field(default_factory=list)


class CameraClient:
    """One camera session with a planner.

    `port` is anything with pyserial's `read(size)` (waiting up to its `timeout` for data) and
    `write(bytes)`: a `serial.Serial`, or a `plan8_camera.PtyPort` for host simulation.
    """

    #: How long the handshake listens for a refusal after a planner's Hello (seconds).
    HELLO_GRACE_S = 0.25

    def __init__(self, port, *, tokens: int, levels, tokenizer_id: int,
                 retry_after: float = 0.6, reply_timeout: float = 5.0,
                 heartbeat_every: float = 0.5, clock=time.monotonic):
        self.port = port
        self.hello = Hello(wire.PROTOCOL_VERSION, Role.CAMERA, tokens, tuple(levels), tokenizer_id)
        self.retry_after, self.reply_timeout = retry_after, reply_timeout
        self.heartbeat_every = heartbeat_every
        self.clock = clock
        self.decoder = wire.FrameDecoder()
        self.inbox: list = []
        self.seq = 0
        self.goal: Goal | None = None
        self.stats = ClientStats()
        self._t0 = clock()
        self._last_sent = 0.0

    # --- link -----------------------------------------------------------------------------------

    def send(self, msg) -> None:
        """Writes one message as a frame."""
        self.port.write(wire.encode_frame(msg))
        self.stats.frames_sent += 1
        self._last_sent = self.clock()

    def send_raw(self, data: bytes) -> None:
        """Writes bytes as they are (for tests of the planner's robustness)."""
        self.port.write(data)

    def recv(self, timeout: float):
        """The next valid message within `timeout` seconds, else None. Rejected frames are
        counted and skipped; a heartbeat goes out when the client has been quiet for
        `heartbeat_every`, so the planner keeps the link up while we wait."""
        deadline = self.clock() + timeout
        while True:
            if self.inbox:
                return self.inbox.pop(0)
            now = self.clock()
            if now >= deadline:
                return None
            if now - self._last_sent >= self.heartbeat_every:
                self.send(Heartbeat(int((now - self._t0) * 1000) & 0xFFFFFFFF))
            data = self.port.read(4096)
            for item in self.decoder.feed(data):
                if isinstance(item, wire.WireError):
                    self.stats.frames_rejected += 1
                else:
                    self.stats.frames_received += 1
                    self.inbox.append(item)

    # --- protocol -------------------------------------------------------------------------------

    def handshake(self, timeout: float = 30.0) -> Hello:
        """Greets every 500 ms until the planner greets back; returns its Hello. Raises
        HandshakeRefused on a mismatch, LinkError when nobody answers."""
        deadline = self.clock() + timeout
        self.inbox.clear()
        while self.clock() < deadline:
            self.send(self.hello)
            until = min(deadline, self.clock() + 0.5)
            while (left := until - self.clock()) > 0:
                m = self.recv(left)
                if isinstance(m, Hello) and m.role == Role.PLANNER:
                    # A planner that waits for a camera greets every 500 ms, and that Hello
                    # looks like the answer to ours: a refusal of ours may follow it. Listen a
                    # little longer before calling the handshake done.
                    grace = self.clock() + self.HELLO_GRACE_S
                    while (g := grace - self.clock()) > 0:
                        late = self.recv(g)
                        if isinstance(late, Fault) and late.code != FaultCode.UNEXPECTED:
                            self.stats.faults.append(late)
                            raise HandshakeRefused(late)
                    self.seq = 0  # our Hello restarts the planner's count
                    return m
                if isinstance(m, Fault) and m.code != FaultCode.UNEXPECTED:
                    self.stats.faults.append(m)
                    raise HandshakeRefused(m)
        raise LinkError(f"no handshake with the planner within {timeout} s")

    def set_goal(self, tokens, goal_id: int | None = None) -> Goal:
        """Sends the goal and waits for its echo (resending it every `retry_after`)."""
        goal_id = ((self.goal.goal_id if self.goal else 0) + 1) & 0xFFFF if goal_id is None else goal_id
        goal = Goal(goal_id, tuple(int(t) for t in tokens))
        wire.encode_payload(goal)  # refuse bad tokens before anything is sent
        deadline = self.clock() + self.reply_timeout
        while self.clock() < deadline:
            self.send(goal)
            until = min(deadline, self.clock() + self.retry_after)
            while (left := until - self.clock()) > 0:
                m = self.recv(left)
                if m == goal:
                    self.goal = goal
                    return goal
                if isinstance(m, Fault):
                    self.stats.faults.append(m)
                    if m.code in (FaultCode.TOKEN_COUNT, FaultCode.TOKEN_OUT_OF_RANGE):
                        raise GoalRefused(m)
                    if m.code == FaultCode.UNEXPECTED:
                        self._greet_again()
                        break
        raise LinkError(f"the planner did not acknowledge goal {goal_id} within {self.reply_timeout} s")

    def observe(self, tokens, timestamp_ms: int | None = None) -> ActionReply:
        """Sends one observation and returns the reply that answers it: a plan, or a stop.

        Resends the observation when its reply is late, resends the goal when the planner has
        none or plans for another, and greets again when the planner lost the session. Raises
        LinkError when no reply came within `reply_timeout`."""
        self.seq = (self.seq + 1) & 0xFFFF
        if timestamp_ms is None:
            timestamp_ms = int((self.clock() - self._t0) * 1000)
        obs = Observation(self.seq, timestamp_ms & 0xFFFFFFFF, tuple(int(t) for t in tokens))
        wire.encode_payload(obs)
        self.send(obs)
        deadline = self.clock() + self.reply_timeout
        retry_at = self.clock() + self.retry_after
        while (now := self.clock()) < deadline:
            if now >= retry_at:
                self.stats.observation_retries += 1
                self.send(obs)
                retry_at = now + self.retry_after
            m = self.recv(min(deadline, retry_at) - self.clock())
            if isinstance(m, ActionReply) and m.answers_seq == obs.seq:
                if m.status == PlanStatus.STALE_OBSERVATION:
                    continue  # the planner's safe stop while we wait; keep retrying
                if self.goal and m.status != PlanStatus.NO_GOAL and m.goal_id != self.goal.goal_id:
                    self.stats.goal_resends += 1  # our Goal was lost: the plan is for another
                    self.send(self.goal)
                    retry_at = self.clock()
                    continue
                if m.status == PlanStatus.NO_GOAL and self.goal:
                    self.stats.goal_resends += 1
                    self.send(self.goal)
                return m
            if isinstance(m, Fault):
                self.stats.faults.append(m)
                if m.code == FaultCode.UNEXPECTED and m.detail in (wire.FAULT_NOT_READY,
                                                                   wire.FAULT_SESSION_DROPPED):
                    self._greet_again()
                    return self.observe(tokens, timestamp_ms)
                if m.code in (FaultCode.TOKEN_COUNT, FaultCode.TOKEN_OUT_OF_RANGE):
                    raise LinkError(f"the planner refused the observation: {m.code.name} (detail {m.detail})")
        raise LinkError(f"no reply to observation {obs.seq} within {self.reply_timeout} s")

    def planner_stats(self, timeout: float = 2.0) -> Stats:
        """The planner's counters (a StatsRequest, answered in any state)."""
        deadline = self.clock() + timeout
        self.send(StatsRequest())
        while (left := deadline - self.clock()) > 0:
            m = self.recv(left)
            if isinstance(m, Stats):
                return m
        raise LinkError(f"no Stats from the planner within {timeout} s")

    def _greet_again(self) -> None:
        self.stats.rehandshakes += 1
        self.handshake()
        if self.goal:
            self.set_goal(self.goal.tokens, self.goal.goal_id)
