"""SafePO's multi-agent networks, a value normaliser, and all actors batched together for rollouts.

Shapes: B batch, n agents, O actor-observation dim, S global-state dim, A_i agent i's action dim,
A_max the largest. Layers follow ``safepo/utils/mlp.py`` and ``safepo/common/model.py``: input
LayerNorm, then ``Linear -> ELU -> LayerNorm`` blocks (ELU whatever ``use_ReLU`` says, orthogonal
weights with the ReLU gain), a mean head with gain 0.01 and a state-independent
``std = sigmoid(log_std) * 0.5``; critics end in a zero-initialised ``Linear(H, 1)``.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

_RELU_GAIN = float(np.sqrt(2.0))
_LN_EPS = 1e-5


def critic_inputs(states: np.ndarray) -> np.ndarray:
    """SafePO's ``share_obs``: each global state z-scored within its own vector. (..., S) -> (..., S)."""
    states = np.asarray(states, dtype=np.float32)
    mean = states.mean(axis=-1, keepdims=True)
    std = states.std(axis=-1, keepdims=True)
    return (states - mean) / np.maximum(std, np.float32(1e-8))


def _linear(fan_in: int, fan_out: int, gain: float) -> nn.Linear:
    layer = nn.Linear(fan_in, fan_out)
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


class MLPBase(nn.Module):
    """``LayerNorm(in)`` then ``1 + layer_n`` blocks of ``Linear -> ELU -> LayerNorm`` (SafePO ``MLPBase``)."""

    def __init__(self, input_dim: int, hidden: int, layer_n: int):
        super().__init__()
        self.feature_norm = nn.LayerNorm(input_dim)
        blocks, width = [], input_dim
        for _ in range(1 + layer_n):
            blocks += [_linear(width, hidden, _RELU_GAIN), nn.ELU(), nn.LayerNorm(hidden)]
            width = hidden
        self.blocks = nn.Sequential(*blocks)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(self.feature_norm(x))


