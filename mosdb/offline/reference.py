"""Reference policies: what "learned" has to beat on a task (zero action, uniform random).

Both follow the :class:`mosdb.offline.policy.Policy` protocol on the centralized view, so
:func:`mosdb.offline.evaluate` runs them with the same protocol as any trained policy.
"""

from __future__ import annotations

import numpy as np

from mosdb.envs.registry import TaskSpec, get_task

REFERENCE_POLICIES = ("zero", "random")


class ZeroPolicy:
    """Always the zero joint action (the robot's passive dynamics)."""

    view = "centralized"

    def __init__(self, spec: TaskSpec):
        self.action_size = int(sum(spec.action_dims))

    def reset(self, num_envs: int) -> None:
        pass

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.zeros((observations.shape[0], self.action_size), dtype=np.float32)

    def observe(self, rewards: np.ndarray, costs: np.ndarray, done: np.ndarray) -> None:
        pass


class UniformRandomPolicy(ZeroPolicy):
    """Joint actions uniform within the task's action bounds, from a seeded generator."""

    def __init__(self, spec: TaskSpec, seed: int = 0):
        super().__init__(spec)
        self.low, self.high = joint_action_bounds(spec)
        self.rng = np.random.default_rng(seed)

    def act(self, observations: np.ndarray) -> np.ndarray:
        size = (observations.shape[0], self.action_size)
        return self.rng.uniform(self.low, self.high, size=size).astype(np.float32)


def joint_action_bounds(spec: TaskSpec) -> tuple[np.ndarray, np.ndarray]:
    """(A,) low and high of the joint action (agents' boxes concatenated; Humanoid's are +-0.4)."""
    from mosdb.data.schema import task_layout

    layout = task_layout(spec.name)
    return layout.action_low, layout.action_high


def reference_policy(name: str, task: str | TaskSpec, seed: int = 0):
    spec = task if isinstance(task, TaskSpec) else get_task(task)
    if name == "zero":
        return ZeroPolicy(spec)
    if name == "random":
        return UniformRandomPolicy(spec, seed)
    raise ValueError(f"unknown reference policy {name!r}; expected one of {REFERENCE_POLICIES}")


def evaluate_references(task: str, num_episodes: int = 10, seed: int = 0) -> dict[str, dict[str, float]]:
    """Each reference policy's evaluation summary (return and cost mean/std over ``num_episodes``)."""
    from mosdb.offline.evaluation import evaluate

    return {name: evaluate(reference_policy(name, task, seed), task, num_episodes, seed=seed).summary()
            for name in REFERENCE_POLICIES}
