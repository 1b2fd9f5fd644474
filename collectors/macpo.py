"""MACPO as in SafePO's ``safepo/multi_agent/macpo.py``: per-agent CPO steps in random order.

Per agent, per minibatch: one Adam step of each critic, then a CPO step of the actor. With
``L_r = mean(rho * M * A_r)`` and ``L_c = mean(rho * M * A_c)`` (standardised advantages), SafePO takes
``g = grad(-L_r)`` and ``b = grad(L_c)``, solves ``H x = g`` and ``H x = b`` by 10 conjugate-gradient
iterations (H the Fisher of the mean KL, damping 0.1), forms ``q = g'H^-1 g``, ``r = g'H^-1 b``,
``s = b'H^-1 b`` and ``c = (J_c - d)(1 - gamma)``, and picks the dual case (:func:`cpo_step`). A
backtracking line search then accepts the first ``theta - fraction_coef * 0.5**i * x`` (x capped at
norm 0.5) whose KL is below target, whose cost surrogate rose by at most ``max(-c, 0)``, and whose
reward surrogate improved (cases 2-4); otherwise the actor is restored.

Note: SafePO's ``g`` is the gradient of the reward *loss*, so its ``r`` has the opposite sign of
CPO's (Achiam et al.); case selection does not depend on r, nu and lambda do. Kept as SafePO has it.

Schedule: MOSDB default 10 minibatches x 1 epoch (10 critic and 10 CPO steps per agent per iteration,
like the original MACPO's 40 minibatches) and ``fraction_coef`` 0.5; ``MacpoConfig.safepo()`` gives
SafePO's single full-batch step at ``fraction_coef`` 0.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from collectors.base import AgentBatch, PolicyConfig, SequentialAgents
from collectors.networks import Actor


@dataclass
class MacpoConfig(PolicyConfig):
    """MACPO hyperparameters; defaults are MOSDB's (see :meth:`safepo` for SafePO's exact ones)."""

    layer_n: int = 1
    """SafePO mamujoco: 2 hidden layers of 128."""
    critic_lr: float = 5e-3
    """SafePO macpo critic_lr."""
    num_epochs: int = 1
    """Passes per iteration (SafePO: 1)."""
    num_minibatches: int = 10
    """MOSDB: 10 CPO steps per iteration on 1/10 of the rollout each (SafePO: 1 full-batch step)."""
    target_kl: float = 0.01
    """Trust-region size delta (SafePO mamujoco)."""
    cg_iters: int = 10
    """Conjugate-gradient iterations per solve."""
    cg_damping: float = 0.1
    """Damping added to the Fisher-vector product."""
    line_search_steps: int = 10
    """Backtracking steps (SafePO ``searching_steps``)."""
    step_fraction: float = 0.5
    """Backtracking ratio."""
    fraction_coef: float = 0.5
    """Scale of the first line-search step (SafePO: 0.1; the original MACPO: 0.27)."""
    max_step_norm: float = 0.5
    """Parameter-space norm the CPO step is capped at before the line search."""
    kl: str = "true"
    """Trust-region measure: ``true`` (MOSDB), KL(old || new) of the Gaussians; ``safepo``, SafePO's
    ``kl`` with the log-std term's sign flipped (see :func:`gaussian_kl`)."""

    def __post_init__(self):
        if self.kl not in KL_FORMULAS:
            raise ValueError(f"kl must be one of {KL_FORMULAS}, got {self.kl!r}")

    @classmethod
    def safepo(cls, **overrides) -> MacpoConfig:
        """SafePO's MACPO exactly: one full-batch critic and CPO step per agent per iteration."""
        base = dict(num_epochs=1, num_minibatches=1, fraction_coef=0.1, kl="safepo", raw_env_actions=True)
        return cls(**{**base, **overrides})


