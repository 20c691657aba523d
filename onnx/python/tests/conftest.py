"""Tiny randomly initialised models exported once per test session (no training needed)."""

import numpy as np
import pytest
import torch

from plan8_models import export
from plan8_models.tokenizer import Encoder, TokenizerConfig
from plan8_models.world_model import WorldModel, WorldModelConfig

torch.set_num_threads(2)


def _has_vnni():
    """Whether this x86 CPU has AVX-512 VNNI or AVX-VNNI. The shipped int8 fixtures were made
    on a VNNI CPU; on an AVX-512F CPU without VNNI onnxruntime 1.32's int8 encoder differed
    from them by 0.081 (max latent difference) while f32 matched exactly. The likely cause,
    not verified: its non-VNNI u8xs8 kernels (vpmaddubsw) saturate 16-bit partial sums."""
    try:
        flags = open("/proc/cpuinfo").read().split()
    except OSError:
        return False
    return "avx512_vnni" in flags or "avx_vnni" in flags


requires_vnni = pytest.mark.skipif(
    not _has_vnni(),
    reason="onnxruntime int8 on this CPU (no VNNI) does not reproduce the int8 references made "
    "on a VNNI CPU",
)


def _perturb(model, seed):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():  # adaLN-Zero starts at zero: make every path matter
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    return model.eval()


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    torch.manual_seed(0)
    enc = _perturb(Encoder(TokenizerConfig(d=32, depth=1, heads=2, resampler_depth=1, tokens=8)), 1)
    em = export.export_encoder(enc, d / "encoder.onnx", 8, enc.cfg.levels)
    tok_id = export.metadata(em)["plan8.tokenizer_id"]
    rng = np.random.default_rng(0)
    export.quantize_int8(d / "encoder.onnx", d / "encoder_int8.onnx",
                         [{"image": rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)} for _ in range(2)])
    wms = {}
    for head, dm in (("factorized", 32), ("joint", 8)):
        wm = _perturb(WorldModel(WorldModelConfig(d=dm, depth=1, heads=2, head=head)), 2)
        export.export_world_model(wm, d / f"wm_{head}.onnx", tok_id)
        wms[head] = wm
    cfg = wms["factorized"].cfg
    calib = [{"history": rng.integers(0, cfg.mask_id + 1, (8, 4, 8)).astype(np.int64),
              "action": rng.normal(size=(8, 3)).astype(np.float32),
              "targets": rng.integers(0, cfg.mask_id + 1, (8, 8)).astype(np.int64)} for _ in range(2)]
    export.quantize_int8(d / "wm_factorized.onnx", d / "wm_factorized_int8.onnx", calib)
    torch.save({"config": cfg.__dict__, "state_dict": wms["factorized"].state_dict()}, d / "wm.pt")
    return {"dir": d, "encoder": enc, "wm": wms, "tokenizer_id": tok_id}
