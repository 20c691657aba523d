"""FSQ on the camera: the encoder's pre-quantisation latents to token indices, in float32
numpy with plan8-core's formulas (docs/wire.md; core/src/fsq.rs):

half_l = (L-1)(1+1e-3)/2, offset = 0.5 for even L else 0, shift = atanh(offset/half_l),
q = round_half_even(tanh(z + shift) * half_l - offset), digit = q + L//2,
index = Σ digit_i · Π_{j<i} L_j (the first dimension least significant).

numpy's float32 tanh may round differently from the planner's libm at rare exact ties, which
changes a token by one step; the planner accepts any in-range token, so this is harmless.
"""

from __future__ import annotations

import numpy as np

DEFAULT_LEVELS = (8, 8, 8, 5, 5, 5)
BOUND_EPS = np.float32(1e-3)


def codebook_size(levels) -> int:
    return int(np.prod(levels))


def quantize(latents: np.ndarray, levels=DEFAULT_LEVELS) -> np.ndarray:
    """Latents [..., D] (float32) -> token indices [...] (int64). Refuses NaN or infinity."""
    z = np.asarray(latents, dtype=np.float32)
    lv = np.asarray(levels, dtype=np.int64)
    if z.shape[-1:] != (len(levels),):
        raise ValueError(f"latents end in {z.shape[-1:]} values; the levels need {len(levels)}")
    if not np.all(np.isfinite(z)):
        raise ValueError("latents hold NaN or infinity (a broken encoder or image)")
    lf = lv.astype(np.float32)
    half_l = (lf - np.float32(1)) * (np.float32(1) + BOUND_EPS) / np.float32(2)
    offset = np.where(lv % 2 == 0, np.float32(0.5), np.float32(0)).astype(np.float32)
    shift = np.arctanh(offset / half_l).astype(np.float32)
    bounded = (np.tanh(z + shift) * half_l - offset).astype(np.float32)
    q = np.rint(bounded).astype(np.int64)  # rint rounds half to even
    digits = q + lv // 2
    basis = np.cumprod(np.concatenate([[1], lv[:-1]])).astype(np.int64)
    return (digits * basis).sum(-1)
