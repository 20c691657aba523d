"""The shipped encoder in onnxruntime: camera bytes to tokens (onnx/CONTRACT.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import fsq


class ModelError(ValueError):
    """The ONNX file is missing, unreadable, or not a plan8 encoder."""


@dataclass(frozen=True)
class TokenizerInfo:
    """What the handshake announces: tokens per frame, FSQ levels and the tokenizer id."""
    tokens: int
    levels: tuple[int, ...]
    tokenizer_id: int
    image_hw: tuple[int, int]


class Encoder:
    """Runs an encoder of plan8's model contract v1 and quantises its latents."""

    def __init__(self, path, threads: int = 1):
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: no such encoder file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelError(f"{path}: cannot load the model: {e}") from None
        meta = self.session.get_modelmeta().custom_metadata_map

        def key(k):
            if k not in meta:
                raise ModelError(f"{path}: metadata {k!r} is missing (not a plan8 encoder?)")
            return meta[k]

        if key("plan8.kind") != "encoder":
            raise ModelError(f"{path}: plan8.kind is {meta['plan8.kind']!r}, not 'encoder'")
        if key("plan8.contract") != "1":
            raise ModelError(f"{path}: model contract {meta['plan8.contract']!r}; this client reads 1")
        try:
            h, w = (int(x) for x in key("plan8.image").split("x"))
            self.info = TokenizerInfo(
                tokens=int(key("plan8.tokens")),
                levels=tuple(int(x) for x in key("plan8.levels").split(",")),
                tokenizer_id=int(key("plan8.tokenizer_id"), 16),
                image_hw=(h, w),
            )
        except ValueError as e:
            raise ModelError(f"{path}: unreadable plan8 metadata: {e}") from None
        self.path = path

    def encode(self, rgb: np.ndarray) -> tuple[int, ...]:
        """One RGB image (uint8, H×W×3) to its tokens."""
        rgb = np.asarray(rgb)
        h, w = self.info.image_hw
        if rgb.dtype != np.uint8 or rgb.shape != (h, w, 3):
            raise ValueError(f"the encoder takes uint8 images of {h}x{w}x3, got {rgb.dtype} {rgb.shape}")
        latents = self.session.run(["latents"], {"image": rgb[None]})[0][0]
        if latents.shape != (self.info.tokens, len(self.info.levels)):
            raise ModelError(f"{self.path}: latents of shape {latents.shape}; the metadata says "
                             f"{self.info.tokens}x{len(self.info.levels)}")
        return tuple(int(t) for t in fsq.quantize(latents, self.info.levels))
