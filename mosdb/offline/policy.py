"""The contracts between offline algorithms, the training loop and evaluation (no torch here).

An *algorithm builder* (usually the algorithm class) is called as ``builder(config, spec, dataset)``
and returns an :class:`Algorithm`; ``dataset`` is None when only a policy is needed (loading a
checkpoint), so architecture must depend on ``config`` and ``spec`` alone. The loop draws batches
with ``sample(rng)`` and applies them with ``update(batch)``; evaluation drives ``policy()``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

VIEWS = ("centralized", "per-agent", "local")
"""What a policy's ``act`` consumes: centralized = global states (N, S); per-agent = actor
observations (N, n, O); local = each agent's local observation zero-padded to the largest (N, n, D_max)."""


@runtime_checkable
class Policy(Protocol):
    """Batched acting in N environments at once.

    ``view`` says what ``act`` consumes (see :data:`VIEWS`). Actions: joint (N, A) for centralized
    policies, per agent padded (N, n, A_max) otherwise (the vector env takes both).
    ``observe`` follows every environment step: rewards and costs are the team values (N,) for
    centralized policies and per agent (N, n) otherwise; ``done`` (N,) marks episodes that ended
    (the next ``act`` sees the first observation of a new episode in those rows). Sequence models
    step their return-to-go and cost-to-go there; others ignore it.
    """

    view: str

    def reset(self, num_envs: int) -> None: ...

    def act(self, observations: np.ndarray) -> np.ndarray: ...

    def observe(self, rewards: np.ndarray, costs: np.ndarray, done: np.ndarray) -> None: ...


@runtime_checkable
class Algorithm(Protocol):
    """What :func:`mosdb.offline.train` drives.

    ``name``: short algorithm name recorded in ``run.json``. ``config``: the resolved config (a
    dataclass; written to ``config.json``). ``update`` returns scalar losses/statistics by name (floats
    or 0-d tensors); any non-finite value stops training with :class:`NaNLossError`. ``state_dict``
    must hold only what ``torch.load(weights_only=True)`` reads back (tensors, numbers, strings,
    lists, tuples, dicts).
    """

    name: str
    config: Any

    def sample(self, rng: np.random.Generator) -> Any: ...

    def update(self, batch: Any) -> Mapping[str, Any]: ...

    def policy(self, **kwargs: Any) -> Policy: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...
