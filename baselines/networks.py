"""Networks shared by the baselines, written once: MLP actors, Q ensembles, VAE, PID Lagrangian, transformer.

Each class mirrors the OSRL network of the same role (``osrl/common/net.py``) in structure, parameter
count and initialisation, so that the algorithm modules read like OSRL's. Two things are faster here:
Q ensembles run all members in one batched matmul (same parameters and init as separate MLPs), and
the transformer block (shared with MOSDT, in ``mosdb.offline.transformer``) computes attention with
its own packed projection, fused causal attention at inference and a cheap dropout mask in training.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from mosdb.offline.transformer import TransformerBlock, dropout  # noqa: F401  (shared with MOSDT)

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(sizes: list[int], activation: type[nn.Module] = nn.ReLU,
        output_activation: type[nn.Module] = nn.Identity) -> nn.Sequential:
    """Linear layers of the given sizes; ``activation`` between them, ``output_activation`` after the last."""
    layers: list[nn.Module] = []
    for j in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[j], sizes[j + 1]),
                   (activation if j < len(sizes) - 2 else output_activation)()]
    return nn.Sequential(*layers)


class MLPActor(nn.Module):
    """Deterministic actor ``max_action * tanh(mlp(obs))`` (BC)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], max_action: float = 1.0):
        super().__init__()
        self.pi = mlp([obs_dim, *hidden, act_dim], nn.ReLU, nn.Tanh)
        self.max_action = max_action

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.max_action * self.pi(obs)


class PerturbationActor(nn.Module):
    """BCQ's perturbation ``clamp(a + phi * max_action * tanh(mlp([s, a])))``; tanh hidden units as in OSRL."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], phi: float = 0.05, max_action: float = 1.0):
        super().__init__()
        self.pi = mlp([obs_dim + act_dim, *hidden, act_dim], nn.Tanh, nn.Tanh)
        self.phi, self.max_action = phi, max_action

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        a = self.phi * self.max_action * self.pi(torch.cat([obs, act], dim=-1))
        return (a + act).clamp(-self.max_action, self.max_action)


class SquashedGaussianActor(nn.Module):
    """``tanh`` of a diagonal Gaussian whose mean and log std (clamped to [-20, 2]) come from an MLP."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp([obs_dim, *hidden], nn.ReLU, nn.ReLU)
        self.mu_layer = nn.Linear(hidden[-1], act_dim)
        self.log_std_layer = nn.Linear(hidden[-1], act_dim)

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-squash mean and std, each (..., act_dim)."""
        h = self.net(obs)
        log_std = self.log_std_layer(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        return self.mu_layer(h), log_std.exp()

    def forward(self, obs: torch.Tensor, deterministic: bool = False, with_logprob: bool = True,
                return_pretanh: bool = False):
        """Returns (action in [-1, 1], log prob or None), or (action, pre-tanh sample) with ``return_pretanh``."""
        mu, std = self.distribution(obs)
        u = mu if deterministic else mu + std * torch.randn_like(mu)
        if return_pretanh:
            return torch.tanh(u), u
        logp = None
        if with_logprob:
            logp = normal_log_prob(u, mu, std.log()).sum(-1)
            logp = logp - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)  # tanh correction
        return torch.tanh(u), logp


def normal_log_prob(x: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Elementwise log density of N(mu, exp(log_std)^2) at x (what ``Normal.log_prob`` computes)."""
    return -((x - mu) ** 2) / (2 * torch.exp(2 * log_std)) - log_std - 0.5 * math.log(2 * math.pi)


