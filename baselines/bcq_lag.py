"""BCQ-Lag: batch-constrained Q-learning with a PID-Lagrangian cost penalty (OSRL ``bcql.py``).

Networks: a VAE of dataset actions (hidden 400, latent 2 * act_dim), a perturbation actor on
(s, VAE action) with tanh hidden units, reward and cost critics that are each two ensembles of
``num_q`` Q networks ([256, 256]), and target copies. Per update: VAE (MSE + 0.5 KL); both critics
toward ``lmbda * min + (1 - lmbda) * max`` of the target pair, maximised over 10 VAE-sampled next
actions; actor: ``-min Q + mean((Qc - qc_thres) * lambda)`` with lambda from the PID controller on
the batch cost value; soft target updates (tau 0.005).

Quirks kept: acting uses one VAE sample plus the perturbation (no argmax over samples, unlike the
original BCQ), so the policy is stochastic; the per-step cost target
qc_thres = kappa (1 - gamma^T) / ((1 - gamma) T). Fixed: the cost critic's target masks terminal
steps like the reward critic's (OSRL bootstraps the cost through terminals); terminals only, not
time-limit truncations, stop bootstrapping (OSRL's ``done`` includes timeouts); the PID state is
saved in checkpoints.
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field

import torch

from baselines.common import (
    ActorPolicy,
    CentralizedAlgorithm,
    TransitionBatches,
    TransitionConfig,
    item,
    observation_dim,
    qc_threshold,
)
from baselines.networks import (
    VAE,
    EnsembleDoubleQCritic,
    PerturbationActor,
    PIDLagrangian,
    bcq_critic_loss,
    count_parameters,
    frozen,
    soft_update,
    vae_loss,
)


@dataclass
class QLagConfig(TransitionConfig):
    """Fields BCQ-Lag and BEAR-Lag share (OSRL's defaults for both)."""

    actor_lr: float = 1e-3
    """Actor Adam learning rate."""
    critic_lr: float = 1e-3
    """Reward and cost critics' Adam learning rate."""
    vae_lr: float = 1e-3
    """VAE Adam learning rate."""
    lmbda: float = 0.75
    """Weight of the min in the clipped double-Q target."""
    beta: float = 0.5
    """VAE KL weight."""
    a_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Actor hidden layers."""
    c_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Critic hidden layers."""
    vae_hidden_size: int = 400
    """VAE hidden width."""
    sample_action_num: int = 10
    """Next actions sampled per target."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Soft target update rate."""
    num_q: int = 2
    """Q networks per ensemble of the reward critic."""
    num_qc: int = 2
    """Q networks per ensemble of the cost critic."""
    kp: float = 0.1
    """PID proportional gain."""
    ki: float = 0.003
    """PID integral gain."""
    kd: float = 0.001
    """PID derivative gain."""


@dataclass
class BCQLagConfig(QLagConfig):
    """BCQ-Lag hyperparameters (OSRL ``BCQLTrainConfig``; batch 64 as the paper)."""

    phi: float = 0.05
    """Perturbation range (fraction of the action bound)."""


class BCQLag(CentralizedAlgorithm):
    name = "bcq-lag"
    config_class = BCQLagConfig

    def __init__(self, config: BCQLagConfig, spec, dataset=None):
        super().__init__(config, spec)
        c = config
        S, A = observation_dim(spec, c.observation), sum(spec.action_dims)
        self.actor = PerturbationActor(S, A, c.a_hidden_sizes, c.phi)
        self.critic = EnsembleDoubleQCritic(S, A, c.c_hidden_sizes, c.num_q)
        self.cost_critic = EnsembleDoubleQCritic(S, A, c.c_hidden_sizes, c.num_qc)
        self.vae = VAE(S, A, c.vae_hidden_size, 2 * A)
        self.actor_old, self.critic_old, self.cost_critic_old = (deepcopy(m) for m in
                                                                  (self.actor, self.critic, self.cost_critic))
        self.qc_thres = qc_threshold(c.cost_limit, c.gamma, c.episode_len or spec.episode_len)
        self.controller = PIDLagrangian(c.kp, c.ki, c.kd, self.qc_thres)
        self.modules = {"actor": self.actor, "critic": self.critic, "cost_critic": self.cost_critic, "vae": self.vae,
                        "actor_old": self.actor_old, "critic_old": self.critic_old,
                        "cost_critic_old": self.cost_critic_old}
        self.optimizers = {"actor": torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr),
                           "critic": torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr),
                           "cost_critic": torch.optim.Adam(self.cost_critic.parameters(), lr=c.critic_lr),
                           "vae": torch.optim.Adam(self.vae.parameters(), lr=c.vae_lr)}
        if dataset is not None:
            self.batches = TransitionBatches(dataset.centralized(), spec, c.batch_size, c.observation,
                                             c.reward_scale, c.cost_scale)

    def _critic_loss(self, critic, critic_old, obs, act, next_obs, signal, not_done) -> torch.Tensor:
        c = self.config
        return bcq_critic_loss(critic, critic_old, obs, act, next_obs, signal, not_done,
                               lambda x: self.actor_old(x, self.vae.decode(x)),
                               gamma=c.gamma, lmbda=c.lmbda, num_samples=c.sample_action_num)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        obs, act, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
        not_done = 1.0 - batch["dones"]
        loss_vae = vae_loss(self.vae, obs, act, self.config.beta)
        self._step("vae", loss_vae)
        loss_critic = self._critic_loss(self.critic, self.critic_old, obs, act, next_obs, batch["rewards"], not_done)
        self._step("critic", loss_critic)
        loss_cost = self._critic_loss(self.cost_critic, self.cost_critic_old, obs, act, next_obs, batch["costs"],
                                      not_done)
        self._step("cost_critic", loss_cost)

        with frozen(self.critic, self.cost_critic, self.vae):
            actions = self.actor(obs, self.vae.decode(obs))
            q1, q2, _, _ = self.critic.predict(obs, actions)
            qc1, qc2, _, _ = self.cost_critic.predict(obs, actions)
            qc_pi = torch.min(qc1, qc2)
            multiplier = self.controller.control(qc_pi.detach())
            qc_penalty = ((qc_pi - self.qc_thres) * multiplier).mean()
            loss_actor = -torch.min(q1, q2).mean() + qc_penalty
            self._step("actor", loss_actor)

        for old, new in ((self.critic_old, self.critic), (self.cost_critic_old, self.cost_critic),
                         (self.actor_old, self.actor)):
            soft_update(old, new, self.config.tau)
        self.num_updates += 1
        return {"vae_loss": item(loss_vae), "critic_loss": item(loss_critic), "cost_critic_loss": item(loss_cost),
                "actor_loss": item(loss_actor), "qc_penalty": item(qc_penalty), "lagrangian": multiplier}

    def policy(self, seed: int = 0) -> ActorPolicy:
        """Stochastic acting (one VAE sample per step), reproducible from ``seed``."""
        return self.actor_policy(lambda obs, g: self.actor(obs, self.vae.decode(obs, generator=g)), seed=seed)

    def extra_state(self) -> dict:
        return {"controller": self.controller.state_dict()}

    def load_extra_state(self, state: dict) -> None:
        self.controller.load_state_dict(state["controller"])


def count_params(spec, config: BCQLagConfig | None = None) -> dict[str, int]:
    """Total: actor, both critics and the VAE (not the target copies). Execution: actor + VAE decoder."""
    algo = BCQLag(config or BCQLagConfig(), spec)
    total = count_parameters(algo.actor, algo.critic, algo.cost_critic, algo.vae)
    return {"total": total, "execution": count_parameters(algo.actor, algo.vae.d1, algo.vae.d2, algo.vae.d3)}
