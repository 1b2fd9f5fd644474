"""The one ``set_seed`` of the tree: seeds torch's global generator and returns a numpy Generator.

Everything random in MOSDB takes an explicit ``np.random.Generator`` (or ``torch.Generator``); the
global torch seed only fixes what cannot take one, such as ``nn.Module`` weight initialisation.
"""

from __future__ import annotations

import numpy as np


def set_seed(seed: int) -> np.random.Generator:
    """Seed torch (CPU and, if present, CUDA) and return ``np.random.default_rng(seed)``."""
    # Imported here: mosdb must not import torch at module import time (the CLI starts fast).
    import torch

    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def derive_seed(seed: int, *labels: str) -> int:
    """A 31-bit seed for one member of a family (e.g. a run's algorithm and cost limit), from ``seed``.

    Different labels give unrelated streams (numpy's SeedSequence mixing), so runs that differ only
    in a label never replay each other's random numbers; the same inputs always give the same seed.
    """
    import zlib

    entropy = [int(seed)] + [zlib.crc32(label.encode()) for label in labels]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] & 0x7FFFFFFF)
