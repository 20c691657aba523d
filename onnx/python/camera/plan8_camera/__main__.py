"""Command line: talk to plan8-planner from a camera board.

    python -m plan8_camera --port /dev/ttyUSB0 --encoder encoder_8tok.onnx stats
    python -m plan8_camera --port /dev/ttyUSB0 --encoder encoder_8tok.onnx \\
        plan --goal goal.png frame1.png frame2.png ...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import CameraClient, Encoder, LinkError, ModelError, open_port


def _image(path: Path) -> np.ndarray:
    if path.suffix == ".npy":
        return np.load(path)
    try:
        from PIL import Image
    except ImportError:
        raise SystemExit(f"{path}: reading {path.suffix} images needs pillow (or pass .npy arrays)")
    return np.asarray(Image.open(path).convert("RGB"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m plan8_camera",
        description="A camera client for plan8-planner: greets it over a serial port, sends the "
        "goal image's and camera images' tokens (encoded by the shipped encoder in onnxruntime) "
        "and prints the planned actions. Protocol: docs/wire.md.")
    ap.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    ap.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    ap.add_argument("--encoder", required=True, type=Path,
                    help="encoder ONNX file (e.g. onnx/models/encoder_8tok.onnx); its tokenizer "
                    "id must be the planner's world model's")
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("stats", help="print the planner's counters (works before the handshake)")
    p = sub.add_parser("plan", help="set a goal image, then send each image as an observation "
                       "and print the reply")
    p.add_argument("--goal", required=True, type=Path, help="the goal image (PNG, or .npy HxWx3 uint8)")
    p.add_argument("images", nargs="+", type=Path, help="camera images, in order")
    args = ap.parse_args(argv)
    try:
        enc = Encoder(args.encoder)
        cam = CameraClient(open_port(args.port, args.baud), tokens=enc.info.tokens,
                           levels=enc.info.levels, tokenizer_id=enc.info.tokenizer_id)
        if args.cmd == "stats":
            for k, v in vars(cam.planner_stats()).items():
                print(f"{k:18} {v}")
            return 0
        hello = cam.handshake()
        print(f"planner greeted: protocol {hello.protocol_version}, {hello.token_count} tokens", file=sys.stderr)
        cam.set_goal(enc.encode(_image(args.goal)))
        for path in args.images:
            r = cam.observe(enc.encode(_image(path)))
            acts = " ".join(f"({a.dx_m:+.3f} m, {a.dy_m:+.3f} m, {a.dyaw_rad:+.3f} rad)" for a in r.actions)
            print(f"{path.name}: {r.status.name.lower()} cost {r.cost:.3f} {acts}")
        return 0
    except (ModelError, LinkError, ValueError, OSError) as e:
        print(f"plan8_camera: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
