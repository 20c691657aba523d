"""Action-conditioned masked-generative world model in FSQ token space (CDiT-style, NWM/CompACT).

history [B,tau,N] int64 and targets [B,N] int64 (mask id = codebook size where unknown),
action [B,3] float32 -> logits [B,N,W]. Factorized embedding (sum of one embedding per FSQ
digit; the mask token has its own), learned positional embedding per (frame, token),
conditioning c = MLP(action) + time embedding (constant dt = 0.25 s, so a learned vector),
blocks of AdaLN-modulated self-attention over the N targets, cross-attention to the tau*N
history tokens, MLP; AdaLN + Linear head: factorized (sum L_i = 39 logits) or joint
(prod L_i = 64,000).

History tokens are only ever keys/values, so they are embedded straight into key/value space:
a factorized K/V embedding (per-digit tables of width 2d, plus a mask vector and a learned
per-(frame, token) K/V position), shared by every block. That is exactly a linear K/V
projection of a factorized embedding with the projection folded into the tables: it costs no
MatMul, which is what brings a batch-240 call to ~0.4 GFLOP (the planner's budget).
"""

import math
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import fsq, layers
from .layers import MLP, CrossAttention, Linear, SelfAttention


@dataclass
class WorldModelConfig:
    tokens: int = 8
    history: int = 4
    levels: tuple = fsq.LEVELS
    d: int = 64
    depth: int = 2
    heads: int = 4
    mlp_ratio: int = 2
    head: str = "factorized"   # or "joint"
    dt_s: float = 0.25
    # 0: the action is one step of dt_s and the target the next frame (the paper's rollouts);
    # K > 0: a jump model, trained on the displacement of 1..K steps composed into one action
    # and the frame that many steps ahead, so that a planner can score a K-step candidate in
    # one prediction (exported as plan8.jump_steps).
    jump_steps: int = 0
    # True: the oldest history slot holds the goal image's tokens, not a past frame (trained on
    # goal views, exported as plan8.goal_in_history = 1); the planner puts its goal there.
    goal_in_history: bool = False

    @property
    def mask_id(self):
        return fsq.codebook_size(self.levels)

    @property
    def width(self):
        return sum(self.levels) if self.head == "factorized" else fsq.codebook_size(self.levels)


# True while exporting (see `export_form`): embeddings use their folded tables and attention
# its exp-clip normalisation, the same function in the ops tract runs fastest.
EXPORT_FORM = False


@contextmanager
def export_form(model):
    """`model`'s export form, for torch.onnx.export: TokenEmbedding.forward_folded (tables folded
    beforehand, so the trace sees them as constants) and layers.ATTENTION_FORM = "exp-clip".
    Both compute the training form's function (up to f32 summation order, and while attention
    scores stay within +-layers.SCORE_CLIP)."""
    global EXPORT_FORM
    embeddings = [m for m in model.modules() if isinstance(m, TokenEmbedding)]
    for e in embeddings:
        e.frozen_tables = e.folded()
    saved = (EXPORT_FORM, layers.ATTENTION_FORM)
    EXPORT_FORM, layers.ATTENTION_FORM = True, "exp-clip"
    try:
        yield
    finally:
        EXPORT_FORM, layers.ATTENTION_FORM = saved
        for e in embeddings:
            e.frozen_tables = None


def modulate(x, shift, scale):
    return x * (1 + scale) + shift


