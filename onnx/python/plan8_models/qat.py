"""Quantisation-aware distillation of the int8 encoder.

Post-training int8 of the shipped encoder flips ~11 % of its tokens: a token flips when any of
its 6 latents crosses an FSQ boundary, and static per-tensor int8 moves every latent a little
(docs/models.md). This module trains an int8 *student* of the f32 encoder (the *teacher*):
a copy of the teacher whose weight MatMuls run with simulated onnxruntime QOperator int8
(u8 asymmetric per-tensor activations with MinMax ranges, s8 symmetric per-tensor weights,
the product requantised to u8 before the bias, as `QLinearMatMul` does), trained so that its
quantised latents land in the teacher's FSQ cells. The student's f32 weights are then exported
and quantised with the shipped recipe (`pipeline.quantize_encoder`, the same calibration
frames the simulation's ranges come from). The f32 encoder, its tokens and its tokenizer id
are unchanged; only the int8 file's weights differ from the f32 file's.

  python -m plan8_models.qat encoder --tokens 8 [--steps 1500] [--margin 0.1] [--lr 1e-5] [--out FILE]

Measured on the shipped 8-token encoder (docs/models.md): 1,500 steps reach 89.2 % same tokens
on the held-out frames against the shipped file's 88.7 %, far from the 95 % target; the shipped
int8 encoder is the plain post-training one.

Loss per latent: (b_s - clamp(b_t, r_t - 0.5 + m, r_t + 0.5 - m))^2, with b = fsq.bound(z),
b_s from the student's simulated-int8 forward, b_t the teacher's, r_t = round(b_t) its level
and m the margin: the student follows the teacher inside the cell and is pulled at least m
inside it where the teacher lies closer than m to a boundary. Gradients pass the rounding
straight through.
"""

import argparse
import tempfile
import time
import types
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import numpy_helper

from . import data as simdata
from . import export, fsq
from .layers import Linear
from .pipeline import PRESETS, encoder_calibration, quantize_encoder, run_encoder
from .tokenizer import Encoder, TokenizerConfig
from .train_tokenizer import encode, latents_to_ids


