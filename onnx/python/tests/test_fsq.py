"""FSQ must be bit-identical to vector-quantize-pytorch (and so to plan8-core)."""

import numpy as np
import torch
from vector_quantize_pytorch import FSQ

from plan8_models import fsq


def _boundary_inputs():
    """Latents whose bound(z) sits within float32 rounding of a .5 boundary, plus neighbours."""
    zs = []
    for i, L in enumerate(fsq.LEVELS):
        half_l = (L - 1) * (1 + fsq.EPS) / 2
        offset = 0.5 if L % 2 == 0 else 0.0
        shift = np.arctanh(offset / half_l)
        for k in np.arange(-L // 2, L // 2 + 1) + 0.5:
            v = (k + offset) / half_l
            if abs(v) >= 1:
                continue
            z0 = np.arctanh(v) - shift
            for dz in (-1e-6, -1e-7, 0.0, 1e-7, 1e-6):
                z = np.zeros(len(fsq.LEVELS), np.float32)
                z[i] = z0 + dz
                zs.append(z)
    return np.stack(zs).astype(np.float32)


def test_fsq_indices_and_codes_match_vector_quantize_pytorch_on_random_and_boundary_inputs():
    ref = FSQ(levels=list(fsq.LEVELS))
    z = torch.cat([torch.randn(20000, 6) * 2, torch.from_numpy(_boundary_inputs())])
    codes_ref, idx_ref = ref(z[None])
    assert torch.equal(fsq.quantize(z), codes_ref[0])
    assert torch.equal(fsq.latents_to_indices(z), idx_ref[0])


def test_indices_digits_codes_round_trip_over_the_whole_codebook():
    idx = np.arange(fsq.codebook_size())
    codes = fsq.indices_to_codes(idx)
    assert codes.min() == -1 and codes.max() <= 1
    back = fsq.codes_to_indices(torch.from_numpy(codes)).numpy()
    assert np.array_equal(back, idx)
    assert np.array_equal(fsq.indices_to_digits(torch.from_numpy(idx)).numpy(), fsq.indices_to_digits(idx))


def test_basis_and_codebook_size_are_the_contracts():
    assert fsq.basis().tolist() == [1, 8, 64, 512, 2560, 12800]
    assert fsq.codebook_size() == 64000
