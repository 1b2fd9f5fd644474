"""torch ``IterableDataset`` s over MOSDB views, for ``torch.utils.data.DataLoader``.

Both wrap the library's vectorized samplers (:class:`mosdb.data.TransitionSampler`,
:class:`mosdb.data.SequenceSampler`): each worker draws blocks of samples with its own generator,
seeded by (seed, worker id), and yields them one at a time, so the DataLoader's ``batch_size``
collates them. The streams are infinite, as OSRL's datasets are; the same seed and worker count give
the same samples. Works with the centralized view (``dataset.centralized()``) and the per-agent view
(``dataset.per_agent()``): shapes follow the view (see :mod:`mosdb.data.samplers`).

    from torch.utils.data import DataLoader
    ds = mosdb.load_dataset("mosdb/2x4Ant/mappo-lag-25-lite-v0")
    loader = DataLoader(SequenceDataset(ds.per_agent(), seq_len=10, seed=0), batch_size=64, num_workers=2)
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from mosdb.data.samplers import SequenceSampler, TransitionSampler
from mosdb.data.views import StepView

BLOCK = 256
"""Samples drawn per vectorized sampler call."""


def _worker_rng(seed: int) -> np.random.Generator:
    info = get_worker_info()
    return np.random.default_rng([seed, 0 if info is None else info.id])


def _rows(block: dict[str, np.ndarray]) -> Iterator[dict[str, torch.Tensor]]:
    tensors = {key: torch.from_numpy(np.ascontiguousarray(value)) for key, value in block.items()}
    size = next(iter(tensors.values())).shape[0]
    for i in range(size):
        yield {key: value[i] for key, value in tensors.items()}


class TransitionDataset(IterableDataset):
    """Single transitions: observations, actions, rewards, costs, next_observations, dones (terminal only)."""

    def __init__(self, view: StepView, seed: int = 0, block: int = BLOCK):
        self.sampler = TransitionSampler(view, block)
        self.seed = seed

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        rng = _worker_rng(self.seed)
        while True:
            yield from _rows(self.sampler.sample(rng))


class SequenceDataset(IterableDataset):
    """K-step windows with returns_to_go and costs_to_go (undiscounted, within the episode), timesteps
    and a mask of the positions inside the episode; ``episode_weights`` as in SequenceSampler."""

    def __init__(self, view: StepView, seq_len: int = 10, seed: int = 0, block: int = BLOCK,
                 episode_weights: np.ndarray | None = None):
        self.sampler = SequenceSampler(view, seq_len, block, episode_weights)
        self.seed = seed

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        rng = _worker_rng(self.seed)
        while True:
            yield from _rows(self.sampler.sample(rng))
