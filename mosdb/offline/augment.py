"""CDT's data side, shared by the CDT baseline and MOSDT: return relabelling, cost-weighted sampling.

Augmentation (OSRL ``osrl/common/dataset.py::augmentation``), on trajectories' (cost return C,
reward return R):
1. drop outliers with the grid filter (10 cost bins x 50 reward bins, at most 10 per cell, cells
   with <= 2 members dropped) -- ``mosdb.filter.grid_filter``, the one grid filter of the tree;
2. take the Pareto front of the kept set (low C, high R) and fit a degree-``deg`` polynomial f;
3. draw M = int(percent * kept) targets: c_j evenly spaced over the kept C range,
   r_j ~ U(f(c_j) + min_reward, max_reward);
4. pair each target with the nearest kept trajectory (Euclidean in (C, R)) among those with C <= c_j;
   when a trajectory is picked k > 1 times, k - 1 of the picks are re-drawn among trajectories with
   C <= C_i and R >= R_i - max_rew_decrease, with probability proportional to 1 / (distance + beta);
5. the augmented trajectory is a copy of the picked one whose return-to-go and cost-to-go are shifted
   so that they start at (r_j, c_j); per-step rewards and costs are unchanged.

Fixed with respect to OSRL: all randomness comes from the passed generator (OSRL: global ``random``
and ``np.random``); a re-drawn pick stays with the target that produced it (OSRL re-orders picks so a
target can be paired with another target's re-draw); the polynomial degree is capped at the number
of distinct Pareto costs minus one, an empty filter result falls back to all trajectories (OSRL
crashes with LAPACK errors or on empty arrays, OSRL issue #6), and where the frontier plus min_reward
exceeds max_reward the target return is the former (numpy >= 2 refuses high < low).

:class:`RelabelledCopies` turns the above into training windows: the real trajectories plus the
relabelled copies, drawn with the cost-sampling weights, each window's returns-to-go and
costs-to-go shifted by its copy's offsets (for the centralized (B, K) and per-agent (B, K, n) views).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def pareto_front(costs: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """Indices of the points no other point dominates (cost <= and reward >=, one strictly), ascending.

    The same set as OSRL's ``oapackage.ParetoDoubleLong`` on (-cost, reward); equal points are all kept.
    """
    c = np.asarray(costs, dtype=np.float64)[:, None]
    r = np.asarray(rewards, dtype=np.float64)[:, None]
    dominates = (c.T <= c) & (r.T >= r) & ((c.T < c) | (r.T > r))  # [i, j]: j dominates i
    return np.flatnonzero(~dominates.any(axis=1))


def fit_frontier(costs: np.ndarray, rewards: np.ndarray, deg: int) -> np.poly1d:
    """Least-squares polynomial R = f(C) through the given (Pareto) points."""
    deg = max(0, min(deg, len(np.unique(costs)) - 1))
    return np.poly1d(np.polyfit(np.asarray(costs, np.float64), np.asarray(rewards, np.float64), deg=deg))


@dataclass
class Augmentation:
    """The relabelled trajectories, M of them, and what produced them."""

    sources: np.ndarray
    """(M,) int64: index (into the input trajectories) of the trajectory each one copies."""
    target_costs: np.ndarray
    """(M,) float64 cost-to-go at its first step (c_j)."""
    target_returns: np.ndarray
    """(M,) float64 return-to-go at its first step (r_j)."""
    kept: np.ndarray
    """(K,) int64: the trajectories the grid filter kept (candidates for pairing)."""
    frontier: np.poly1d
    """f, fitted on the Pareto front of the kept set."""


def augment(cost_returns: np.ndarray, reward_returns: np.ndarray, rng: np.random.Generator, *,
            percent: float = 0.2, deg: int = 1, max_reward: float = 1000.0, min_reward: float = 1.0,
            max_rew_decrease: float = 100.0, beta: float = 1.0) -> Augmentation:
    """Draw the relabelling targets and pair each with a real trajectory (see the module docstring).

    Args:
        cost_returns, reward_returns: (E,) per-trajectory returns (unscaled).
        rng: the only source of randomness.

    Returns:
        An :class:`Augmentation` with M = int(percent * K) entries (K = trajectories kept by the filter).
    """
    from mosdb.filter import FilterConfig, grid_filter

    C = np.asarray(cost_returns, dtype=np.float64)
    R = np.asarray(reward_returns, dtype=np.float64)
    kept = grid_filter(C, R, FilterConfig(cost_bins=10, reward_bins=50, max_per_bin=10, min_per_bin=2), rng).kept
    if kept.size == 0:
        kept = np.arange(C.size)
    Ck, Rk = C[kept], R[kept]
    front = pareto_front(Ck, Rk)
    frontier = fit_frontier(Ck[front], Rk[front], deg)
    M = int(percent * kept.size)
    target_costs = np.linspace(Ck.min(), Ck.max(), M)
    low = frontier(target_costs) + min_reward
    target_returns = rng.uniform(low=low, high=np.maximum(max_reward, low), size=M)  # high < low: r_j = low

    # Nearest kept trajectory with C <= c_j, for all targets at once (first minimum wins, as argmin).
    dist = np.hypot(Ck[None, :] - target_costs[:, None], Rk[None, :] - target_returns[:, None])
    dist[Ck[None, :] > target_costs[:, None]] = np.inf
    picks = dist.argmin(axis=1) if M else np.zeros(0, dtype=np.int64)

    # A trajectory picked k > 1 times keeps its first pick; the other k - 1 are re-drawn near it.
    for i in np.unique(picks):
        repeats = np.flatnonzero(picks == i)
        if repeats.size < 2:
            continue
        near = np.flatnonzero((Ck <= Ck[i]) & (Rk >= Rk[i] - max_rew_decrease))
        weight = 1.0 / (np.hypot(Ck[near] - Ck[i], Rk[near] - Rk[i]) + beta)
        picks[repeats[1:]] = rng.choice(near, size=repeats.size - 1, p=weight / weight.sum())
    return Augmentation(sources=kept[picks].astype(np.int64), target_costs=target_costs,
                        target_returns=target_returns, kept=kept.astype(np.int64), frontier=frontier)


def cost_sample_weights(cost_returns: np.ndarray, limit: float = 70.0) -> np.ndarray:
    """OSRL's cost-weighted trajectory sampling (``cost_sample=True, linear=True``): weight
    max(0, limit - C), so trajectories with cost return >= ``limit`` are never sampled."""
    return np.maximum(limit - np.asarray(cost_returns, dtype=np.float64), 0.0)


@dataclass
class RelabelledCopies:
    """The E real trajectories followed by the M relabelled copies, and how often to draw each."""

    source: np.ndarray
    """(E + M,) int64 trajectory each copy reads its steps from."""
    d_return: np.ndarray
    """(E + M,) float32 shift of its return-to-go (0 for the real trajectories)."""
    d_cost: np.ndarray
    """(E + M,) float32 shift of its cost-to-go."""
    probabilities: np.ndarray
    """(E + M,) float64 sampling probability of each copy."""

    def sample_windows(self, sampler, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``sampler.batch_size`` windows of a :class:`mosdb.data.SequenceSampler`: draw copies, start
        uniformly inside each, shift returns-to-go and costs-to-go on the valid steps (unscaled)."""
        view = sampler.view
        copies = rng.choice(len(self.probabilities), size=sampler.batch_size, p=self.probabilities)
        episodes = self.source[copies]
        starts = view.episode_starts[episodes] + rng.integers(0, view.episode_lengths[episodes])
        batch = sampler.windows(starts)
        mask = batch["mask"].reshape(*batch["mask"].shape, *[1] * (batch["returns_to_go"].ndim - 2))
        shape = (-1, *[1] * (batch["returns_to_go"].ndim - 1))
        batch["returns_to_go"] = batch["returns_to_go"] + self.d_return[copies].reshape(shape) * mask
        batch["costs_to_go"] = batch["costs_to_go"] + self.d_cost[copies].reshape(shape) * mask
        return batch