class TokenEmbedding(nn.Module):
    """Sum of per-FSQ-dimension digit embeddings; a separate embedding for the mask id."""

    def __init__(self, cfg: WorldModelConfig, width):
        super().__init__()
        self.table = nn.Parameter(torch.randn(sum(cfg.levels), width) * 0.02)
        self.mask = nn.Parameter(torch.randn(width) * 0.02)
        self.mask_id = cfg.mask_id
        self.frozen_tables = None  # set by export_form
        self.register_buffer("basis", torch.as_tensor(fsq.basis(cfg.levels)), persistent=False)
        self.register_buffer("levels", torch.as_tensor(cfg.levels, dtype=torch.int64), persistent=False)
        self.register_buffer("offsets", torch.as_tensor(np.concatenate([[0], np.cumsum(cfg.levels)[:-1]]),
                                                        dtype=torch.int64), persistent=False)

    def split(self):
        """Index of the first FSQ digit of the high group: the low digits' radix product P is the
        one that makes the two folded tables (P rows and C/P + 1 rows) smallest."""
        levels = [int(l) for l in self.levels]
        size = int(np.prod(levels))
        cands = [(int(np.prod(levels[:k])) + size // int(np.prod(levels[:k])), k) for k in range(1, len(levels))]
        return min(cands)[1]

    def folded(self):
        """The export form's two tables: (low [P, w], high [C/P + 1, w], P). An id's embedding is
        low[id mod P] + high[id div P], the digit tables summed over the low and the high digit
        groups. The mask id C = P * (C/P) lands on high's extra row, mask - low[0]."""
        k = self.split()
        levels = [int(l) for l in self.levels]
        p, size = int(np.prod(levels[:k])), int(np.prod(levels))
        with torch.no_grad():
            def group_sum(ids, digits):
                q = torch.div(ids.unsqueeze(-1), self.basis, rounding_mode="trunc")
                d = q - torch.div(q, self.levels, rounding_mode="trunc") * self.levels
                return self.table[(d + self.offsets)[..., digits]].sum(-2)
            low = group_sum(torch.arange(p), list(range(k)))
            high = group_sum(torch.arange(size // p) * p, list(range(k, len(levels))))
            high = torch.cat([high, (self.mask - low[0]).unsqueeze(0)])
        return low, high, p

    def forward(self, ids):
        if EXPORT_FORM:
            return self.forward_folded(ids)
        q = torch.div(ids.unsqueeze(-1), self.basis, rounding_mode="trunc")
        digits = q - torch.div(q, self.levels, rounding_mode="trunc") * self.levels
        e = self.table[digits + self.offsets].sum(-2)
        return torch.where((ids == self.mask_id).unsqueeze(-1), self.mask, e)

    def forward_folded(self, ids, halves=False):
        """Two Gathers from the folded tables; the id is split in f32 (exact: ids < 2^24, and
        the +0.5 keeps the quotient 0.5/P away from an integer, so a reciprocal multiply cannot
        floor it wrongly). tract runs int64 Div about 100x slower than this."""
        low, high, p = self.frozen_tables or self.folded()
        f = ids.to(torch.float32)
        hi = torch.floor((f + 0.5) / p)
        lo, hi = (f - hi * p).long(), hi.long()
        if halves:  # the first and the second half of the width, from tables split apart
            w = low.shape[1] // 2
            return (low[:, :w].contiguous()[lo] + high[:, :w].contiguous()[hi],
                    low[:, w:].contiguous()[lo] + high[:, w:].contiguous()[hi])
        return low[lo] + high[hi]


class Block(nn.Module):
    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        d = cfg.d
        self.d = d
        self.ln1, self.ln2, self.ln3 = (nn.LayerNorm(d, elementwise_affine=False) for _ in range(3))
        self.self_attn = SelfAttention(d, cfg.heads)
        self.cross = CrossAttention(d, cfg.heads, project_kv=False)
        self.mlp = MLP(d, cfg.mlp_ratio * d)
        self.ada = Linear(d, 9 * d, zero=True)  # adaLN-Zero

    def forward(self, x, hist, c):
        s1, k1, g1, s2, k2, g2, s3, k3, g3 = self.ada(c).split(self.d, dim=-1)
        x = x + g1 * self.self_attn(modulate(self.ln1(x), s1, k1))
        x = x + g2 * self.cross(modulate(self.ln2(x), s2, k2), hist)
        return x + g3 * self.mlp(modulate(self.ln3(x), s3, k3))


class WorldModel(nn.Module):
    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d
        self.embed = TokenEmbedding(cfg, d)
        self.hist_kv = TokenEmbedding(cfg, 2 * d)
        self.pos_hist_kv = nn.Parameter(torch.randn(1, cfg.history * cfg.tokens, 2 * d) * 0.02)
        self.pos_tgt = nn.Parameter(torch.randn(1, cfg.tokens, d) * 0.02)
        self.act1, self.act2 = Linear(3, d), Linear(d, d)
        self.time = nn.Parameter(torch.zeros(1, 1, d))  # relative time embedding (dt constant)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.depth))
        self.ln_out = nn.LayerNorm(d, elementwise_affine=False)
        self.ada_out = Linear(d, 2 * d, zero=True)
        self.head = Linear(d, cfg.width)

    def forward(self, history, action, targets):
        T = self.cfg.history * self.cfg.tokens
        if EXPORT_FORM:  # keys and values gathered apart: no Slice of a [B,T,2d] tensor
            d = self.cfg.d
            k, v = self.hist_kv.forward_folded(history, halves=True)
            h = (k.reshape(-1, T, d) + self.pos_hist_kv[..., :d], v.reshape(-1, T, d) + self.pos_hist_kv[..., d:])
        else:
            h = self.hist_kv(history).reshape(-1, T, 2 * self.cfg.d) + self.pos_hist_kv  # [B,tau*N,2d]
        x = self.embed(targets) + self.pos_tgt
        c = self.act2(F.silu(self.act1(action.unsqueeze(1)))) + self.time   # [B,1,d]
        c = F.silu(c)
        for b in self.blocks:
            x = b(x, h, c)
        shift, scale = self.ada_out(c).split(self.cfg.d, dim=-1)
        return self.head(modulate(self.ln_out(x), shift, scale))

    def loss(self, history, action, targets, masked, last=None, change_weight=1.0, ordinal_weight=0.0):
        """MaskGIT cross-entropy on the masked target positions. `targets` holds the true ids;
        `masked` [B,N] bool says which are replaced by the mask id in the input. With `last`
        (the newest history frame's true ids [B,N]) and `change_weight` w != 1, a target that
        differs from `last` weighs w (per FSQ digit for the factorized head: a digit that
        changed), the others 1; the loss is the weighted mean. With `ordinal_weight` a > 0
        (factorized head), each digit's loss adds a times its expected L1 distance to the true
        digit under the predicted softmax, in FSQ code units (levels spaced 2 / (L - 1) apart,
        as the planner's latent L1 counts them)."""
        inp = torch.where(masked, self.cfg.mask_id, targets)
        logits = self(history, action, inp)
        m = masked.float()
        weigh = last is not None and change_weight != 1.0
        if self.cfg.head == "joint":
            ce = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), reduction="none").view_as(m)
            if weigh:
                wt = 1.0 + (change_weight - 1.0) * (targets != last).float()
                return (ce * wt * m).sum() / (wt * m).sum().clamp(min=1e-6)
            return (ce * m).sum() / m.sum().clamp(min=1)
        digits = fsq.indices_to_digits(targets, self.cfg.levels)
        if weigh:
            changed = digits != fsq.indices_to_digits(last, self.cfg.levels)
        ce, weights = 0, 0
        for i, part in enumerate(logits.split(list(self.cfg.levels), dim=-1)):
            ce_i = F.cross_entropy(part.flatten(0, 1), digits[..., i].flatten(), reduction="none").view_as(m)
            if ordinal_weight:
                L = self.cfg.levels[i]
                k = torch.arange(L, device=part.device, dtype=part.dtype)
                dist = (k - digits[..., i, None].to(part.dtype)).abs() * (2.0 / (L - 1))
                ce_i = ce_i + ordinal_weight * (part.softmax(-1) * dist).sum(-1)
            if weigh:
                wt = 1.0 + (change_weight - 1.0) * changed[..., i].float()
                ce_i, weights = ce_i * wt, weights + wt
            ce = ce + ce_i
        if not weigh:
            return (ce * m).sum() / m.sum().clamp(min=1)
        # Weighted per digit, scaled so that w = 1 gives the unweighted sum over digits.
        dims = len(self.cfg.levels)
        return dims * (ce * m).sum() / (weights * m).sum().clamp(min=1e-6)


def cosine_target_mask(B, N, generator=None, device=None):
    """MaskGIT training mask: ratio cos(pi/2 * u), u ~ U(0,1) -> in (0,1], at least 1 token."""
    u = torch.rand(B, 1, generator=generator, device=device)
    n = torch.ceil(torch.cos(math.pi / 2 * u) * N).clamp(1, N)
    rank = torch.rand(B, N, generator=generator, device=device).argsort(1).argsort(1)
    return rank < n


def history_mask(B, tau, N, max_ratio, generator=None, device=None):
    """Diffusion forcing: each history frame masks each token with its own ratio ~ U(0, max)."""
    ratio = torch.rand(B, tau, 1, generator=generator, device=device) * max_ratio
    return torch.rand(B, tau, N, generator=generator, device=device) < ratio


def argmax_ids(logits, cfg: WorldModelConfig):
    """Greedy token ids from logits [..., W]."""
    if cfg.head == "joint":
        return logits.argmax(-1)
    digits = torch.stack([p.argmax(-1) for p in logits.split(list(cfg.levels), dim=-1)], -1)
    return (digits * torch.as_tensor(fsq.basis(cfg.levels), device=logits.device)).sum(-1)
