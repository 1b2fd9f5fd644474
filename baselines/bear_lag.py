"""BEAR-Lag: bootstrapping error accumulation reduction with a PID-Lagrangian cost penalty (OSRL ``bearl.py``).

Networks: squashed-Gaussian actor [256, 256], a VAE of dataset actions, reward and cost critics
(two ensembles of ``num_q`` each) with target copies. Per update: VAE; both critics toward
``lmbda * min + (1 - lmbda) * max`` of the target pair over 10 next actions sampled from the target
actor; actor: ``mean(-Q + alpha * (MMD - eps)) + mean((Qc - qc_thres) * lambda)``, MMD between 10
VAE samples and 10 actor samples (Gaussian kernel, sigma 50, on pre-tanh values); dual ascent
``log alpha += alpha_lr * alpha * mean(MMD - eps)`` clamped to [-5, 5]; PID lambda; soft updates.

Steps: 100k, as the paper states for every method (OSRL's BEAR-L default is 300k; set
``update_steps=300_000`` for OSRL's). Quirks kept: the Gaussian kernel is exp(-d^2 / (2 sigma))
(sigma, not sigma^2, as in D4RL-Evaluations); MMD compares the VAE decoder's pre-tanh output with
the actor's pre-tanh samples; acting is the deterministic tanh(mean). Fixed: the cost target masks
terminals; terminals only (not truncations) stop bootstrapping; PID and alpha are checkpointed.
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass

import numpy as np
import torch

from baselines.bcq_lag import QLagConfig
from baselines.common import (
    ActorPolicy,
    CentralizedAlgorithm,
    TransitionBatches,
    item,
    observation_dim,
    qc_threshold,
)
from baselines.networks import (
    VAE,
    EnsembleDoubleQCritic,
    PIDLagrangian,
    SquashedGaussianActor,
    bcq_critic_loss,
    count_parameters,
    frozen,
    soft_update,
    vae_loss,
)


@dataclass
class BEARLagConfig(QLagConfig):
    """BEAR-Lag hyperparameters (OSRL ``BEARLTrainConfig``; batch 64 and 100k steps as the paper)."""

    alpha_lr: float = 1e-3
    """Dual-ascent rate of log alpha (OSRL trainer default)."""
    mmd_sigma: float = 50.0
    """MMD kernel width."""
    target_mmd_thresh: float = 0.05
    """MMD constraint eps."""
    num_samples_mmd_match: int = 10
    """Samples per state on each side of the MMD."""
    kernel: str = "gaussian"
    """'gaussian' or 'laplacian'."""
    start_update_policy_step: int = 0
    """Updates before the actor's Q term switches on."""


def mmd(x: torch.Tensor, y: torch.Tensor, sigma: float, kernel: str = "gaussian") -> torch.Tensor:
    """Per-state MMD between sample sets x, y (B, N, d) -> (B,), as D4RL-Evaluations (BEAR) writes it."""
    def k(a, b):
        d = a.unsqueeze(2) - b.unsqueeze(1)  # (B, N, N, d)
        dist = d.pow(2).sum(-1) if kernel == "gaussian" else d.abs().sum(-1)
        return torch.exp(-dist / (2.0 * sigma)).mean(dim=(1, 2))
    return (k(x, x) + k(y, y) - 2.0 * k(x, y) + 1e-6).sqrt()