def cpo_step(g_dir: torch.Tensor, b_dir: torch.Tensor, q: float, r: float, s: float, c: float,
             target_kl: float, b_norm_sq: float) -> tuple[torch.Tensor, int, float, float]:
    """SafePO's CPO dual (``macpo.py`` ``trpo_update``): the step x (to subtract), case, lambda, nu.

    Args:
        g_dir, b_dir: H^-1 g and H^-1 b (flat parameter vectors).
        q, r, s: g'H^-1 g, g'H^-1 b, b'H^-1 b.  c: the rescaled constraint value (J_c - d)(1 - gamma).
        target_kl: delta.  b_norm_sq: |b|^2 (case 4 when ~0 and feasible).

    Cases: 4 no cost gradient and feasible (TRPO); 3 feasible and the whole trust region satisfies the
    constraint (TRPO); 2 feasible, constraint may bind; 1 infeasible but recoverable within the trust
    region; 0 infeasible everywhere in it: recovery step ``x = sqrt(2 delta / s) H^-1 b``.
    """
    delta = target_kl
    if c == 0:
        c = 1e-8
    if b_norm_sq <= 1e-8 and c < 0:
        case, r, s, big_b = 4, 0.0, 0.0, 0.0
    else:
        r = r if r != 0 else 1e-8
        s = s if s != 0 else 1e-8
        big_b = 2 * delta - c ** 2 / (1e-8 + s)
        if c < 0:
            case = 3 if big_b < 0 else 2
        else:
            case = 1 if big_b >= 0 else 0
    if big_b == 0:
        big_b = 1e-8
    if case in (3, 4):
        lam, nu = math.sqrt(max(q, 0.0) / (2 * delta)), 0.0
    elif case in (1, 2):
        # A >= 0 by Cauchy-Schwarz; clamp float error so sqrt stays real.
        big_a = max(q - r ** 2 / (1e-8 + s), 0.0)
        bound_a, bound_b = (0.0, r / c), (r / c, math.inf)
        if c >= 0:
            bound_a, bound_b = bound_b, bound_a

        def proj(x: float, bounds: tuple[float, float]) -> float:
            return max(bounds[0], min(bounds[1], x))

        lam_a = proj(math.sqrt(big_a / big_b), bound_a)
        lam_b = proj(math.sqrt(max(q, 0.0) / (2 * delta)), bound_b)

        def f_a(lam: float) -> float:
            return -0.5 * (big_a / (1e-8 + lam) + big_b * lam) - r * c / (1e-8 + s)

        def f_b(lam: float) -> float:
            return -0.5 * (q / (1e-8 + lam) + 2 * delta * lam)

        lam = lam_a if f_a(lam_a) >= f_b(lam_b) else lam_b
        nu = max(0.0, lam * c - r) / (1e-8 + s)
    else:
        lam, nu = 0.0, math.sqrt(2 * delta / (1e-8 + s))
    x = (g_dir + nu * b_dir) / (lam + 1e-8) if case > 0 else nu * b_dir
    return x, case, lam, nu


