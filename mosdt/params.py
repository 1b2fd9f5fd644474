"""Parameter counts of MOSDT and its variants (Table 4): total (training) and execution (students).

The network is built on the meta device, so counting allocates nothing. The learnable entropy
weights are plain tensors outside the network, as CDT's temperature, and are not counted.
"""

from __future__ import annotations

import torch

from mosdb.data import task_layout
from mosdb.envs import get_task
from mosdt.config import MOSDTConfig
from mosdt.model import MOSDT


def count_params(algo: str, spec, variant: str = "mosdt", obs_mode: str = "state-id") -> dict[str, int]:
    """The ``mosdb.offline.params`` registry's entry point (``algo`` is "mosdt")."""
    return count_parameters(spec.name, variant, obs_mode)


def count_parameters(task: str, variant: str = "mosdt", obs_mode: str = "state-id",
                     obs_dim: int | None = None) -> dict[str, int]:
    """``{"total": int, "execution": int}`` for MOSDT ``variant`` on ``task``.

    ``obs_dim``: per-agent observation dim; default: the task's actor observation (state-id) or its
    largest local observation (local).
    """
    spec = get_task(task)
    if obs_dim is None:
        obs_dim = max(spec.obs_dims) if obs_mode == "state-id" else max(task_layout(spec.name).local_obs_dims)
    cfg = MOSDTConfig(task=spec.name, variant=variant, obs_mode=obs_mode).resolved(episode_len=spec.episode_len)
    with torch.device("meta"):
        model = MOSDT(cfg, obs_dim, spec.action_dims)
    return {"total": sum(p.numel() for p in model.parameters()),
            "execution": sum(p.numel() for p in model.execution_parameters())}
