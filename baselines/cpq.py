"""CPQ: constraints penalized Q-learning (Xu et al., 2022), as OSRL implements it (``cpq.py``).

Networks: squashed-Gaussian actor [256, 256], reward and cost critics (``num_q`` Q networks each)
with targets, and a VAE that flags out-of-distribution actions. Per update: VAE; reward critic
toward ``r + gamma (1 - d) 1[Qc'(s', a') <= q_thres] Q'(s', a')``; cost critic toward
``c + gamma (1 - d) Qc'(s', a')`` minus ``alpha (Qc(s, a_ood) - qc_thres)`` where a_ood are policy
samples whose VAE KL is at or above the batch's 0.75 quantile; ``log alpha += alpha_lr * alpha *
(qc_thres - Qc_ood)`` clamped to [-5, 5]; actor: ``-mean(1[Qc <= q_thres] Q)``; soft updates.
q_thres is the per-step cost target, qc_thres = 1.5 q_thres.

OSRL's formulation is the default, quirks included: Qc_ood comes from the *target* cost critic under
``no_grad`` on the pre-tanh policy samples (OSRL's ``pi_dist.sample``), so the OOD penalty changes the
loss value but never its gradient, and the cost critic is plain cost FQE; the reward and cost targets
draw their own next actions; Qc_ood averages over all 10 samples with the in-distribution ones
counted as 0; the actor has no entropy term; acting is the deterministic tanh(mean).
``ood_gradient=True`` is CPQ's intent instead (the trained cost critic, with gradient, on squashed
samples). It diverges on low-cost data: on a 2x4Ant dataset qc_ood reached 116 against a threshold
of 3.75, the cost-critic loss 7e3, and the actor's gradient was exactly zero on 332 of 500 steps
(every Qc above the threshold), while OSRL's formulation stayed bounded (loss about 4.6). Measured
again here (random-play 2x4Ant shard, 4 x 200 steps, [64, 64] networks, 500 updates, seed 0; the
test ``test_cpq_cost_critic_stays_bounded_on_low_cost_data``): OSRL's formulation, largest |loss| of
the last 100 steps 4.7, qc_ood -0.06, no step with a zero actor gradient; ``ood_gradient=True``,
1749, 70.4 and 230 of 500 steps.
Fixed in both: the cost target masks terminals (OSRL bootstraps costs through them); terminals only
(not truncations) stop bootstrapping.
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field

import numpy as np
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
    EnsembleQCritic,
    SquashedGaussianActor,
    count_parameters,
    ensemble_mse,
    frozen,
    soft_update,
    vae_loss,
)


@dataclass
class CPQConfig(TransitionConfig):
    """CPQ hyperparameters (OSRL ``CPQTrainConfig``; batch 64 as the paper)."""

    actor_lr: float = 1e-4
    """Actor Adam learning rate."""
    critic_lr: float = 1e-3
    """Critics' Adam learning rate."""
    alpha_lr: float = 1e-4
    """Dual-ascent rate of log alpha."""
    vae_lr: float = 1e-3
    """VAE Adam learning rate."""
    beta: float = 0.5
    """VAE KL weight."""
    qc_scalar: float = 1.5
    """qc_thres = qc_scalar * q_thres."""
    a_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Actor hidden layers."""
    c_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Critic hidden layers."""
    vae_hidden_size: int = 400
    """VAE hidden width."""
    sample_action_num: int = 10
    """Policy samples per state for the OOD term."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Soft target update rate."""
    num_q: int = 2
    """Reward Q networks."""
    num_qc: int = 2
    """Cost Q networks."""
    ood_gradient: bool = False
    """False (OSRL): Qc_ood from the target cost critic, no gradient, pre-tanh samples. True: the
    trained cost critic with gradient on squashed samples (diverges on low-cost data; module doc)."""


