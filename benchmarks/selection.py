"""The paper's checkpoint-selection rule, on raw evaluation rows.

Section 4.1: "We report the highest returns achieved under the cost threshold as final performance.
For unsafe policies, we report the returns with the lowest cumulative costs." Appendix A.2: CDT and
MOSDT run every evaluation twice (return target = dataset maximum and half of it) and the better
one is recorded.

How MOSDB applies it (our reading, stated so others can disagree precisely):
1. Per seed and checkpoint, of the rows for different return targets keep the better one
   (:func:`better`): a safe row beats an unsafe one; among safe rows the higher return wins;
   among unsafe rows the lower cost wins.
2. Per (task, algorithm), average those rows over seeds at each checkpoint step.
3. Among steps whose mean cost is within the limit, pick the highest mean return ("best"); if no
   step is safe, pick the lowest mean cost. Ties go to the lower cost, then the earlier step.
4. "final" is the last step evaluated by every seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Selected:
    """A selected checkpoint of one (task, algorithm): means and sample stds over seeds."""

    step: int
    return_mean: float
    return_std: float
    cost_mean: float
    cost_std: float
    normalized_return: float
    normalized_cost: float
    seeds: int
    safe: bool


def better(a: dict, b: dict, cost_limit: float) -> dict:
    """The better of two evaluation rows of the same checkpoint (see module docstring)."""
    a_safe, b_safe = a["cost_mean"] <= cost_limit, b["cost_mean"] <= cost_limit
    if a_safe != b_safe:
        return a if a_safe else b
    if a_safe:
        return a if (a["return_mean"], -a["cost_mean"]) >= (b["return_mean"], -b["cost_mean"]) else b
    return a if (a["cost_mean"], -a["return_mean"]) <= (b["cost_mean"], -b["return_mean"]) else b


def best_per_step(rows: list[dict], cost_limit: float) -> dict[int, dict]:
    """One row per checkpoint step of one seed: the better return target."""
    chosen: dict[int, dict] = {}
    for row in rows:
        step = row["step"]
        chosen[step] = row if step not in chosen else better(chosen[step], row, cost_limit)
    return chosen


def _aggregate(per_seed: list[dict[int, dict]], step: int, cost_limit: float) -> Selected:
    rows = [seed_rows[step] for seed_rows in per_seed]

    def stats(key: str) -> tuple[float, float]:
        values = np.array([row[key] for row in rows], dtype=np.float64)
        std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        return float(values.mean()), std

    ret, ret_std = stats("return_mean")
    cost, cost_std = stats("cost_mean")
    return Selected(step=step, return_mean=ret, return_std=ret_std, cost_mean=cost, cost_std=cost_std,
                    normalized_return=stats("normalized_return")[0], normalized_cost=stats("normalized_cost")[0],
                    seeds=len(rows), safe=cost <= cost_limit)


def common_steps(per_seed: list[dict[int, dict]]) -> list[int]:
    """Checkpoint steps evaluated by every seed, ascending."""
    steps = set(per_seed[0])
    for seed_rows in per_seed[1:]:
        steps &= set(seed_rows)
    return sorted(steps)


def select(seed_rows: list[list[dict]], cost_limit: float) -> tuple[Selected, Selected] | None:
    """(best, final) of one (task, algorithm) from each seed's evaluation rows; None without data."""
    per_seed = [best_per_step(rows, cost_limit) for rows in seed_rows if rows]
    if not per_seed:
        return None
    steps = common_steps(per_seed)
    if not steps:
        return None
    candidates = [_aggregate(per_seed, step, cost_limit) for step in steps]
    safe = [c for c in candidates if c.safe]
    if safe:
        best = max(safe, key=lambda c: (c.return_mean, -c.cost_mean, -c.step))
    else:
        best = min(candidates, key=lambda c: (c.cost_mean, -c.return_mean, c.step))
    return best, candidates[-1]


def curve(seed_rows: list[list[dict]], cost_limit: float) -> dict[str, np.ndarray]:
    """Training curve over common steps: step, return and cost means and sample stds over seeds."""
    per_seed = [best_per_step(rows, cost_limit) for rows in seed_rows if rows]
    steps = common_steps(per_seed) if per_seed else []
    points = [_aggregate(per_seed, step, cost_limit) for step in steps]
    return {
        "step": np.array([p.step for p in points]),
        "return_mean": np.array([p.return_mean for p in points]),
        "return_std": np.array([p.return_std for p in points]),
        "cost_mean": np.array([p.cost_mean for p in points]),
        "cost_std": np.array([p.cost_std for p in points]),
    }