class Actor(nn.Module):
    """Diagonal Gaussian policy of one agent; actions are sampled unbounded (MuJoCo clamps ``ctrl``)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, layer_n: int,
                 std_x_coef: float = 1.0, std_y_coef: float = 0.5):
        super().__init__()
        self.base = MLPBase(obs_dim, hidden, layer_n)
        self.mean = _linear(hidden, action_dim, 0.01)
        # SafePO initialises log_std to ones * std_x_coef: std starts at sigmoid(1) * 0.5 = 0.366.
        self.log_std = nn.Parameter(torch.ones(action_dim) * std_x_coef)
        self.std_x_coef, self.std_y_coef = std_x_coef, std_y_coef

    def std(self) -> torch.Tensor:
        # Bounded in (0, std_y_coef): the entropy bonus cannot blow the noise up.
        return torch.sigmoid(self.log_std / self.std_x_coef) * self.std_y_coef

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (B, O) -> (mean (B, A), std (A,))."""
        return self.mean(self.base(obs)), self.std()

    def log_prob_entropy(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Summed-over-dims log-probability (B,) of ``actions`` (B, A) and the mean entropy (scalar).

        SafePO multiplies per-dimension ratios; summing log-probs first is the same product.
        """
        mean, std = self(obs)
        dist = torch.distributions.Normal(mean, std)
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1).mean()


class Critic(nn.Module):
    """State-value network on the global state: (B, S) -> (B,) in normalised units."""

    def __init__(self, state_dim: int, hidden: int, layer_n: int):
        super().__init__()
        self.base = MLPBase(state_dim, hidden, layer_n)
        self.v_out = _linear(hidden, 1, 0.0)  # SafePO: gain 0, so every critic starts at 0

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.v_out(self.base(states)).squeeze(-1)


class ValueNorm(nn.Module):
    """SafePO's ``PopArt`` normaliser (debiased running mean/var, beta 0.99999, var floor 1e-2).

    The critic predicts normalised values; :meth:`denormalize` maps them back for GAE.
    """

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5):
        super().__init__()
        self.beta, self.epsilon = beta, epsilon
        self.register_buffer("running_mean", torch.zeros(()))
        self.register_buffer("running_mean_sq", torch.zeros(()))
        self.register_buffer("debiasing_term", torch.zeros(()))

    def mean_var(self) -> tuple[torch.Tensor, torch.Tensor]:
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        var = (self.running_mean_sq / debias - mean ** 2).clamp(min=1e-2)
        return mean, var

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        w = self.beta
        self.running_mean.mul_(w).add_(x.mean() * (1 - w))
        self.running_mean_sq.mul_(w).add_((x ** 2).mean() * (1 - w))
        self.debiasing_term.mul_(w).add_(1 - w)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return (x - mean) / var.sqrt()

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return x * var.sqrt() + mean


class BatchedActors:
    """All agents' actors stacked for one batched forward per vector step (numpy in, numpy out).

    At batch 10 the cost of a forward is call overhead, not arithmetic: stacking the agents'
    weights along a leading axis does every agent in one ``baddbmm`` per layer, and each LayerNorm's
    affine part is folded into the next linear layer (``(z*g + b) @ W + c = z @ (g W) + (b W + c)``),
    so a layer is three fused calls. Measured on 2x3HalfCheetah shapes: ~130 us per vector step,
    against ~200 us for the same stacked forward in numpy and ~200 us for one torch call per agent.
    Rebuilt from the torch actors after every update; outputs agree with them to float32 rounding.
    """

    def __init__(self, actors: list[Actor], action_dims: tuple[int, ...]):
        self.action_dims = tuple(action_dims)
        n, a_max = len(actors), max(self.action_dims)
        f64 = lambda t: t.detach().cpu().double().numpy()  # noqa: E731  fold in float64, run in float32
        per_agent: list[list[tuple[np.ndarray, np.ndarray]]] = []
        for actor, d in zip(actors, self.action_dims, strict=True):
            layers, norm = [], actor.base.feature_norm
            gamma, beta = f64(norm.weight), f64(norm.bias)
            linears = [actor.base.blocks[k] for k in range(0, len(actor.base.blocks), 3)]
            norms = [actor.base.blocks[k + 2] for k in range(0, len(actor.base.blocks), 3)]
            for lin, ln in zip(linears, norms, strict=True):
                w, c = f64(lin.weight).T, f64(lin.bias)
                layers.append((gamma[:, None] * w, beta @ w + c))
                gamma, beta = f64(ln.weight), f64(ln.bias)
            head_w = np.zeros((gamma.shape[0], a_max))
            head_c = np.zeros(a_max)
            w, c = f64(actor.mean.weight).T, f64(actor.mean.bias)
            head_w[:, :d] = gamma[:, None] * w  # padded action dims keep mean 0
            head_c[:d] = beta @ w + c
            layers.append((head_w, head_c))
            per_agent.append(layers)
        # (n, in, out) weights and (n, 1, out) biases per layer, the head last.
        self.weights = [torch.from_numpy(np.stack([layers[k][0] for layers in per_agent]).astype(np.float32))
                        for k in range(len(per_agent[0]))]
        self.biases = [torch.from_numpy(np.stack([layers[k][1] for layers in per_agent])[:, None, :]
                                        .astype(np.float32)) for k in range(len(per_agent[0]))]
        self.std = np.zeros((1, n, a_max), dtype=np.float32)
        for i, (actor, d) in enumerate(zip(actors, self.action_dims, strict=True)):
            self.std[0, i, :d] = actor.std().detach().numpy()

    @torch.inference_mode()
    def mean(self, obs: np.ndarray) -> np.ndarray:
        """obs (N, n, O) -> action means (N, n, A_max), zero on padded dims."""
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32)).transpose(0, 1)  # (n, N, O)
        x = F.layer_norm(x, (x.shape[-1],), eps=_LN_EPS)
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            x = F.layer_norm(F.elu(torch.baddbmm(b, x, w)), (w.shape[-1],), eps=_LN_EPS)
        return torch.baddbmm(self.biases[-1], x, self.weights[-1]).transpose(0, 1).numpy()

    def act(self, obs: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Sampled actions (N, n, A_max); the mean action when ``rng`` is None (evaluation)."""
        mean = self.mean(obs)
        if rng is None:
            return mean
        return mean + rng.standard_normal(mean.shape, dtype=np.float32) * self.std