class CPQ(CentralizedAlgorithm):
    name = "cpq"
    config_class = CPQConfig

    def __init__(self, config: CPQConfig, spec, dataset=None):
        super().__init__(config, spec)
        c = config
        S, A = observation_dim(spec, c.observation), sum(spec.action_dims)
        self.actor = SquashedGaussianActor(S, A, c.a_hidden_sizes)
        self.critic = EnsembleQCritic(S, A, c.c_hidden_sizes, c.num_q)
        self.cost_critic = EnsembleQCritic(S, A, c.c_hidden_sizes, c.num_qc)
        self.vae = VAE(S, A, c.vae_hidden_size, 2 * A)
        self.critic_old, self.cost_critic_old = deepcopy(self.critic), deepcopy(self.cost_critic)
        self.log_alpha = 0.0
        self.q_thres = qc_threshold(c.cost_limit, c.gamma, c.episode_len or spec.episode_len)
        self.qc_thres = c.qc_scalar * self.q_thres
        self.modules = {"actor": self.actor, "critic": self.critic, "cost_critic": self.cost_critic, "vae": self.vae,
                        "critic_old": self.critic_old, "cost_critic_old": self.cost_critic_old}
        self.optimizers = {"actor": torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr),
                           "critic": torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr),
                           "cost_critic": torch.optim.Adam(self.cost_critic.parameters(), lr=c.critic_lr),
                           "vae": torch.optim.Adam(self.vae.parameters(), lr=c.vae_lr)}
        if dataset is not None:
            self.batches = TransitionBatches(dataset.centralized(), spec, c.batch_size, c.observation,
                                             c.reward_scale, c.cost_scale)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        obs, act, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
        not_done = 1.0 - batch["dones"]
        loss_vae = vae_loss(self.vae, obs, act, c.beta)
        self._step("vae", loss_vae)

        with torch.no_grad():
            next_act, _ = self.actor(next_obs, with_logprob=False)
            q_next, _ = self.critic_old.predict(next_obs, next_act)
            qc_next, _ = self.cost_critic_old.predict(next_obs, next_act)
            backup = batch["rewards"] + c.gamma * not_done * (qc_next <= self.q_thres) * q_next
        loss_critic = ensemble_mse(backup, self.critic(obs, act))
        self._step("critic", loss_critic)

        # Cost critic: TD toward the target (its own next-action sample, as OSRL draws), pushed up on
        # out-of-distribution policy actions.
        B, N = len(obs), c.sample_action_num
        with torch.no_grad():
            next_act, _ = self.actor(next_obs, with_logprob=False)
            qc_next, _ = self.cost_critic_old.predict(next_obs, next_act)
            cost_backup = batch["costs"] + c.gamma * not_done * qc_next
            mu, std = self.actor.distribution(obs)
            ood_act = (mu + std * torch.randn((N, *mu.shape), device=mu.device)).reshape(N * B, -1)
            if c.ood_gradient:
                ood_act = torch.tanh(ood_act)
            stacked = obs.unsqueeze(0).expand(N, *obs.shape).reshape(N * B, -1)
            kl = VAE.kl(*self.vae.encode(stacked, ood_act)).mean(-1).view(N, B)
            is_ood = (kl >= torch.quantile(kl, 0.75)).float()
        ood_critic = self.cost_critic if c.ood_gradient else self.cost_critic_old
        with torch.set_grad_enabled(c.ood_gradient):
            qc_sampled, _ = ood_critic.predict(stacked, ood_act)
        qc_ood = (is_ood * qc_sampled.view(N, B)).mean(0)  # (B,)
        alpha = float(np.exp(self.log_alpha))
        loss_cost = ensemble_mse(cost_backup, self.cost_critic(obs, act)) - alpha * (qc_ood.mean() - self.qc_thres)
        self._step("cost_critic", loss_cost)
        self.log_alpha = float(np.clip(self.log_alpha + c.alpha_lr * alpha * (self.qc_thres - item(qc_ood.mean())),
                                       -5.0, 5.0))

        with frozen(self.critic, self.cost_critic):
            actions, _ = self.actor(obs, with_logprob=False)
            q_pi, _ = self.critic.predict(obs, actions)
            qc_pi, _ = self.cost_critic.predict(obs, actions)
            loss_actor = -((qc_pi <= self.q_thres) * q_pi).mean()
            self._step("actor", loss_actor)

        soft_update(self.critic_old, self.critic, c.tau)
        soft_update(self.cost_critic_old, self.cost_critic, c.tau)
        self.num_updates += 1
        return {"vae_loss": item(loss_vae), "critic_loss": item(loss_critic), "cost_critic_loss": item(loss_cost),
                "actor_loss": item(loss_actor), "qc_ood": item(qc_ood.mean()), "alpha": item(np.exp(self.log_alpha))}

    def policy(self) -> ActorPolicy:
        return self.actor_policy(lambda obs, _: self.actor(obs, deterministic=True, with_logprob=False)[0])

    def extra_state(self) -> dict:
        return {"log_alpha": self.log_alpha}

    def load_extra_state(self, state: dict) -> None:
        self.log_alpha = float(state["log_alpha"])


def count_params(spec, config: CPQConfig | None = None) -> dict[str, int]:
    """Total: actor, both critics and the VAE (not the target copies). Execution: the actor."""
    algo = CPQ(config or CPQConfig(), spec)
    return {"total": count_parameters(algo.actor, algo.critic, algo.cost_critic, algo.vae),
            "execution": count_parameters(algo.actor)}
