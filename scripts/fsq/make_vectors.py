"""Generate FSQ parity vectors from the Python reference (vector-quantize-pytorch's FSQ).

Writes core/tests/data/fsq_vectors.json, read by core/tests/fsq_parity.rs, which checks that
plan8-core's FSQ gives the same indices and codes bit for bit.

Inputs (levels [8, 8, 8, 5, 5, 5], float32):
  - 6,000 random latents, N(0, 2^2) per dimension (covers saturation);
  - 2,000 latents drawn uniform in [-0.6, 0.6] (the linear part of tanh);
  - 4,000 boundary latents: for each dimension a bounded value k + 0.5 + delta with
    1e-6 <= |delta| <= 1e-5 is mapped back through the inverse of the bound, so the reference
    rounding sits just beside a tie (about 4 to 40 ulps of the bounded value away from it);
  - a few hand-picked values: 0, +-1e-8, +-inf-like large values.
Bounded values within a few ulps of k + 0.5 are deliberately not included: there two correct
tanh implementations may disagree, and plan8 documents that it does not guarantee the reference's
choice on such a knife edge.

Usage:  python scripts/fsq/make_vectors.py [--out core/tests/data/fsq_vectors.json]
Needs:  torch, vector-quantize-pytorch (recorded in the output's "reference" field), numpy.
"""
import argparse
import importlib.metadata
import json

import numpy as np
import torch
from vector_quantize_pytorch import FSQ

LEVELS = [8, 8, 8, 5, 5, 5]


def boundary_latents(rng, n):
    levels = np.array(LEVELS, dtype=np.float64)
    eps = 1e-3
    half_l = (levels - 1) * (1 + eps) / 2
    offset = np.where(levels % 2 == 0, 0.5, 0.0)
    shift = np.arctanh(offset / half_l)
    out = np.zeros((n, len(LEVELS)), dtype=np.float32)
    for i in range(n):
        for d, lvl in enumerate(LEVELS):
            lo = -(lvl // 2)
            hi = (lvl + 1) // 2 - 1
            k = rng.integers(lo, hi)  # a tie between k and k + 1
            delta = rng.uniform(1e-6, 1e-5) * rng.choice([-1.0, 1.0])
            bounded = k + 0.5 + delta
            y = (bounded + offset[d]) / half_l[d]
            out[i, d] = np.float32(np.arctanh(y) - shift[d])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="core/tests/data/fsq_vectors.json")
    ap.add_argument("--seed", type=int, default=20261214)
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    parts = [
        (rng.normal(0.0, 2.0, size=(6000, 6))).astype(np.float32),
        rng.uniform(-0.6, 0.6, size=(2000, 6)).astype(np.float32),
        boundary_latents(rng, 4000),
        np.array([[0.0] * 6, [1e-8] * 6, [-1e-8] * 6, [50.0] * 6, [-50.0] * 6], dtype=np.float32),
    ]
    z = np.concatenate(parts)
    fsq = FSQ(levels=LEVELS)
    fsq.eval()
    with torch.no_grad():
        zt = torch.from_numpy(z)
        codes = fsq.quantize(zt)
        indices = fsq.codes_to_indices(codes)
        back = fsq.indices_to_codes(indices)
    assert torch.equal(codes, back), "reference codes must round-trip through indices"
    doc = {
        "reference": f"vector-quantize-pytorch {importlib.metadata.version('vector-quantize-pytorch')}, torch {torch.__version__}",
        "levels": LEVELS,
        "count": int(z.shape[0]),
        # float32 bit patterns, so that no decimal round trip can change an input
        "latent_bits": [[int(b) for b in row] for row in z.view(np.uint32)],
        "indices": [int(i) for i in indices.numpy()],
        "code_bits": [[int(b) for b in row] for row in codes.numpy().astype(np.float32).view(np.uint32)],
    }
    with open(args.out, "w") as f:
        json.dump(doc, f, separators=(",", ":"))
    print(f"wrote {z.shape[0]} vectors to {args.out}")


if __name__ == "__main__":
    main()
