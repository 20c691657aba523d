"""The master side of a pseudo-terminal pair as a pyserial-like port, for host simulation:
give the planner the slave's path (`plan8-planner --link pty:PATH`) and the client this."""

from __future__ import annotations

import os
import select
import tty


class PtyPort:
    """A pty pair whose master end reads and writes like `serial.Serial` (read(size) waits up
    to `timeout` seconds for the first byte)."""

    def __init__(self, timeout: float = 0.05):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes pass unchanged
        tty.setraw(self.master)
        self.slave_path = os.ttyname(self.slave)
        self.timeout = timeout

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]
        return len(data)

    def read(self, size: int = 1) -> bytes:
        ready, _, _ = select.select([self.master], [], [], self.timeout)
        if not ready:
            return b""
        try:
            return os.read(self.master, max(1, size))
        except OSError:  # the other end closed
            return b""

    @property
    def in_waiting(self) -> int:
        ready, _, _ = select.select([self.master], [], [], 0)
        return 4096 if ready else 0

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
