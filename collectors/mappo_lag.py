"""MAPPO-Lagrangian as in SafePO's ``safepo/multi_agent/mappolag.py``, with a working multiplier.

Per agent, per minibatch: the clipped PPO surrogate on the hybrid advantage ``A_r - lambda * A_c``
(both standardised), weighted by the sequential factor M, minus 0.01 x entropy; then one Adam step
of each critic (see :mod:`collectors.base`).

The multiplier, two ways (``lagrangian``):

- ``"dual-ascent"`` (MOSDB default, a deviation): once per iteration
  ``lambda <- max(0, lambda + lambda_lr * clip((J_c - d) / d, -1, 1))``, J_c the mean cost of the
  episodes that finished in the previous iteration. The violation is taken relative to the limit and
  clipped, because episode costs overshoot by hundreds (a random Swimmer costs ~430) but can fall
  short by at most d: the plain ``lambda_lr * (J_c - d)`` climbs to lambda ~ 10 in a few iterations
  and then needs a hundred to come down, which made the d = 25 and d = 15 runs identical. Here lambda
  moves by at most ``lambda_lr`` (0.5) per iteration either way, proportionally within one limit of
  it, and settles where J_c = d. (At 0.1 a 2x1Swimmer run was still far above every limit after 25
  iterations, so its runs at 25, 15 and 5 were identical too.)
- ``"safepo"``: SafePO's per-minibatch rule ``lambda <- relu(lambda - lr * Delta)`` with
  ``Delta = -mean((J_c - d)(1 - gamma) + rho * A_c)``, lr 1e-5, lambda_0 0.78. The 0.01-scaled,
  1e-5-rate step moves lambda by at most ~1e-4 per update, so it acts as a fixed penalty of 0.78.

Update schedule: MOSDB default 5 epochs x 10 minibatches (50 Adam steps per agent per iteration);
``MappoLagConfig.safepo()`` gives SafePO's 5 full-batch steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from collectors.base import AgentBatch, PolicyConfig, SequentialAgents, _adam

LAGRANGIANS = ("dual-ascent", "safepo")


@dataclass
class MappoLagConfig(PolicyConfig):
    """MAPPO-L hyperparameters; defaults are MOSDB's (see :meth:`safepo` for SafePO's exact ones)."""

    layer_n: int = 2
    """SafePO mamujoco: 3 hidden layers of 128."""
    critic_lr: float = 5e-4
    """SafePO mamujoco critic_lr."""
    actor_lr: float = 5e-4
    """Adam learning rate of the actors (SafePO mamujoco)."""
    entropy_coef: float = 0.01
    """Entropy bonus."""
    num_minibatches: int = 10
    """MOSDB: 10 minibatches per epoch (SafePO: 1); measured to learn within a CPU budget."""
    lagrangian: str = "dual-ascent"
    """``dual-ascent`` (MOSDB) or ``safepo`` (SafePO's near-constant multiplier)."""
    lambda_init: float = 0.0
    """Initial multiplier (SafePO: 0.78)."""
    lambda_lr: float = 0.5
    """Multiplier step: the most lambda moves per iteration (dual-ascent, at a violation of 100% of
    the limit or more), or SafePO's ``lagrangian_coef_rate`` per minibatch (safepo: 1e-5)."""

    def __post_init__(self):
        if self.lagrangian not in LAGRANGIANS:
            raise ValueError(f"lagrangian must be one of {LAGRANGIANS}, got {self.lagrangian!r}")

    @classmethod
    def safepo(cls, **overrides) -> MappoLagConfig:
        """SafePO's MAPPO-L exactly: 5 full-batch epochs and its multiplier rule."""
        base = dict(num_epochs=5, num_minibatches=1, lagrangian="safepo", lambda_init=0.78, lambda_lr=1e-5,
                    raw_env_actions=True)
        return cls(**{**base, **overrides})


class MappoLag(SequentialAgents):
    """Per-agent MAPPO-L with one multiplier per agent (SafePO keeps one per trainer)."""

    name = "mappo-lag"
    adv_eps = 1e-8

    def __init__(self, config: MappoLagConfig, obs_dim: int, state_dim: int, action_dims: tuple[int, ...],
                 cost_limit: float, seed: int):
        super().__init__(config, obs_dim, state_dim, action_dims, cost_limit, seed)
        self.actor_optims = [_adam(a, config.actor_lr, config.opti_eps) for a in self.actors]
        self.lambdas = [float(config.lambda_init)] * self.num_agents

    @property
    def multiplier(self) -> float:
        return float(sum(self.lambdas) / len(self.lambdas))

    def before_update(self) -> dict[str, float]:
        c = self.config
        if c.lagrangian == "dual-ascent":
            violation = (self.episode_cost - self.cost_limit) / max(self.cost_limit, 1.0)
            step = c.lambda_lr * min(1.0, max(-1.0, violation))
            self.lambdas = [max(0.0, lam + step) for lam in self.lambdas]
        return {}

    def safepo_multiplier_step(self, i: int, ratio: torch.Tensor, cost_adv: torch.Tensor) -> None:
        """SafePO's per-minibatch rule (``mappolag.py``: ``delta_lamda_lagr``)."""
        c = self.config
        delta = -((self.episode_cost - self.cost_limit) * (1 - c.gamma) + ratio * cost_adv).mean()
        self.lambdas[i] = max(0.0, self.lambdas[i] - c.lambda_lr * float(delta))

    def update_agent(self, i: int, batch: AgentBatch, factor: torch.Tensor) -> dict[str, float]:
        c, actor, optim = self.config, self.actors[i], self.actor_optims[i]
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "cost_value_loss": 0.0, "entropy": 0.0, "ratio": 0.0}
        steps = 0
        for _ in range(c.num_epochs):
            for idx in self.minibatches(batch.obs.shape[0]):
                log_probs, entropy = actor.log_prob_entropy(batch.obs[idx], batch.actions[idx])
                ratio = torch.exp(log_probs - batch.old_log_probs[idx])
                adv = batch.advantages[idx] - self.lambdas[i] * batch.cost_advantages[idx]
                surrogate = torch.min(ratio * adv, ratio.clamp(1 - c.clip_param, 1 + c.clip_param) * adv)
                policy_loss = -(factor[idx] * surrogate).mean()
                optim.zero_grad()
                (policy_loss - c.entropy_coef * entropy).backward()
                nn.utils.clip_grad_norm_(actor.parameters(), c.max_grad_norm)
                optim.step()
                if c.lagrangian == "safepo":
                    self.safepo_multiplier_step(i, ratio.detach(), batch.cost_advantages[idx])
                value_loss, cost_value_loss = self.critic_step(i, batch, idx)
                for key, value in (("policy_loss", policy_loss.item()), ("value_loss", value_loss),
                                   ("cost_value_loss", cost_value_loss), ("entropy", entropy.item()),
                                   ("ratio", float(ratio.detach().mean()))):
                    stats[key] += value
                steps += 1
        out = {key: value / max(steps, 1) for key, value in stats.items()}
        out["lambda"] = self.lambdas[i]
        return out

    def state_dict(self) -> dict:
        return {**super().state_dict(), "actor_optims": [o.state_dict() for o in self.actor_optims],
                "lambdas": list(self.lambdas)}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        for optim, sub in zip(self.actor_optims, state["actor_optims"], strict=True):
            optim.load_state_dict(sub)
        self.lambdas = [float(v) for v in state["lambdas"]]
