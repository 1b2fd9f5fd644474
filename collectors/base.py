"""What MAPPO-L and MACPO share: per-agent networks, GAE, critic losses, the sequential update.

Both follow SafePO's multi-agent runners: every agent owns an actor (on its actor observation), a
reward critic and a cost critic (on the global state) and their optimisers; each iteration the agents
are updated one after another in a fresh random order, and agent k's surrogate is weighted by
M = prod_{j<k} pi_j^new / pi_j^old of the agents already updated (HAPPO's factor, detached).
The subclasses supply only the actor step (:meth:`SequentialAgents.update_agent`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
from torch import nn

from collectors.buffer import Rollout, gae, standardize
from collectors.networks import Actor, BatchedActors, Critic, ValueNorm, critic_inputs


@dataclass
class PolicyConfig:
    """Fields every collector algorithm has (defaults: SafePO's ``mamujoco`` block)."""

    hidden_size: int = 128
    """Width of every hidden layer."""
    layer_n: int = 2
    """Extra hidden blocks after the first (SafePO ``layer_N``; MAPPO-L 2, MACPO 1)."""
    gamma: float = 0.99
    """Discount, for rewards and costs alike."""
    gae_lambda: float = 0.95
    """GAE lambda, for rewards and costs alike."""
    critic_lr: float = 5e-4
    """Adam learning rate of both critics."""
    opti_eps: float = 1e-5
    """Adam epsilon."""
    clip_param: float = 0.2
    """Value-clipping range (MAPPO-L also clips its ratio with it)."""
    huber_delta: float = 10.0
    """Huber threshold of the value loss (on normalised returns)."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip of every Adam step."""
    value_loss_coef: float = 1.0
    """Scale of the critic losses."""
    num_epochs: int = 5
    """Passes over the rollout per iteration."""
    num_minibatches: int = 1
    """Minibatches per pass (SafePO: 1, one full-batch step per pass)."""
    std_x_coef: float = 1.0
    """std = sigmoid(log_std / std_x_coef) * std_y_coef."""
    std_y_coef: float = 0.5
    """Upper bound of the action std."""
    raw_env_actions: bool = False
    """Send the raw Gaussian sample to the env, as SafePO does (MuJoCo clamps the control, but the
    v4 control cost is computed on the raw action). False (MOSDB): the sample clipped to the bounds, so
    the reward is a function of the stored (executed, bounded) action. Shards store the bounded
    action either way."""

    @classmethod
    def from_dict(cls, data: dict):
        """Rebuild a config from ``asdict`` output; unknown keys are an error."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields: {', '.join(unknown)}")
        return cls(**data)

    def to_dict(self) -> dict:
        return asdict(self)


def _adam(module: nn.Module, lr: float, eps: float) -> torch.optim.Adam:
    return torch.optim.Adam(module.parameters(), lr=lr, eps=eps)


def huber(error: torch.Tensor, delta: float) -> torch.Tensor:
    """SafePO's elementwise Huber loss."""
    small = error.abs() <= delta
    return torch.where(small, error ** 2 / 2, delta * (error.abs() - delta / 2))


@dataclass
class AgentBatch:
    """One agent's view of a rollout, flattened over (T, N) into B rows (torch tensors)."""

    obs: torch.Tensor
    """(B, O)"""
    actions: torch.Tensor
    """(B, A_i) raw sampled actions."""
    critic_obs: torch.Tensor
    """(B, S)"""
    old_log_probs: torch.Tensor
    """(B,) under the policy that collected the rollout."""
    advantages: torch.Tensor
    """(B,) standardised reward advantages."""
    cost_advantages: torch.Tensor
    """(B,) standardised cost advantages."""
    returns: torch.Tensor
    """(B,) reward returns (GAE targets, unnormalised)."""
    cost_returns: torch.Tensor
    """(B,)"""
    value_preds: torch.Tensor
    """(B,) normalised reward-critic predictions at collection time (for value clipping)."""
    cost_preds: torch.Tensor
    """(B,)"""


class SequentialAgents:
    """Per-agent actors and critics updated in random order with the M factor (see module doc)."""

    name = "base"
    adv_eps = 1e-8  # SafePO's advantage-standardisation epsilon (MACPO uses 1e-5)

    def __init__(self, config: PolicyConfig, obs_dim: int, state_dim: int, action_dims: tuple[int, ...],
                 cost_limit: float, seed: int):
        self.config, self.cost_limit = config, float(cost_limit)
        self.action_dims = tuple(action_dims)
        c = config
        # Built under the caller's torch seed (mosdb.seeding.set_seed): init is reproducible.
        self.actors = [Actor(obs_dim, d, c.hidden_size, c.layer_n, c.std_x_coef, c.std_y_coef)
                       for d in self.action_dims]
        self.critics = [Critic(state_dim, c.hidden_size, c.layer_n) for _ in self.action_dims]
        self.cost_critics = [Critic(state_dim, c.hidden_size, c.layer_n) for _ in self.action_dims]
        # One normaliser per critic (SafePO shares the reward critic's between both; see docs).
        self.value_norms = [ValueNorm() for _ in self.action_dims]
        self.cost_norms = [ValueNorm() for _ in self.action_dims]
        self.critic_optims = [_adam(m, c.critic_lr, c.opti_eps) for m in self.critics]
        self.cost_optims = [_adam(m, c.critic_lr, c.opti_eps) for m in self.cost_critics]
        self.generator = torch.Generator().manual_seed(int(seed))
        self.episode_cost = 0.0
        """J_c: mean cost of the episodes that finished in the previous iteration (SafePO's lag)."""

    @property
    def num_agents(self) -> int:
        return len(self.actors)

    def batched_actors(self) -> BatchedActors:
        return BatchedActors(self.actors, self.action_dims)

    def observe_episode_costs(self, costs: list[float]) -> None:
        """Record the finished episodes' costs; an iteration with none keeps the last value."""
        if costs:
            self.episode_cost = float(np.mean(costs))

    # -- preparation -------------------------------------------------------------------------------
    @torch.no_grad()
    def _values(self, critic: Critic, norm: ValueNorm, critic_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        flat = torch.from_numpy(critic_obs.reshape(-1, critic_obs.shape[-1]))
        normalised = critic(flat)
        return (normalised.numpy().reshape(critic_obs.shape[:-1]),
                norm.denormalize(normalised).numpy().reshape(critic_obs.shape[:-1]))

    def agent_batch(self, rollout: Rollout, i: int, critic_obs: np.ndarray) -> AgentBatch:
        """GAE for agent i's reward and cost critics, flattened over (T, N); critic_obs (T+1, N, S)."""
        c, T = self.config, rollout.steps
        preds, values = self._values(self.critics[i], self.value_norms[i], critic_obs)
        cost_preds, cost_values = self._values(self.cost_critics[i], self.cost_norms[i], critic_obs)
        _, returns = gae(rollout.rewards[..., i], values, rollout.dones, c.gamma, c.gae_lambda)
        _, cost_returns = gae(rollout.costs[..., i], cost_values, rollout.dones, c.gamma, c.gae_lambda)
        # SafePO: advantage = return - V (denormalised), standardised over the whole rollout.
        advantages = standardize(returns - values[:-1], self.adv_eps)
        cost_advantages = standardize(cost_returns - cost_values[:-1], self.adv_eps)
        flat = lambda x: torch.from_numpy(np.ascontiguousarray(x).reshape(T * rollout.num_envs, *x.shape[2:]))  # noqa: E731
        obs = flat(rollout.obs[:-1, :, i])
        actions = flat(rollout.actions[:, :, i, :self.action_dims[i]])
        with torch.no_grad():
            old_log_probs, _ = self.actors[i].log_prob_entropy(obs, actions)
        return AgentBatch(obs=obs, actions=actions, critic_obs=flat(critic_obs[:-1]),
                          old_log_probs=old_log_probs, advantages=flat(advantages),
                          cost_advantages=flat(cost_advantages), returns=flat(returns),
                          cost_returns=flat(cost_returns), value_preds=flat(preds[:-1]),
                          cost_preds=flat(cost_preds[:-1]))

    def minibatches(self, size: int) -> list[torch.Tensor]:
        """Index sets of one pass (SafePO ``feed_forward_generator``: a permutation, remainder dropped)."""
        per = size // self.config.num_minibatches
        perm = torch.randperm(size, generator=self.generator)
        return [perm[k * per:(k + 1) * per] for k in range(self.config.num_minibatches)]

    # -- critics -----------------------------------------------------------------------------------
    def _value_loss(self, critic: Critic, norm: ValueNorm, obs, preds_old, returns) -> torch.Tensor:
        c = self.config
        values = critic(obs)
        clipped = preds_old + (values - preds_old).clamp(-c.clip_param, c.clip_param)
        norm.update(returns)
        target = norm.normalize(returns)
        return torch.max(huber(target - values, c.huber_delta), huber(target - clipped, c.huber_delta)).mean()

    def critic_step(self, i: int, batch: AgentBatch, idx: torch.Tensor) -> tuple[float, float]:
        """One Adam step of agent i's reward and cost critics on rows ``idx``; returns both losses."""
        c, losses = self.config, []
        for critic, norm, optim, preds, rets in (
                (self.critics[i], self.value_norms[i], self.critic_optims[i], batch.value_preds, batch.returns),
                (self.cost_critics[i], self.cost_norms[i], self.cost_optims[i], batch.cost_preds,
                 batch.cost_returns)):
            loss = self._value_loss(critic, norm, batch.critic_obs[idx], preds[idx], rets[idx])
            optim.zero_grad()
            (loss * c.value_loss_coef).backward()
            nn.utils.clip_grad_norm_(critic.parameters(), c.max_grad_norm)
            optim.step()
            losses.append(loss.item())
        return losses[0], losses[1]

    # -- the sequential update ---------------------------------------------------------------------
    def update_agent(self, i: int, batch: AgentBatch, factor: torch.Tensor) -> dict[str, float]:
        raise NotImplementedError

    def before_update(self) -> dict[str, float]:
        """Hook run once per iteration before the agents' updates (MAPPO-L: dual ascent)."""
        return {}

    def update(self, rollout: Rollout) -> dict[str, float]:
        """One iteration's update of every agent; returns scalar statistics (means over agents)."""
        stats: dict[str, list[float]] = {}
        for key, value in self.before_update().items():
            stats.setdefault(key, []).append(value)
        factor = torch.ones(rollout.steps * rollout.num_envs)
        critic_obs = critic_inputs(rollout.states)
        for i in torch.randperm(self.num_agents, generator=self.generator).tolist():
            batch = self.agent_batch(rollout, i, critic_obs)
            for key, value in self.update_agent(i, batch, factor).items():
                stats.setdefault(key, []).append(value)
            with torch.no_grad():
                new_log_probs, _ = self.actors[i].log_prob_entropy(batch.obs, batch.actions)
            factor = factor * torch.exp(new_log_probs - batch.old_log_probs)
        return {key: float(np.mean(values)) for key, values in stats.items()}

    # -- persistence -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue training exactly (torch.load(weights_only=True)-safe)."""
        return {
            "actors": [m.state_dict() for m in self.actors],
            "critics": [m.state_dict() for m in self.critics],
            "cost_critics": [m.state_dict() for m in self.cost_critics],
            "value_norms": [m.state_dict() for m in self.value_norms],
            "cost_norms": [m.state_dict() for m in self.cost_norms],
            "critic_optims": [o.state_dict() for o in self.critic_optims],
            "cost_optims": [o.state_dict() for o in self.cost_optims],
            "generator": self.generator.get_state(),
            "episode_cost": self.episode_cost,
        }

    def load_state_dict(self, state: dict) -> None:
        for key in ("actors", "critics", "cost_critics", "value_norms", "cost_norms", "critic_optims",
                    "cost_optims"):
            for obj, sub in zip(getattr(self, key), state[key], strict=True):
                obj.load_state_dict(sub)
        self.generator.set_state(state["generator"])
        self.episode_cost = float(state["episode_cost"])
