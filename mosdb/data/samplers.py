"""Training batches shared by every offline algorithm: transitions and length-K sequence windows.

Numpy in, numpy out; randomness only from the ``np.random.Generator`` passed to ``sample``; every
batch is built with index arithmetic and fancy indexing (no per-sample Python loop). Shapes:
B batch, K window length, n agents; ``...`` is the view's per-step trailing shape: centralized
(S,) observations, (A,) actions, scalar rewards; per agent (n, O), (n, A_max), (n,).
"""

from __future__ import annotations

import numpy as np

from mosdb.data.views import StepView


def returns_to_go(values: np.ndarray, episode_starts: np.ndarray, episode_lengths: np.ndarray) -> np.ndarray:
    """Undiscounted suffix sums within each episode: out[t] = sum of values[t:episode_end].

    Args:
        values: (N, ...) per-step rewards or costs, episodes laid out contiguously.
        episode_starts, episode_lengths: (E,) int.

    Returns:
        float32 array shaped like ``values``.
    """
    values = np.asarray(values)
    if values.shape[0] == 0:
        return values.astype(np.float32)
    # One global float64 cumsum; a suffix sum is a difference of two prefix sums.
    prefix = np.cumsum(values, axis=0, dtype=np.float64)
    last = np.repeat(episode_starts + episode_lengths - 1, episode_lengths)
    return (prefix[last] - prefix + values).astype(np.float32)


def _take(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    # np.take along axis 0 is several times faster than array[index] for small trailing dims.
    return np.take(array, index, axis=0)


def _check_view(view: StepView, batch_size: int) -> None:
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if view.num_steps == 0:
        raise ValueError("cannot sample from a dataset with no steps")


class TransitionSampler:
    """Uniform transition batches (s, a, r, c, s', done) for Q-learning style algorithms.

    ``dones`` is the terminal flag only: a time-limit truncation is not a terminal, and
    ``next_observations`` is the true next state even at an episode's last step.
    """

    def __init__(self, view: StepView, batch_size: int):
        _check_view(view, batch_size)
        self.view = view
        self.batch_size = batch_size

    def transitions(self, steps: np.ndarray) -> dict[str, np.ndarray]:
        """The transitions at flat step indices ``steps`` (B,)."""
        v = self.view
        rows = v.state_rows(steps)
        return {"observations": v.observations_at(rows), "actions": _take(v.actions, steps),
                "rewards": _take(v.rewards, steps), "costs": _take(v.costs, steps),
                "next_observations": v.observations_at(rows + 1), "dones": _take(v.terminals, steps)}

    def sample(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """observations (B, ...), actions (B, ...), rewards (B[, n]), costs (B[, n]),
        next_observations (B, ...), dones (B,) bool."""
        return self.transitions(rng.integers(0, self.view.num_steps, size=self.batch_size))


class SequenceSampler:
    """Length-K windows with return-to-go and cost-to-go, for sequence models (CDT, MOSDT).

    A window starts at a step drawn uniformly over all steps, or, with ``episode_weights`` (E,),
    in an episode drawn with those weights and then at a uniform step of it. Windows are
    left-aligned: positions past the episode's end are zero and ``mask`` is False there.
    Returns-to-go are the undiscounted suffix sums of the view's rewards (team rewards for the
    centralized view, per-agent rewards for the per-agent view), computed once here.
    """

    def __init__(self, view: StepView, seq_len: int, batch_size: int, episode_weights: np.ndarray | None = None):
        _check_view(view, batch_size)
        if seq_len < 1:
            raise ValueError(f"seq_len must be >= 1, got {seq_len}")
        self.view = view
        self.seq_len = seq_len
        self.batch_size = batch_size
        self.episode_ends = view.episode_starts + view.episode_lengths
        self.returns_to_go = returns_to_go(view.rewards, view.episode_starts, view.episode_lengths)
        """(N[, n]) float32."""
        self.costs_to_go = returns_to_go(view.costs, view.episode_starts, view.episode_lengths)
        """(N[, n]) float32."""
        self.probabilities: np.ndarray | None = None
        if episode_weights is not None:
            w = np.asarray(episode_weights, dtype=np.float64)
            if w.shape != (view.num_episodes,):
                raise ValueError(f"episode_weights must have shape ({view.num_episodes},), got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ValueError("episode_weights must be finite, non-negative and not all zero")
            self.probabilities = w / w.sum()

    def draw_starts(self, rng: np.random.Generator) -> np.ndarray:
        """(B,) flat step index where each window starts."""
        v = self.view
        if self.probabilities is None:
            return rng.integers(0, v.num_steps, size=self.batch_size)
        episodes = rng.choice(v.num_episodes, size=self.batch_size, p=self.probabilities)
        return v.episode_starts[episodes] + rng.integers(0, v.episode_lengths[episodes])

    def windows(self, starts: np.ndarray) -> dict[str, np.ndarray]:
        """The windows that begin at flat steps ``starts`` (B,)."""
        v, K = self.view, self.seq_len
        episodes = v.step_episode[starts]
        steps = starts[:, None] + np.arange(K)  # (B, K)
        ends = self.episode_ends[episodes][:, None]
        mask = steps < ends
        steps = np.minimum(steps, ends - 1)  # gather a valid row, then zero it below
        out = {
            "observations": v.observations_at(v.state_rows(steps)),
            "actions": _take(v.actions, steps),
            "returns_to_go": _take(self.returns_to_go, steps),
            "costs_to_go": _take(self.costs_to_go, steps),
            "rewards": _take(v.rewards, steps),
            "costs": _take(v.costs, steps),
            "timesteps": steps - v.episode_starts[episodes][:, None],
        }
        pad = ~mask
        for value in out.values():
            value[pad] = 0
        out["mask"] = mask
        return out

    def sample(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """observations (B, K, ...), actions (B, K, ...), returns_to_go / costs_to_go / rewards /
        costs (B, K[, n]) float32, timesteps (B, K) int64 (step within the episode), mask (B, K) bool."""
        return self.windows(self.draw_starts(rng))
