"""Finite scalar quantisation, bit-identical to plan8-core's `Fsq` and vector-quantize-pytorch.

Formulas (DESIGN.md, "FSQ"): half_l = (L-1)(1+1e-3)/2, offset = 0.5 for even L else 0,
shift = atanh(offset/half_l), bound(z) = tanh(z+shift)*half_l - offset, q = round(bound(z))
(half to even, as torch.round), normalised code = q / (L//2), digit = q + L//2,
index = sum(digit_i * basis_i) with basis = [1, 8, 64, 512, 2560, 12800] (first dim least
significant). The encoder exports the pre-quantisation latents; FSQ runs in plan8-core.
"""

import sys

import numpy as np

# torch is imported where a function needs it, so that the numpy functions (the reference
# planner's onnxruntime path, the peers benchmark) run in a process without torch.

LEVELS = (8, 8, 8, 5, 5, 5)
EPS = 1e-3


def basis(levels=LEVELS):
    return np.cumprod((1,) + tuple(levels[:-1])).astype(np.int64)


def codebook_size(levels=LEVELS):
    return int(np.prod(levels))


def _is_torch(x):
    return "torch" in sys.modules and isinstance(x, sys.modules["torch"].Tensor)


def _consts(levels, like):
    import torch
    lv = torch.tensor(levels, dtype=torch.float32, device=like.device)
    half_l = (lv - 1) * (1 + EPS) / 2
    offset = torch.where(lv % 2 == 0, 0.5, 0.0)
    shift = torch.atanh(offset / half_l)
    half_w = torch.tensor([l // 2 for l in levels], dtype=torch.float32, device=like.device)
    return half_l, offset, shift, half_w


def bound(z, levels=LEVELS):
    import torch
    half_l, offset, shift, _ = _consts(levels, z)
    return torch.tanh(z + shift) * half_l - offset


def half_width(levels, like):
    """L // 2 per dim as a tensor beside `like`: bounded latents / half_width are codes."""
    return _consts(levels, like)[3]


def quantize(z, levels=LEVELS):
    """z [..., D] float -> normalised codes [..., D] in [-1, 1], straight-through gradient."""
    import torch
    b = bound(z, levels)
    q = b + (torch.round(b) - b).detach()
    return q / _consts(levels, z)[3]


def codes_to_indices(codes, levels=LEVELS):
    import torch
    half_w = _consts(levels, codes)[3]
    digits = torch.round(codes * half_w + half_w).long()
    return (digits * torch.as_tensor(basis(levels), device=codes.device)).sum(-1)


def latents_to_indices(z, levels=LEVELS):
    """Pre-quantisation latents [..., D] -> token ids [...] (int64)."""
    import torch
    return codes_to_indices(quantize(torch.as_tensor(z, dtype=torch.float32), levels), levels)


def indices_to_digits(idx, levels=LEVELS):
    """Token ids [...] -> digits [..., D] (int64, 0..L_i-1); works on numpy or torch."""
    if _is_torch(idx):
        import torch
        b = torch.as_tensor(basis(levels), device=idx.device)
        lv = torch.as_tensor(levels, device=idx.device)
        return (idx.unsqueeze(-1) // b) % lv
    return (np.asarray(idx)[..., None] // basis(levels)) % np.asarray(levels)


def indices_to_codes(idx, levels=LEVELS):
    """Token ids -> normalised codes [..., D] (float32), the space of the latent cost."""
    half_w = np.array([l // 2 for l in levels], dtype=np.float32)
    if _is_torch(idx):
        import torch
        hw = torch.as_tensor(half_w, device=idx.device)
        return (indices_to_digits(idx, levels).float() - hw) / hw
    return ((indices_to_digits(idx, levels) - half_w) / half_w).astype(np.float32)
