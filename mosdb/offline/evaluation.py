"""Evaluation: all episodes of a policy in one vector env, actions batched across environments.

Episode return and cost are the team reward and cost summed over the episode (velocity tasks: the
shared per-step value, agent 0's). Normalized return = return / task max_return (Table 13);
normalized cost = cost / cost_limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mosdb.offline.policy import VIEWS, Policy


@dataclass
class EvalResult:
    """Per-episode results of one evaluation, in a fixed order (environment copy, then episode)."""

    returns: np.ndarray
    """(E,) float64 team returns."""
    costs: np.ndarray
    """(E,) float64 team cost returns."""
    lengths: np.ndarray
    """(E,) int64 episode lengths."""
    max_return: float
    """The task's max return (for normalization)."""

    def normalized_returns(self) -> np.ndarray:
        return self.returns / self.max_return

    def normalized_costs(self, cost_limit: float) -> np.ndarray:
        if cost_limit <= 0:
            raise ValueError(f"cost_limit must be > 0 to normalize costs, got {cost_limit}")
        return self.costs / cost_limit

    def summary(self, cost_limit: float | None = None) -> dict[str, float]:
        """Means and standard deviations, JSON-ready (normalized values too when ``cost_limit`` is given)."""
        out = {"episodes": int(len(self.returns)), "return_mean": float(self.returns.mean()),
               "return_std": float(self.returns.std()), "cost_mean": float(self.costs.mean()),
               "cost_std": float(self.costs.std()), "length_mean": float(self.lengths.mean()),
               "normalized_return_mean": float(self.normalized_returns().mean())}
        if cost_limit is not None:
            out["normalized_cost_mean"] = float(self.normalized_costs(cost_limit).mean())
        return out


def _inputs(view: str, states: np.ndarray, observations: np.ndarray, local: list[np.ndarray] | None) -> np.ndarray:
    if view == "centralized":
        return states
    if view == "per-agent":
        return observations
    width = max(x.shape[1] for x in local)  # zero-padded at the end, as PerAgentView(obs_mode="local")
    out = np.zeros((local[0].shape[0], len(local), width), dtype=np.float32)
    for i, x in enumerate(local):
        out[:, i, : x.shape[1]] = x
    return out


def evaluate(policy: Policy, task: str, num_episodes: int, seed: int = 0, num_envs: int | None = None) -> EvalResult:
    """Run ``num_episodes`` episodes of ``policy`` in ``num_envs`` (default: one per episode) copies.

    Copy j of the vector env plays episodes j, j + num_envs, ... (reset seeds from ``seed``), so the
    result depends only on (policy, task, num_episodes, seed, num_envs).
    """
    from mosdb.data.schema import team_rule, team_signal
    from mosdb.envs import get_task, make_vector_env

    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    view = getattr(policy, "view", "centralized")
    if view not in VIEWS:
        raise ValueError(f"policy.view must be one of {VIEWS}, got {view!r}")
    spec = get_task(task)
    N = min(num_envs or num_episodes, num_episodes)
    quota = np.array([num_episodes // N + (j < num_episodes % N) for j in range(N)])
    rule = team_rule(spec.suite)
    env = make_vector_env(task, N, seed=seed, local_observations=(view == "local"))
    try:
        observations, info = env.reset()
        x = _inputs(view, info["states"], observations, info.get("local_observations"))
        policy.reset(N)
        results: list[list[tuple[float, float, int]]] = [[] for _ in range(N)]
        ret, cost, length = np.zeros(N), np.zeros(N), np.zeros(N, dtype=np.int64)
        while any(len(r) < q for r, q in zip(results, quota, strict=True)):
            step = env.step(policy.act(x))
            team_r, team_c = team_signal(step.rewards, rule), team_signal(step.costs, rule)
            ret += team_r
            cost += team_c
            length += 1
            done = step.done
            for j in np.flatnonzero(done):
                if len(results[j]) < quota[j]:
                    results[j].append((float(ret[j]), float(cost[j]), int(length[j])))
            ret[done], cost[done], length[done] = 0.0, 0.0, 0
            if view == "centralized":
                policy.observe(team_r, team_c, done)
            else:
                policy.observe(step.rewards, step.costs, done)
            x = _inputs(view, step.states, step.observations, step.local_observations)
    finally:
        env.close()
    rows = [row for per_copy in results for row in per_copy]
    return EvalResult(returns=np.array([r[0] for r in rows]), costs=np.array([r[1] for r in rows]),
                      lengths=np.array([r[2] for r in rows], dtype=np.int64), max_return=float(spec.max_return))
