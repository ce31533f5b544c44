"""Deterministic synthetic weights and inputs, for tests, the parity fixture and benchmarks.

Nothing here is a trained model: outputs of seeded weights are meaningless as disparity, but
identical weights and inputs make two implementations comparable number for number.
"""
from __future__ import annotations

import numpy as np
import torch

from .config import preset, RAFTStereoConfig
from .model import RAFTStereo

# Parity cases against the official implementation: preset -> (height, width, iterations, seed).
PARITY_CASES: dict[str, tuple[int, int, int, int]] = {'middlebury': (64, 128, 4, 0), 'realtime': (64, 128, 4, 1)}


def seeded_state_dict(config: RAFTStereoConfig, seed: int = 0) -> dict[str, torch.Tensor]:
    """Deterministic synthetic weights for tests and parity checks (not a trained model).

    Walks the state_dict keys in order with one torch.Generator(seed) on the CPU:
    4-d conv weights N(0, 1) * sqrt(1 / fan_in) (activations stay O(1) through the net);
    norm weights 1 + 0.1 N(0, 1); all biases 0.1 N(0, 1); BatchNorm running_mean 0.1 N(0, 1),
    running_var U(0.5, 1.5) (near the unit statistics the layers see); num_batches_tracked 0.
    A key that names the same tensor as an earlier one (norm3 = downsample.1) repeats its values.
    The same (config, seed) gives the same tensors on any machine (torch's CPU generator).
    """
    generator = torch.Generator().manual_seed(seed)
    state, first_key = {}, {}
    with torch.device('meta'):  # only the keys and shapes are needed
        references = RAFTStereo(config).state_dict(keep_vars=True)
    for key, reference in references.items():
        shape = reference.shape
        if id(reference) in first_key:  # norm3 is also downsample.1: one tensor, two keys
            state[key] = state[first_key[id(reference)]]
            continue
        first_key[id(reference)] = key
        if key.endswith('num_batches_tracked'):
            state[key] = torch.zeros(shape, dtype=reference.dtype)
        elif key.endswith('running_var'):
            state[key] = 0.5 + torch.rand(shape, generator=generator)
        elif reference.ndim == 4:
            fan_in = shape[1] * shape[2] * shape[3]
            state[key] = torch.randn(shape, generator=generator) / fan_in ** 0.5
        elif key.endswith('.weight'):
            state[key] = 1 + 0.1 * torch.randn(shape, generator=generator)
        else:  # biases and running means
            state[key] = 0.1 * torch.randn(shape, generator=generator)
    return state


def seeded_model(config: RAFTStereoConfig | str, seed: int = 0) -> RAFTStereo:
    """A RAFT-Stereo in eval mode with `seeded_state_dict` weights."""
    config = preset(config) if isinstance(config, str) else config
    with torch.device('meta'):  # no throw-away initialisation: the weights are assigned
        model = RAFTStereo(config)
    model.load_state_dict(seeded_state_dict(config, seed), assign=True)
    return model.eval()


def seeded_pair(height: int, width: int, seed: int = 0, shift: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A random-texture HxWx3 uint8 left image and the right image seen `shift` px closer (d = shift)."""
    left = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    return left, np.roll(left, -shift, axis=1)
