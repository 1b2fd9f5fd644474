"""COptiDICE: offline constrained RL via stationary distribution correction (Lee et al., 2022; OSRL ``coptidice.py``).

Networks: nu(s) and chi(s), each an ensemble of ``num_nu`` state-value networks [256, 256] (min
taken), a squashed-Gaussian actor, scalars lambda and tau (softplus-parametrised). Per update:
e = r - lambda c + gamma (1 - d) nu(s') - nu(s); w = relu(f'^-1(e / alpha)) with f = soft-chi;
nu loss (1 - gamma) E[nu(s0)] + E[w e - alpha f(w)]; chi/tau: a KL-bounded (eps = 0.01) upper bound
of the policy's cost; lambda loss lambda (qc_thres - weighted cost); policy: w-weighted Gaussian
log-likelihood of the dataset action with 0.1 * std noise on observations and actions. E[nu(s0)] is
estimated as OSRL does: nu(s) * is_init / (share of initial states), over the uniform batch.

Quirks kept: qc_thres is the per-step cost target of the Q methods (OSRL issue #28 questions it):
kappa (1 - gamma^T) / ((1 - gamma) T) = 2.5 at kappa 25, T 1000, above any per-step cost, so the
constraint never binds. ``cost_threshold="per-step"`` uses kappa / T (0.025) instead. Measured with
``python -m benchmarks.fidelity.coptidice_threshold`` on the raw 9l8Humanoid lite warm-up shards
(9,360 episodes, mean cost 15.4; 500 updates, seed 0, 2026-12-14):
OSRL's threshold, lambda fell on 499 of 499 steps (1.31 -> 1.28) while the weighted cost stayed at
0.06 on average (at most 0.10); per-step, lambda rose on every step (1.31 -> 1.35), the same weighted
cost now being above its threshold. OSRL's stays the default, for comparability with the paper. Also kept:
the policy's likelihood is that of the *pre-tanh* Gaussian evaluated at the raw dataset action.
Fixed: OSRL acts with tanh(mean) of that Gaussian, i.e. with a squashing it was never trained under
(a fitted mean of 1.0 becomes 0.76); here acting takes the mean clamped to the action bounds.
Terminals only (not truncations) stop bootstrapping.
"""

from __future__ import annotations

import math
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
    joint_observations,
    observation_dim,
    qc_threshold,
)
from baselines.networks import EnsembleQCritic, SquashedGaussianActor, count_parameters, normal_log_prob

COST_THRESHOLDS = ("osrl", "per-step")