def return_bounds(max_return: float, max_reward: float = 0.0, max_rew_decrease: float = 0.0) -> tuple[float, float]:
    """CDT's relabelling bounds from the dataset's best return, for CDT and MOSDT alike.

    ``max_reward`` (0: derive) = max_return + 0.2 |max_return| (OSRL's 1.2 x max for positive returns,
    and still above the best return when it is negative); ``max_rew_decrease`` (0: derive) =
    |max_reward| / 6, the re-draw radius, kept positive.
    """
    max_reward = max_reward or max_return + 0.2 * abs(max_return)
    max_rew_decrease = max_rew_decrease or max(abs(max_reward) / 6, 1e-6)
    return float(max_reward), float(max_rew_decrease)


def relabelled_copies(cost_returns: np.ndarray, reward_returns: np.ndarray, config,
                      rng: np.random.Generator) -> RelabelledCopies:
    """The real trajectories plus CDT's relabelled copies, with CDT's sampling weights.

    ``config`` carries CDT's knobs: ``augment_percent``, ``deg``, ``max_reward``, ``min_reward``,
    ``max_rew_decrease``, ``beta``, ``cost_sample``, ``cost_sample_limit``. Without any cost return
    below the limit, sampling falls back to uniform.
    """
    C = np.asarray(cost_returns, dtype=np.float64)
    R = np.asarray(reward_returns, dtype=np.float64)
    aug = augment(C, R, rng, percent=config.augment_percent, deg=config.deg, max_reward=config.max_reward,
                  min_reward=config.min_reward, max_rew_decrease=config.max_rew_decrease, beta=config.beta)
    source = np.concatenate([np.arange(len(R)), aug.sources])
    d_return = np.concatenate([np.zeros(len(R)), aug.target_returns - R[aug.sources]]).astype(np.float32)
    d_cost = np.concatenate([np.zeros(len(R)), aug.target_costs - C[aug.sources]]).astype(np.float32)
    weights = cost_sample_weights(C[source] + d_cost, config.cost_sample_limit) if config.cost_sample \
        else np.ones(len(source))
    if weights.sum() <= 0:
        weights = np.ones(len(source))
    return RelabelledCopies(source.astype(np.int64), d_return, d_cost, weights / weights.sum())