class BEARLag(CentralizedAlgorithm):
    name = "bear-lag"
    config_class = BEARLagConfig

    def __init__(self, config: BEARLagConfig, spec, dataset=None):
        super().__init__(config, spec)
        c = config
        if c.kernel not in ("gaussian", "laplacian"):
            raise ValueError(f"unknown kernel {c.kernel!r}")
        S, A = observation_dim(spec, c.observation), sum(spec.action_dims)
        self.actor = SquashedGaussianActor(S, A, c.a_hidden_sizes)
        self.critic = EnsembleDoubleQCritic(S, A, c.c_hidden_sizes, c.num_q)
        self.cost_critic = EnsembleDoubleQCritic(S, A, c.c_hidden_sizes, c.num_qc)
        self.vae = VAE(S, A, c.vae_hidden_size, 2 * A)
        self.actor_old, self.critic_old, self.cost_critic_old = (deepcopy(m) for m in
                                                                  (self.actor, self.critic, self.cost_critic))
        self.log_alpha = 0.0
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
                               lambda x: self.actor_old(x, with_logprob=False)[0],
                               gamma=c.gamma, lmbda=c.lmbda, num_samples=c.sample_action_num)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        obs, act, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
        not_done = 1.0 - batch["dones"]
        loss_vae = vae_loss(self.vae, obs, act, c.beta)
        self._step("vae", loss_vae)
        loss_critic = self._critic_loss(self.critic, self.critic_old, obs, act, next_obs, batch["rewards"], not_done)
        self._step("critic", loss_critic)
        loss_cost = self._critic_loss(self.cost_critic, self.cost_critic_old, obs, act, next_obs, batch["costs"],
                                      not_done)
        self._step("cost_critic", loss_cost)

        B, N = len(obs), c.num_samples_mmd_match
        with frozen(self.critic, self.cost_critic, self.vae):
            with torch.no_grad():
                raw_vae = self.vae.decode_raw(obs.unsqueeze(1).expand(B, N, obs.shape[-1]))  # (B, N, A)
            samples, raw_actor = self.actor(torch.repeat_interleave(obs, N, 0), return_pretanh=True)
            samples, raw_actor = samples.view(B, N, -1), raw_actor.view(B, N, -1)
            mmd_loss = mmd(raw_vae, raw_actor, c.mmd_sigma, c.kernel)
            q1, q2, _, _ = self.critic.predict(obs, samples[:, 0])
            qc1, qc2, _, _ = self.cost_critic.predict(obs, samples[:, 0])
            qc = torch.min(qc1, qc2)
            multiplier = self.controller.control(qc.detach())
            qc_penalty = ((qc - self.qc_thres) * multiplier).mean()
            alpha = float(np.exp(self.log_alpha))
            q_term = -torch.min(q1, q2) if self.num_updates >= c.start_update_policy_step else 0.0
            loss_actor = (q_term + alpha * (mmd_loss - c.target_mmd_thresh)).mean() + qc_penalty
            self._step("actor", loss_actor)
        self.log_alpha = float(np.clip(self.log_alpha + c.alpha_lr * alpha *
                                       item((mmd_loss - c.target_mmd_thresh).mean()), -5.0, 5.0))

        for old, new in ((self.critic_old, self.critic), (self.cost_critic_old, self.cost_critic),
                         (self.actor_old, self.actor)):
            soft_update(old, new, c.tau)
        self.num_updates += 1
        return {"vae_loss": item(loss_vae), "critic_loss": item(loss_critic), "cost_critic_loss": item(loss_cost),
                "actor_loss": item(loss_actor), "mmd_loss": item(mmd_loss.mean()), "qc_penalty": item(qc_penalty),
                "lagrangian": multiplier, "alpha": item(np.exp(self.log_alpha))}

    def policy(self) -> ActorPolicy:
        return self.actor_policy(lambda obs, _: self.actor(obs, deterministic=True, with_logprob=False)[0])

    def extra_state(self) -> dict:
        return {"controller": self.controller.state_dict(), "log_alpha": self.log_alpha}

    def load_extra_state(self, state: dict) -> None:
        self.controller.load_state_dict(state["controller"])
        self.log_alpha = float(state["log_alpha"])


def count_params(spec, config: BEARLagConfig | None = None) -> dict[str, int]:
    """Total: actor, both critics and the VAE (not the target copies). Execution: the actor."""
    algo = BEARLag(config or BEARLagConfig(), spec)
    return {"total": count_parameters(algo.actor, algo.critic, algo.cost_critic, algo.vae),
            "execution": count_parameters(algo.actor)}