class EnsembleMLP(nn.Module):
    """``members`` independent ReLU MLPs evaluated together with batched matmuls.

    Parameters and their initialisation equal ``members`` separate ``mlp(...)`` stacks of
    ``nn.Linear`` (uniform in +-1/sqrt(fan_in) for weights and biases).
    """

    def __init__(self, in_dim: int, hidden: list[int], out_dim: int, members: int):
        super().__init__()
        sizes = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(members, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(members, 1, fan_out).uniform_(-bound, bound)))
        self.members = members

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, in) shared by all members -> (members, B, out)."""
        h = x.unsqueeze(0).expand(self.members, *x.shape)
        last = len(self.weights) - 1
        for j, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if j < last:
                h = F.relu(h)
        return h


class EnsembleQCritic(nn.Module):
    """``num_q`` Q networks Q(s, a) (or V(s) with ``act_dim=0``); ``predict`` takes their minimum."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], num_q: int = 2):
        super().__init__()
        self.net = EnsembleMLP(obs_dim + act_dim, hidden, 1, num_q)

    def forward(self, obs: torch.Tensor, act: torch.Tensor | None = None) -> torch.Tensor:
        """-> (num_q, B)."""
        x = obs if act is None else torch.cat([obs, act], dim=-1)
        return self.net(x).squeeze(-1)

    def predict(self, obs: torch.Tensor, act: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(min over members (B,), all members (num_q, B))."""
        qs = self(obs, act)
        return qs.min(0).values, qs


class EnsembleDoubleQCritic(nn.Module):
    """Two ensembles of ``num_q`` Q networks each (OSRL's q1_nets and q2_nets)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], num_q: int = 2):
        super().__init__()
        self.net = EnsembleMLP(obs_dim + act_dim, hidden, 1, 2 * num_q)
        self.num_q = num_q

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> q1 (num_q, B), q2 (num_q, B)."""
        qs = self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)
        return qs[: self.num_q], qs[self.num_q:]

    def predict(self, obs: torch.Tensor, act: torch.Tensor):
        """(min of q1 (B,), min of q2 (B,), q1 (num_q, B), q2 (num_q, B))."""
        q1, q2 = self(obs, act)
        return q1.min(0).values, q2.min(0).values, q1, q2


def ensemble_mse(target: torch.Tensor, qs: torch.Tensor) -> torch.Tensor:
    """Sum over members of the mean squared error to ``target`` (B,); qs (members, B)."""
    return ((qs - target) ** 2).mean(-1).sum()


def bcq_critic_loss(critic, critic_old, obs, act, next_obs, signal, not_done, sample_next_actions, *,
                    gamma: float, lmbda: float, num_samples: int) -> torch.Tensor:
    """BCQ's critic loss, shared by BCQ-Lag and BEAR-Lag (reward and cost critics alike).

    The target mixes the min and max of the two target ensembles (weight ``lmbda`` on the min) and
    takes the max over ``num_samples`` next actions drawn by ``sample_next_actions(next_obs_repeated)``.
    Shapes: obs (B, S), act (B, A), signal and not_done (B,).
    """
    q1, q2 = critic(obs, act)
    with torch.no_grad():
        next_rep = torch.repeat_interleave(next_obs, num_samples, 0)
        t1, t2, _, _ = critic_old.predict(next_rep, sample_next_actions(next_rep))
        target = lmbda * torch.min(t1, t2) + (1.0 - lmbda) * torch.max(t1, t2)
        target = target.reshape(len(obs), -1).max(1).values
        backup = signal + gamma * not_done * target
    return ensemble_mse(backup, q1) + ensemble_mse(backup, q2)


class VAE(nn.Module):
    """Conditional VAE of actions given observations (BCQ/BEAR/CPQ); latent clipped to +-0.5 when sampled."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, latent_dim: int, max_action: float = 1.0):
        super().__init__()
        self.e1, self.e2 = nn.Linear(obs_dim + act_dim, hidden), nn.Linear(hidden, hidden)
        self.mean, self.log_std = nn.Linear(hidden, latent_dim), nn.Linear(hidden, latent_dim)
        self.d1, self.d2 = nn.Linear(obs_dim + latent_dim, hidden), nn.Linear(hidden, hidden)
        self.d3 = nn.Linear(hidden, act_dim)
        self.latent_dim, self.max_action = latent_dim, max_action

    def encode(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Latent mean and std (log std clamped to [-4, 15])."""
        h = F.relu(self.e2(F.relu(self.e1(torch.cat([obs, act], dim=-1)))))
        return self.mean(h), self.log_std(h).clamp(-4, 15).exp()

    def forward(self, obs: torch.Tensor, act: torch.Tensor):
        """(reconstruction, latent mean, latent std)."""
        mean, std = self.encode(obs, act)
        return self.decode(obs, mean + std * torch.randn_like(std)), mean, std

    def decode_raw(self, obs: torch.Tensor, z: torch.Tensor | None = None,
                   generator: torch.Generator | None = None) -> torch.Tensor:
        """Decoder output before tanh, (..., act_dim); z ~ N(0, 1) clipped to +-0.5 when not given."""
        if z is None:
            # With a generator (acting), drawn on its device (the CPU) and moved: the same noise on every device.
            device = generator.device if generator is not None else obs.device
            z = torch.randn((*obs.shape[:-1], self.latent_dim), generator=generator, device=device)
            z = z.clamp(-0.5, 0.5).to(obs.device)
        h = F.relu(self.d2(F.relu(self.d1(torch.cat([obs, z], dim=-1)))))
        return self.d3(h)

    def decode(self, obs, z=None, generator=None) -> torch.Tensor:
        return self.max_action * torch.tanh(self.decode_raw(obs, z, generator))

    @staticmethod
    def kl(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        """Elementwise KL(N(mean, std) || N(0, 1)) as OSRL writes it (mean over elements is taken by callers)."""
        return -0.5 * (1 + torch.log(std.pow(2)) - mean.pow(2) - std.pow(2))


class PIDLagrangian:
    """OSRL's PID Lagrangian controller for the cost-critic penalty, on the batch-mean error.

    With e = mean(qc - threshold):  I <- max(0, I + e);  D = max(0, e - e_prev);
    multiplier = max(0, kp * max(0, e) + ki * I + kd * D).
    """

    def __init__(self, kp: float, ki: float, kd: float, threshold: float):
        self.kp, self.ki, self.kd, self.threshold = kp, ki, kd, threshold
        self.error_old = 0.0
        self.integral = 0.0

    def control(self, qc: torch.Tensor | float) -> float:
        """Update the controller with a batch of cost values and return the multiplier."""
        error = float(torch.as_tensor(qc, dtype=torch.float64).mean()) - self.threshold
        derivative = max(0.0, error - self.error_old)
        self.integral = max(0.0, self.integral + error)
        self.error_old = error
        return max(0.0, self.kp * max(0.0, error) + self.ki * self.integral + self.kd * derivative)

    def state_dict(self) -> dict:
        return {"error_old": self.error_old, "integral": self.integral}

    def load_state_dict(self, state: dict) -> None:
        self.error_old, self.integral = float(state["error_old"]), float(state["integral"])


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- tau * source + (1 - tau) * target, parameter by parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.lerp_(s, tau)


def count_parameters(*modules: nn.Module) -> int:
    """Number of scalar parameters in the given modules."""
    return sum(p.numel() for m in modules for p in m.parameters())


def vae_loss(vae: VAE, obs: torch.Tensor, act: torch.Tensor, beta: float) -> torch.Tensor:
    """Reconstruction MSE + beta * mean KL, the VAE loss of BCQ-Lag, BEAR-Lag and CPQ."""
    recon, mean, std = vae(obs, act)
    return F.mse_loss(recon, act) + beta * VAE.kl(mean, std).mean()


class frozen:
    """Context manager: parameters of the given modules get no gradient inside (OSRL's actor updates)."""

    def __init__(self, *modules: nn.Module):
        self.params = [p for m in modules for p in m.parameters()]

    def __enter__(self):
        for p in self.params:
            p.requires_grad_(False)

    def __exit__(self, *exc):
        for p in self.params:
            p.requires_grad_(True)
