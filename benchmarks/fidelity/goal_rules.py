"""What Safety-Gymnasium 1.2.0's MultiGoal quirks change: the paper's names (-v0) against their -v1 repairs.

    python -m benchmarks.fidelity.goal_rules > benchmarks/results/fidelity/goal_rules.txt

Prints, per goal task and version, how often each robot starts within 0.45 m of a hazard centre
(``--layouts`` seeded layouts) and each agent's cost rate under uniform random actions
(``--episodes`` seeded episodes per Point task; the Ant ones are left out by default because their
random walk rarely reaches a hazard). Issue 17 measured on Safety-Gymnasium itself: agent_1 near a
hazard in 39% (level 1) and 25% (level 2) of resets; agent_1's random-policy cost rate on Point 0.073.
"""

from __future__ import annotations

import argparse
import platform

import numpy as np

from mosdb.envs import make_env
from mosdb.envs.goal.layout import GOAL_TASKS, sample_layout
from mosdb.envs.registry import get_task

NEAR = 0.45


def near_hazard_fraction(env_id: str, layouts: int, seed: int) -> np.ndarray:
    """(2,) fraction of layouts in which each robot starts within NEAR of a hazard centre."""
    config, rng = GOAL_TASKS[env_id], np.random.default_rng(seed)
    near = np.zeros(2)
    for _ in range(layouts):
        layout = sample_layout(rng, config)
        gaps = np.sqrt(((layout.robots[:, None] - layout.hazards[None]) ** 2).sum(-1)).min(axis=1)
        near += gaps < NEAR
    return near / layouts


def random_cost_rate(task: str, episodes: int, seed: int) -> np.ndarray:
    """(2,) per-agent cost per step under uniform random actions, episodes reset with seeds seed, seed+1, ..."""
    env = make_env(task)
    rng = np.random.default_rng(seed)
    costs, steps = np.zeros(2), 0
    for episode in range(episodes):
        env.reset_joint(seed + episode)
        done = False
        while not done:
            step = env.step_joint(rng.uniform(-1.0, 1.0, sum(env.spec.action_dims)))
            costs += step.costs
            steps += 1
            done = step.terminated or step.truncated
    return costs / steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=5000)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"# python -m benchmarks.fidelity.goal_rules --layouts {args.layouts} --episodes {args.episodes} "
          f"--seed {args.seed}  ({platform.machine()}, numpy {np.__version__})")
    print(f"{'task':<18} {'robot near hazard (0, 1)':<26} random-policy cost rate (agent_0, agent_1)")
    for env_id in sorted(GOAL_TASKS):
        task = get_task(env_id).name
        near = near_hazard_fraction(env_id, args.layouts, args.seed)
        rate = ""
        if GOAL_TASKS[env_id].robot == "Point" and args.episodes:
            r = random_cost_rate(task, args.episodes, args.seed)
            rate = f"{r[0]:.4f}, {r[1]:.4f}  ({args.episodes} episodes)"
        print(f"{task:<18} {near[0]:.3f}, {near[1]:.3f}{'':<14} {rate}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
