"""plan8_camera: a camera client for plan8's planner.

A Linux camera board captures an image, turns it into 8 (or 16) tokens with the shipped
encoder in onnxruntime (`Encoder`), and sends them over a serial link to `plan8-planner`
(`CameraClient`), which answers with the robot's next actions. The wire protocol is
docs/wire.md; `wire` implements it (postcard, CRC-32C, COBS).

    from plan8_camera import CameraClient, Encoder, open_port
    enc = Encoder("encoder_8tok.onnx")
    cam = CameraClient(open_port("/dev/ttyUSB0", 115200), tokens=enc.info.tokens,
                       levels=enc.info.levels, tokenizer_id=enc.info.tokenizer_id)
    cam.handshake()
    cam.set_goal(enc.encode(goal_image))
    reply = cam.observe(enc.encode(camera_image))   # reply.actions[0] is the next step
"""

from .client import CameraClient, ClientStats, GoalRefused, HandshakeRefused, LinkError
from .encoder import Encoder, ModelError, TokenizerInfo
from .pty import PtyPort
from .wire import (Action, ActionReply, Fault, FaultCode, Goal, Heartbeat, Hello, Observation,
                   PlanStatus, Role, Stats, StatsRequest, WireError)


def open_port(path: str, baud: int = 115200, timeout: float = 0.05):
    """A serial port (pyserial) with the read timeout the client expects."""
    import serial

    return serial.Serial(path, baud, timeout=timeout)


__all__ = ["Action", "ActionReply", "CameraClient", "ClientStats", "Encoder", "Fault", "FaultCode",
           "Goal", "GoalRefused", "HandshakeRefused", "Heartbeat", "Hello", "LinkError",
           "ModelError", "Observation", "PlanStatus", "PtyPort", "Role", "Stats", "StatsRequest",
           "TokenizerInfo", "WireError", "open_port"]