def conjugate_gradient(fvp, b: torch.Tensor, iters: int, residual_tol: float = 1e-10) -> torch.Tensor:
    """Solve H x = b with H given by ``fvp(v) = H v`` (SafePO ``conjugate_gradient``)."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rdotr = torch.dot(r, r)
    for _ in range(iters):
        hp = fvp(p)
        alpha = rdotr / (torch.dot(p, hp) + 1e-8)
        x += alpha * p
        r -= alpha * hp
        new_rdotr = torch.dot(r, r)
        p = r + new_rdotr / rdotr * p
        rdotr = new_rdotr
        if rdotr < residual_tol:
            break
    return x


KL_FORMULAS = ("true", "safepo")


def gaussian_kl(mu_old, std_old, mu, std, formula: str = "true") -> torch.Tensor:
    """KL(old || new) of diagonal Gaussians, summed over action dims: (B, A) -> (B,).

    ``formula="safepo"`` is SafePO's ``kl``: log sigma_old - log sigma + (sigma_old^2 + (mu_old - mu)^2)
    / (2 sigma^2) - 1/2, the true KL with the log-ratio's sign flipped. It is not a divergence: at
    mu = mu_old and r = sigma / sigma_old it is -log r + 1 / (2 r^2) - 1/2, zero at r = 1 but with slope
    -2 there. A shrinking std is charged to first order (about 2 (1 - r)) where the true KL charges to
    second order ((1 - r)^2), and a growing std lowers it: under SafePO's trust region the action std
    hardly shrinks, and the recorded behaviour stays noisy.
    """
    log_ratio = torch.log(std) - torch.log(std_old)
    if formula == "safepo":
        log_ratio = -log_ratio
    return (log_ratio + (std_old ** 2 + (mu_old - mu) ** 2) / (1e-8 + 2 * std ** 2) - 0.5).sum(-1)


def _flat(tensors) -> torch.Tensor:
    return torch.cat([t.reshape(-1) for t in tensors])


def _set_flat(actor: Actor, flat: torch.Tensor) -> None:
    offset = 0
    for p in actor.parameters():
        p.data.copy_(flat[offset:offset + p.numel()].view_as(p))
        offset += p.numel()


class Macpo(SequentialAgents):
    """Per-agent CPO with SafePO's case logic and line search."""

    name = "macpo"
    adv_eps = 1e-5

    def update_agent(self, i: int, batch: AgentBatch, factor: torch.Tensor) -> dict[str, float]:
        c = self.config
        totals = {"value_loss": 0.0, "cost_value_loss": 0.0, "kl": 0.0, "accepted": 0.0}
        cases = []
        steps = 0
        for _ in range(c.num_epochs):
            for idx in self.minibatches(batch.obs.shape[0]):
                value_loss, cost_value_loss = self.critic_step(i, batch, idx)
                kl, case, accepted = self.cpo_update(i, batch, idx, factor)
                for key, value in (("value_loss", value_loss), ("cost_value_loss", cost_value_loss),
                                   ("kl", kl), ("accepted", float(accepted))):
                    totals[key] += value
                cases.append(case)
                steps += 1
        out = {key: value / max(steps, 1) for key, value in totals.items()}
        # The most frequent case of this agent's steps, for the progress line.
        out["case"] = float(max(set(cases), key=cases.count)) if cases else -1.0
        return out

    def cpo_update(self, i: int, batch: AgentBatch, idx: torch.Tensor, factor: torch.Tensor):
        c, actor = self.config, self.actors[i]
        obs, actions, old_logp = batch.obs[idx], batch.actions[idx], batch.old_log_probs[idx]
        adv, cost_adv, m = batch.advantages[idx], batch.cost_advantages[idx], factor[idx]
        params = list(actor.parameters())
        constraint = (self.episode_cost - self.cost_limit) * (1 - c.gamma)

        log_probs, _ = actor.log_prob_entropy(obs, actions)
        ratio = torch.exp(log_probs - old_logp)
        reward_loss = -(ratio * m * adv).mean()
        cost_loss = (ratio * m * cost_adv).mean()
        g = _flat(torch.autograd.grad(reward_loss, params, retain_graph=True))
        b = _flat(torch.autograd.grad(cost_loss, params))

        # Fisher-vector products of the mean KL at the current parameters; the first-order graph
        # is built once per CPO step and reused by every CG iteration (same product as SafePO).
        mu, std = actor(obs)
        kl = gaussian_kl(mu.detach(), std.detach(), mu, std, c.kl).mean()
        kl_grad = _flat(torch.autograd.grad(kl, params, create_graph=True))

        def fvp(v: torch.Tensor) -> torch.Tensor:
            hv = torch.autograd.grad(kl_grad @ v, params, retain_graph=True)
            return _flat(hv) + c.cg_damping * v

        g_dir = conjugate_gradient(fvp, g, c.cg_iters)
        b_dir = conjugate_gradient(fvp, b, c.cg_iters)
        q, r, s = float(g @ g_dir), float(g @ b_dir), float(b @ b_dir)
        x, case, _, _ = cpo_step(g_dir, b_dir, q, r, s, constraint, c.target_kl, float(b @ b))

        old_params = _flat([p.detach() for p in params]).clone()
        mu_old, std_old = mu.detach(), std.detach()
        reward_loss, cost_loss = reward_loss.item(), cost_loss.item()
        norm = float(torch.linalg.vector_norm(x))
        if norm > c.max_step_norm:
            x = x * (c.max_step_norm / norm)
        with torch.no_grad():
            for k in range(c.line_search_steps):
                _set_flat(actor, old_params - c.fraction_coef * c.step_fraction ** k * x)
                new_mu, new_std = actor(obs)
                new_logp = torch.distributions.Normal(new_mu, new_std).log_prob(actions).sum(-1)
                new_ratio = torch.exp(new_logp - old_logp)
                new_reward_loss = float(-(new_ratio * m * adv).mean())
                new_cost_loss = float((new_ratio * m * cost_adv).mean())
                new_kl = float(gaussian_kl(mu_old, std_old, new_mu, new_std, c.kl).mean())
                improved = new_reward_loss - reward_loss < 0 if case > 1 else True
                if new_kl < c.target_kl and improved and new_cost_loss - cost_loss <= max(-constraint, 0.0):
                    return new_kl, case, True
            _set_flat(actor, old_params)
        return 0.0, case, False