@dataclass
class COptiDICEConfig(TransitionConfig):
    """COptiDICE hyperparameters (OSRL ``COptiDICETrainConfig``; batch 64 as the paper)."""

    actor_lr: float = 1e-4
    """Actor Adam learning rate."""
    critic_lr: float = 1e-4
    """nu and chi Adam learning rate."""
    scalar_lr: float = 1e-4
    """lambda and tau Adam learning rate."""
    a_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Actor hidden layers."""
    c_hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """nu and chi hidden layers."""
    alpha: float = 0.5
    """f-divergence regularisation strength."""
    gamma: float = 0.99
    """Discount."""
    cost_ub_epsilon: float = 0.01
    """KL budget of the cost upper bound (0: use the plain weighted cost)."""
    f_type: str = "softchi"
    """'softchi', 'chi2' or 'kl'."""
    num_nu: int = 2
    """nu networks."""
    num_chi: int = 2
    """chi networks."""
    cost_threshold: str = "osrl"
    """Threshold the weighted per-step cost is held to. ``osrl``: the Q methods' kappa (1 - gamma^T) /
    ((1 - gamma) T) (2.5 at kappa 25, T 1000, above any per-step cost, so the constraint never binds;
    kept for comparability with the paper); ``per-step``: kappa / T, the per-step cost of an episode
    exactly at the limit (0.025)."""

    def __post_init__(self):
        if self.cost_threshold not in COST_THRESHOLDS:
            raise ValueError(f"cost_threshold must be one of {COST_THRESHOLDS}, got {self.cost_threshold!r}")


def f_divergence(f_type: str):
    """(f, inverse of f') of the named f-divergence (DeepMind's constrained_optidice)."""
    if f_type == "chi2":
        return (lambda x: 0.5 * (x - 1) ** 2), (lambda x: x + 1)
    if f_type == "softchi":
        return ((lambda x: torch.where(x < 1, x * (torch.log(x + 1e-10) - 1) + 1, 0.5 * (x - 1) ** 2)),
                (lambda x: torch.where(x < 0, torch.exp(x.clamp(max=0.0)), x + 1)))
    if f_type == "kl":
        return (lambda x: x * torch.log(x + 1e-10)), (lambda x: torch.exp(x - 1))
    raise ValueError(f"unknown f_type {f_type!r}")


def _std(values: np.ndarray, transform, chunk: int = 65536) -> np.ndarray:
    """Per-feature std of transform(values) over all rows, in chunks (joint observations can be wide)."""
    total, total_sq, n = 0.0, 0.0, 0
    for i in range(0, len(values), chunk):
        x = transform(values[i:i + chunk]).astype(np.float64)
        total, total_sq, n = total + x.sum(0), total_sq + (x * x).sum(0), n + len(x)
    mean = total / n
    return np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0)).astype(np.float32)


class COptiDICE(CentralizedAlgorithm):
    name = "coptidice"
    config_class = COptiDICEConfig

    def __init__(self, config: COptiDICEConfig, spec, dataset=None):
        super().__init__(config, spec)
        c = config
        S, A = observation_dim(spec, c.observation), sum(spec.action_dims)
        self.f, self.f_prime_inv = f_divergence(c.f_type)
        self.actor = SquashedGaussianActor(S, A, c.a_hidden_sizes)
        self.nu = EnsembleQCritic(S, 0, c.c_hidden_sizes, c.num_nu)
        self.chi = EnsembleQCritic(S, 0, c.c_hidden_sizes, c.num_chi)
        self.lmbda = torch.nn.Parameter(torch.ones(1))
        self.tau = torch.nn.Parameter(torch.ones(1))
        episode_len = c.episode_len or spec.episode_len
        self.qc_thres = (qc_threshold(c.cost_limit, c.gamma, episode_len) if c.cost_threshold == "osrl"
                         else c.cost_limit / episode_len)
        self.obs_std, self.act_std = torch.zeros(S), torch.zeros(A)
        self.init_proportion = 1.0
        self.modules = {"actor": self.actor, "nu": self.nu, "chi": self.chi}
        self.optimizers = {"actor": torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr),
                           "nu": torch.optim.Adam(self.nu.parameters(), lr=c.critic_lr),
                           "chi": torch.optim.Adam(self.chi.parameters(), lr=c.critic_lr),
                           "lmbda": torch.optim.Adam([self.lmbda], lr=c.scalar_lr),
                           "tau": torch.optim.Adam([self.tau], lr=c.scalar_lr)}
        if dataset is not None:
            view = dataset.centralized()
            self.batches = TransitionBatches(view, spec, c.batch_size, c.observation, c.reward_scale, c.cost_scale)
            self.init_proportion = self.batches.init_proportion
            self.obs_std = torch.from_numpy(_std(view.states, lambda s: joint_observations(s, spec, c.observation)))
            self.act_std = torch.from_numpy(view.actions.std(0).astype(np.float32))

    def _w(self, obs, next_obs, rewards, costs, not_done, lmbda):
        """nu(s), e_{lambda, nu}(s, a, s') and the optimal ratio w(s, a)."""
        nu_s, _ = self.nu.predict(obs)
        nu_next, _ = self.nu.predict(next_obs)
        e = rewards - lmbda * costs + self.config.gamma * not_done * nu_next - nu_s
        return nu_s, e, F.relu(self.f_prime_inv(e / self.config.alpha))

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        obs, next_obs, act = batch["observations"], batch["next_observations"], batch["actions"]
        r, cost, is_init, not_done = batch["rewards"], batch["costs"], batch["is_init"], 1.0 - batch["dones"]
        lmbda = F.softplus(self.lmbda)
        nu_s, e, w = self._w(obs, next_obs, r, cost, not_done, lmbda.detach())
        w_ng = w.detach()

        tau = F.softplus(self.tau)
        if c.cost_ub_epsilon == 0:
            weighted_c = (w_ng * cost).mean()
            chi_loss = tau_loss = d_kl = torch.zeros(())
        else:
            chi_s, _ = self.chi.predict(obs)
            chi_next, _ = self.chi.predict(next_obs)
            ell = (1 - c.gamma) * chi_s * is_init / self.init_proportion \
                + w_ng * (cost + c.gamma * not_done * chi_next - chi_s)
            logits = ell / tau.detach()
            weights = torch.softmax(logits, dim=0) * len(obs)
            log_weights = torch.log_softmax(logits, dim=0) + math.log(len(obs))
            d_kl = (weights * log_weights - weights + 1).mean()
            weighted_c = (weights * w_ng * cost).mean()  # an upper bound of the policy's cost
            chi_loss = (weights * ell).mean()
            self._step("chi", chi_loss)
            tau_loss = tau * (c.cost_ub_epsilon - d_kl.detach())
            self._step("tau", tau_loss)

        nu_loss = (1 - c.gamma) * (nu_s * is_init / self.init_proportion).mean() + (w * e - c.alpha * self.f(w)).mean()
        self._step("nu", nu_loss)
        lmbda_loss = lmbda * (self.qc_thres - weighted_c.detach())
        self._step("lmbda", lmbda_loss.sum())

        # Policy extraction: weighted maximum likelihood with small noise on observations and actions.
        mu, std = self.actor.distribution(obs + torch.randn_like(obs) * self.obs_std * 0.1)
        with torch.no_grad():
            _, _, w = self._w(obs, next_obs, r, cost, not_done, lmbda.detach())  # pre-step lambda, as OSRL
        noisy_act = act + torch.randn_like(act) * self.act_std * 0.1
        actor_loss = -(w * normal_log_prob(noisy_act, mu, std.log()).sum(-1)).mean()
        self._step("actor", actor_loss)
        self.num_updates += 1
        return {"nu_loss": item(nu_loss), "chi_loss": item(chi_loss), "tau_loss": item(tau_loss),
                "lmbda_loss": item(lmbda_loss), "actor_loss": item(actor_loss), "d_kl": item(d_kl),
                "td_error": item(e.pow(2).mean()), "lmbda": item(F.softplus(self.lmbda)),
                "tau": item(F.softplus(self.tau)), "weighted_cost": item(weighted_c)}

    def policy(self) -> ActorPolicy:
        return self.actor_policy(lambda obs, _: self.actor.distribution(obs)[0].clamp(-1.0, 1.0))

    def extra_state(self) -> dict:
        return {"lmbda": self.lmbda.detach().clone(), "tau": self.tau.detach().clone(), "obs_std": self.obs_std,
                "act_std": self.act_std, "init_proportion": self.init_proportion}

    def load_extra_state(self, state: dict) -> None:
        with torch.no_grad():
            self.lmbda.copy_(state["lmbda"])
            self.tau.copy_(state["tau"])
        self.obs_std, self.act_std = state["obs_std"], state["act_std"]
        self.init_proportion = float(state["init_proportion"])


def count_params(spec, config: COptiDICEConfig | None = None) -> dict[str, int]:
    """Total: actor, nu and chi networks (not the two scalars). Execution: the actor."""
    algo = COptiDICE(config or COptiDICEConfig(), spec)
    return {"total": count_parameters(algo.actor, algo.nu, algo.chi), "execution": count_parameters(algo.actor)}
