"""Transformer pieces written for export to tract: every linear layer is `x @ W + b` on a
3-D input (exports as MatMul + Add, never Gemm, so the int8 quantiser emits QLinearMatMul),
attention is plain MatMul / Softmax (no nn.MultiheadAttention), and no op reshapes more than
multi-head attention needs."""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


class Linear(nn.Module):
    """y = x @ W + b with W stored (in, out): one MatMul in ONNX, no Transpose."""

    def __init__(self, d_in, d_out, bias=True, zero=False):
        super().__init__()
        w = torch.zeros(d_in, d_out) if zero else torch.randn(d_in, d_out) * (1 / math.sqrt(d_in))
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(torch.zeros(d_out)) if bias else None

    def forward(self, x):
        y = x @ self.weight
        return y + self.bias if self.bias is not None else y


# How `attention` normalises its weights. "softmax" (training, the reference) is torch's
# softmax. "exp-clip" is what the world model is exported with: exp(clip(s, -CLIP, CLIP)), and
# the row sums divide the (much smaller) attention output instead of the weights. It equals
# softmax exactly while every score lies within +-CLIP (then no exp overflows or underflows);
# tract's x86 Softmax pays a kernel call per row (rows here are 8 or 32 long): its four Softmax
# nodes took 19 ms of a 122 ms batch-240 call, the Exp and ReduceSum nodes that replace them
# 1.3 ms (onnx/examples/profile_ops.rs). `export_form()` in world_model.py switches it.
ATTENTION_FORM = "softmax"
SCORE_CLIP = 60.0


def attention(q, k, v, heads):
    """q [B,Tq,d], k/v [B,Tk,d] -> [B,Tq,d], softmax(q k^T / sqrt(dh)) v per head."""
    # Token counts and widths are static (python ints at export); only the batch is symbolic
    # (-1), so the graph has constant Reshape shapes and no Shape/Gather/Concat chains.
    Tq, Tk, d = int(q.shape[1]), int(k.shape[1]), int(q.shape[2])
    dh = d // heads
    q = q.reshape(-1, Tq, heads, dh).transpose(1, 2)
    k = k.reshape(-1, Tk, heads, dh).permute(0, 2, 3, 1)  # [B,h,dh,Tk]: no transpose in MatMul
    v = v.reshape(-1, Tk, heads, dh).transpose(1, 2)
    s = (q * (1.0 / math.sqrt(dh))) @ k
    if ATTENTION_FORM == "exp-clip":
        w = torch.exp(torch.clamp(s, -SCORE_CLIP, SCORE_CLIP))
        o = (w @ v) / w.sum(-1, keepdim=True)
    else:
        o = torch.softmax(s, dim=-1) @ v
    return o.transpose(1, 2).reshape(-1, Tq, d)


class SelfAttention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads, self.d = heads, d
        self.qkv = Linear(d, 3 * d)
        self.out = Linear(d, d)

    def forward(self, x):
        q, k, v = self.qkv(x).split(self.d, dim=-1)
        return self.out(attention(q, k, v, self.heads))


class CrossAttention(nn.Module):
    """Queries from x, keys/values from `kv` (already projected when `project_kv` is False)."""

    def __init__(self, d, heads, project_kv=True):
        super().__init__()
        self.heads, self.d = heads, d
        self.q = Linear(d, d)
        self.kv = Linear(d, 2 * d) if project_kv else None
        self.out = Linear(d, d)

    def forward(self, x, kv):
        """`kv`: memory [B,Tk,d] (projected here), or with `project_kv` False either keys and
        values side by side [B,Tk,2d] or a (keys, values) pair."""
        if self.kv is not None:
            kv = self.kv(kv)
        k, v = kv if isinstance(kv, tuple) else kv.split(self.d, dim=-1)
        return self.out(attention(self.q(x), k, v, self.heads))


class MLP(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        self.fc = Linear(d, hidden)
        self.proj = Linear(hidden, d)

    def forward(self, x):
        return self.proj(F.gelu(self.fc(x), approximate="tanh"))


class EncoderBlock(nn.Module):
    """Pre-norm ViT block."""

    def __init__(self, d, heads, mlp_ratio=4):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = SelfAttention(d, heads)
        self.mlp = MLP(d, mlp_ratio * d)

    def forward(self, x):
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


class DecoderBlock(nn.Module):
    """Pre-norm transformer decoder block: self-attention, cross-attention to `memory`, MLP."""

    def __init__(self, d, heads, mlp_ratio=4):
        super().__init__()
        self.ln1, self.ln2, self.ln3, self.ln_m = (nn.LayerNorm(d) for _ in range(4))
        self.self_attn = SelfAttention(d, heads)
        self.cross = CrossAttention(d, heads)
        self.mlp = MLP(d, mlp_ratio * d)

    def forward(self, x, memory):
        x = x + self.self_attn(self.ln1(x))
        x = x + self.cross(self.ln2(x), self.ln_m(memory))
        return x + self.mlp(self.ln3(x))
