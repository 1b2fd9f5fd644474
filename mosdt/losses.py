"""MOSDT's losses: Eq. (1)/(3) supervised NLL with learnable entropy weights, Eq. (4) PSD, Eq. (5).

Per-agent quantities are averaged over the valid steps of the batch (``mask`` (B, K)) and summed
over agents (Eq. 5). Padded action dims (agents with fewer action dims, ``action_mask`` (n, A))
are left out of every log-density, entropy and KL sum.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from mosdt.model import PolicyOut

_HALF_LOG_2PI_E = 0.5 * math.log(2 * math.pi * math.e)


def masked_agent_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """values (B, n, K), mask (B, K) bool -> (n,) mean over the valid steps."""
    weights = mask.unsqueeze(1).to(values.dtype)
    return (values * weights).sum((0, 2)) / weights.sum((0, 2)).clamp_min(1.0)


def log_prob(out: PolicyOut, actions: torch.Tensor, action_mask: torch.Tensor) -> torch.Tensor:
    """Diagonal-Gaussian log-density of actions (B, n, K, A) summed over valid dims -> (B, n, K)."""
    z = (actions - out.mean) * torch.exp(-out.log_std)
    per_dim = -0.5 * z * z - out.log_std - 0.5 * math.log(2 * math.pi)
    return (per_dim * action_mask[None, :, None]).sum(-1)


def entropy(out: PolicyOut, action_mask: torch.Tensor) -> torch.Tensor:
    """Diagonal-Gaussian entropy summed over valid dims -> (B, n, K)."""
    return ((out.log_std + _HALF_LOG_2PI_E) * action_mask[None, :, None]).sum(-1)


def gaussian_kl(p: PolicyOut, q: PolicyOut, action_mask: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of diagonal Gaussians summed over valid dims -> (B, n, K)."""
    var_ratio = torch.exp(2 * (p.log_std - q.log_std))
    mean_term = ((p.mean - q.mean) * torch.exp(-q.log_std)) ** 2
    per_dim = 0.5 * (var_ratio + mean_term - 1.0) - (p.log_std - q.log_std)
    return (per_dim * action_mask[None, :, None]).sum(-1)


def supervised_loss(out: PolicyOut, actions: torch.Tensor, action_mask: torch.Tensor, mask: torch.Tensor,
                    log_temperature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. (1) (students) or Eq. (3) (teacher), summed over agents.

    ``log_temperature`` (n,): log of the entropy weights lambda^i; as in CDT they scale the entropy
    detached here and are learned by :func:`temperature_loss`. Returns (loss, entropy (n,)).
    """
    nll = masked_agent_mean(-log_prob(out, actions, action_mask), mask)
    ent = masked_agent_mean(entropy(out, action_mask), mask)
    return (nll - log_temperature.exp().detach() * ent).sum(), ent


def temperature_loss(log_temperature: torch.Tensor, entropy_: torch.Tensor,
                     target_entropy: torch.Tensor) -> torch.Tensor:
    """CDT's entropy-weight loss lambda * (H - H_target), with H detached; target_entropy (n,) = -A_i."""
    return (log_temperature.exp() * (entropy_ - target_entropy).detach()).sum()


def distillation_loss(student: PolicyOut, teacher: PolicyOut, action_mask: torch.Tensor, mask: torch.Tensor,
                      w_action: float, w_feature: float) -> torch.Tensor:
    """Eq. (4) summed over agents: w_A KL(pi_S || pi_T) + w_F ||F_S - F_T||_2.

    The teacher's outputs are detached here, so PSD updates only the students.
    """
    teacher = teacher.detach()
    loss = student.mean.new_zeros(())
    if w_action:
        loss = loss + w_action * masked_agent_mean(gaussian_kl(student, teacher, action_mask), mask).sum()
    if w_feature:
        distance = torch.linalg.vector_norm(student.feature - teacher.feature, dim=-1)
        loss = loss + w_feature * masked_agent_mean(distance, mask).sum()
    return loss


def relation_loss(student: PolicyOut, teacher: PolicyOut, mask: torch.Tensor) -> torch.Tensor:
    """Structural relation distillation (the ``srsd`` variant, after MADTKD): the students' agent-to-agent
    relations match the teacher's.

    At every step the relation of agents i and j is the cosine similarity of their projected features
    (B, K, n, n); the loss is the squared difference from the (detached) teacher's, averaged over
    valid steps and agent pairs. Zero with one agent.
    """
    def relations(feature: torch.Tensor) -> torch.Tensor:
        unit = F.normalize(feature.transpose(1, 2), dim=-1)  # (B, K, n, D)
        return unit @ unit.transpose(-1, -2)

    error = (relations(student.feature) - relations(teacher.feature.detach())).pow(2).mean((-1, -2))  # (B, K)
    weights = mask.float()
    return (error * weights).sum() / weights.sum().clamp(min=1.0)
