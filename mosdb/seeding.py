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