def load_encoder(path, tok_cfg):
    """A PyTorch `Encoder` with the weights of the f32 ONNX encoder at `path` (its
    initializers carry the module's parameter names). Refuses a file whose tensors do not fit,
    or lacks some (torch's exporter merges equal tensors, e.g. the zero biases of an untrained
    model, under one name)."""
    m = onnx.load(str(path))
    if export.metadata(m).get("plan8.precision") != "f32":
        raise ValueError(f"{path}: not an f32 encoder export (plan8.precision is "
                         f"{export.metadata(m).get('plan8.precision')!r})")
    tokens = int(export.metadata(m)["plan8.tokens"])
    enc = Encoder(replace(tok_cfg, tokens=tokens))
    state = {t.name: torch.from_numpy(numpy_helper.to_array(t).copy()) for t in m.graph.initializer}
    own = enc.state_dict()
    missing = sorted(set(own) - set(state))
    if missing:
        raise ValueError(f"{path}: lacks {len(missing)} of the encoder's tensors, e.g. {missing[0]}")
    bad = [k for k in own if tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise ValueError(f"{path}: tensor {bad[0]} is {tuple(state[bad[0]].shape)}, the encoder has "
                         f"{tuple(own[bad[0]].shape)}")
    enc.load_state_dict({k: state[k] for k in own})
    return enc.eval()


def quantised_linears(enc):
    """The `Linear`s the shipped recipe quantises: every weight MatMul but the first (patch
    embedding) and the last (projection to the FSQ dims); attention MatMuls are not `Linear`s."""
    lins = [(n, m) for n, m in enc.named_modules() if isinstance(m, Linear)]
    return lins[1:-1]


def _fq(x, lo, hi, qmin, qmax, symmetric):
    """onnxruntime's quantise-dequantise of `x` to [qmin, qmax] for the range [lo, hi] (scale and
    zero point as its `compute_scale_zp`), gradient straight through."""
    if symmetric:
        a = torch.maximum(lo.abs(), hi.abs()).clamp_min(1e-8)
        scale, zp = 2 * a / (qmax - qmin), torch.zeros_like(a)
    else:
        lo, hi = torch.minimum(lo, torch.zeros_like(lo)), torch.maximum(hi, torch.zeros_like(hi))
        scale = ((hi - lo) / (qmax - qmin)).clamp_min(1e-8)
        zp = torch.round(qmin - lo / scale)
    q = (torch.clamp(torch.round(x / scale) + zp, qmin, qmax) - zp) * scale
    return x + (q - x).detach()


def _int8_forward(self, x):
    """`Linear.forward` as QLinearMatMul runs it: u8 input, s8 weight, u8 product, f32 bias."""
    if self._observe:
        y = x @ self.weight
        for key, v in (("_in", x), ("_out", y)):
            lo, hi = getattr(self, key)
            getattr(self, key)[:] = torch.stack([torch.minimum(lo, v.min()), torch.maximum(hi, v.max())])
        return y + self.bias if self.bias is not None else y
    xq = _fq(x, self._in[0], self._in[1], 0, 255, False)
    wq = _fq(self.weight, self.weight.min(), self.weight.max(), -127, 127, True)
    y = _fq(xq @ wq, self._out[0], self._out[1], 0, 255, False)
    return y + self.bias if self.bias is not None else y


@contextmanager
def simulated_int8(enc):
    """Inside: `enc`'s quantised `Linear`s run simulated int8 (instance-level forward, so the
    state dict and the export are untouched). Yields a function that recalibrates their MinMax
    ranges on a list of image batches, as onnxruntime's calibrator does on the f32 graph; call
    it before the first simulated forward (the ranges start empty)."""
    lins = [m for _, m in quantised_linears(enc)]
    for m in lins:
        m.forward = types.MethodType(_int8_forward, m)
        m._observe = False
        m._in, m._out = torch.zeros(2), torch.zeros(2)

    @torch.no_grad()
    def calibrate(batches):
        for m in lins:
            m._observe = True
            m._in[:] = torch.tensor([np.inf, -np.inf])
            m._out[:] = torch.tensor([np.inf, -np.inf])
        was = enc.training
        enc.eval()
        for b in batches:
            enc(torch.from_numpy(b))
        enc.train(was)
        for m in lins:
            m._observe = False

    try:
        yield calibrate
    finally:
        for m in lins:
            del m.forward, m._observe, m._in, m._out


def calibration_frames(tr):
    """The shipped recipe's calibration batches (`pipeline.encoder_calibration`) as image arrays."""
    return [c["image"] for c in encoder_calibration(tr)]


def cell_target(b_t, margin):
    """The teacher's bounded latents pulled `margin` inside their FSQ cells."""
    r = torch.round(b_t)
    return torch.clamp(b_t, r - 0.5 + margin, r + 0.5 - margin)


def distill(teacher, tr, steps, margin, lr=1e-5, batch=64, seed=0, recalibrate_every=50, log=print):
    """Trains and returns the int8 student of `teacher` on the training frames `tr`."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    levels = teacher.cfg.levels
    t0 = time.time()
    target = cell_target(fsq.bound(torch.from_numpy(encode(teacher, tr.frames)), levels), margin)
    log(f"  teacher latents of {len(tr.frames)} training frames ({time.time() - t0:.0f} s)")
    student = Encoder(teacher.cfg)
    student.load_state_dict(teacher.state_dict())
    calib = calibration_frames(tr)
    opt = torch.optim.Adam(student.parameters(), lr=lr)
    with simulated_int8(student) as calibrate:
        for step in range(steps):
            if step % recalibrate_every == 0:
                calibrate(calib)
            student.train()
            j = rng.integers(0, len(tr.frames), batch)
            b_s = fsq.bound(student(torch.from_numpy(tr.frames[j])), levels)
            loss = ((b_s - target[j]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step % max(1, steps // 6) == 0 or step == steps - 1:
                with torch.no_grad():
                    same = (torch.round(b_s) == torch.round(target[j])).all(-1).float().mean()
                log(f"  step {step:5d}/{steps} loss {loss.item():.5f} simulated same tokens {100 * same:.1f} % "
                    f"({time.time() - t0:.0f} s)")
    return student.eval()


def export_int8_student(student, teacher_f32, out, tr):
    """Exports the student's f32 graph, quantises it with the shipped recipe to `out`, and gives
    `out` the teacher's metadata (tokenizer id included): it emits the teacher's tokens."""
    with tempfile.TemporaryDirectory() as d:
        f32 = Path(d) / "student.onnx"
        export.export_encoder(student, f32, student.cfg.tokens, student.cfg.levels)
        quantize_encoder(f32, out, tr)
    m = onnx.load(str(out))
    meta = export.metadata(onnx.load(str(teacher_f32)))
    meta["plan8.precision"] = "int8"
    export.set_metadata(m, meta)
    onnx.save(m, str(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description="quantisation-aware distillation of the int8 encoder "
                                 "(the f32 encoder unchanged; see the module docstring)")
    ap.add_argument("what", choices=["encoder"])
    ap.add_argument("--models", default=str(simdata.repo_root() / "onnx" / "models"))
    ap.add_argument("--tokens", type=int, default=8, choices=[8, 16])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--margin", type=float, default=0.1, help="pull the student this far inside the teacher's "
                    "FSQ cells (level units, 0 <= m < 0.5)")
    ap.add_argument("--lr", type=float, default=1e-5,
                    help="Adam learning rate (1e-4 made the student worse within a few hundred steps)")
    ap.add_argument("--out", help="write the int8 student here (default: only measure it)")
    args = ap.parse_args(argv)
    if not 0 <= args.margin < 0.5:
        raise SystemExit(f"--margin must lie in [0, 0.5), got {args.margin}")
    torch.set_num_threads(2)
    ort.set_default_logger_severity(3)
    log = lambda s: print(s, flush=True)  # noqa: E731
    pre = PRESETS["full"]
    teacher_path = Path(args.models) / f"encoder_{args.tokens}tok.onnx"
    teacher = load_encoder(teacher_path, TokenizerConfig(**pre.tok_cfg))
    tr = simdata.load(simdata.make_dataset(pre.train))
    ho = simdata.load(simdata.make_dataset(pre.heldout))
    ref = latents_to_ids(run_encoder(teacher_path, ho.frames))
    diff = np.abs(encode(teacher, ho.frames[:256]) - run_encoder(teacher_path, ho.frames[:256])).max()
    log(f"teacher {teacher_path.name}: PyTorch vs onnxruntime max abs latent diff {diff:.2e}")
    student = distill(teacher, tr, args.steps, args.margin, args.lr, log=log)
    with tempfile.TemporaryDirectory() as d:
        out = Path(args.out) if args.out else Path(d) / "student_int8.onnx"
        export_int8_student(student, teacher_path, out, tr)
        ids = latents_to_ids(run_encoder(out, ho.frames))
    same = float((ids == ref).mean())
    log(f"int8 student ({args.steps} steps, margin {args.margin}): {100 * same:.2f} % same tokens as the f32 "
        f"encoder on {len(ho.frames)} held-out frames ({len(np.unique(ref))} distinct f32 tokens)")


if __name__ == "__main__":
    main()
