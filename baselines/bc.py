"""BC-All and BC-Safe: behaviour cloning of all trajectories, or of those within the cost limit (OSRL ``bc.py``).

Actor: MLP [256, 256] ReLU, tanh output; loss: MSE to the dataset action; Adam 1e-3. BC-Safe keeps
the trajectories whose (undiscounted, gamma = 1) team cost return is <= cost_limit. No reward
scaling (BC never reads rewards).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from baselines.common import (
    ActorPolicy,
    CentralizedAlgorithm,
    TransitionBatches,
    TransitionConfig,
    item,
    observation_dim,
)
from baselines.networks import MLPActor, count_parameters

BC_MODES = ("all", "safe")


@dataclass
class BCConfig(TransitionConfig):
    """BC hyperparameters (OSRL ``BCTrainConfig``; batch 64 as the paper)."""

    bc_mode: str = "all"
    """'all': every trajectory; 'safe': trajectories with cost return <= cost_limit."""
    reward_scale: float = 1.0
    """Unused by BC (OSRL does not scale for BC)."""
    actor_lr: float = 1e-3
    """Adam learning rate."""
    a_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Actor hidden layers."""


@dataclass
class BCSafeConfig(BCConfig):
    """BC-Safe: BC on the trajectories within the cost limit."""

    bc_mode: str = "safe"
    """'safe': trajectories with cost return <= cost_limit."""


class BC(CentralizedAlgorithm):
    """Behaviour cloning on the joint view."""

    name = "bc-all"
    config_class = BCConfig

    def __init__(self, config: BCConfig, spec, dataset=None):
        super().__init__(config, spec)
        if config.bc_mode not in BC_MODES:
            raise ValueError(f"unknown bc_mode {config.bc_mode!r}; expected one of {BC_MODES}")
        self.actor = MLPActor(observation_dim(spec, config.observation), sum(spec.action_dims), config.a_hidden_sizes)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.modules, self.optimizers = {"actor": self.actor}, {"actor_optim": self.actor_optim}
        if dataset is not None:
            view = dataset.centralized()
            episodes = None
            if config.bc_mode == "safe":
                episodes = np.flatnonzero(view.episode_cost_returns <= config.cost_limit)
                if episodes.size == 0:
                    raise ValueError(f"BC-Safe: no trajectory has cost return <= {config.cost_limit} "
                                     f"(lowest: {view.episode_cost_returns.min():g})")
            self.batches = TransitionBatches(view, spec, config.batch_size, config.observation,
                                             config.reward_scale, config.cost_scale, episodes)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        loss = F.mse_loss(self.actor(batch["observations"]), batch["actions"])
        self.actor_optim.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_optim.step()
        self.num_updates += 1
        return {"actor_loss": item(loss)}

    def policy(self) -> ActorPolicy:
        return self.actor_policy(lambda obs, _: self.actor(obs))


class BCSafe(BC):
    name = "bc-safe"
    config_class = BCSafeConfig


def count_params(spec, config: BCConfig | None = None) -> dict[str, int]:
    """The actor is all there is: total = execution."""
    n = count_parameters(BC(config or BCConfig(), spec).actor)
    return {"total": n, "execution": n}
