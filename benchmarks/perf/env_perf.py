"""Steps/s of raw MaMuJoCo, of the MOSDB task wrapper and of the vector env, side by side.

Each measurement steps random actions (seeded) for a fixed number of joint steps, resets included.
Raw MaMuJoCo is built on the same v4 model the wrapper uses, so the ratio isolates wrapper overhead.
Rates are per second of this process's CPU time, best of ``--repeats`` interleaved rounds, so that
other work on the machine does not skew the ratios. Target: wrapper >= 0.9x raw.
"""

from __future__ import annotations

import argparse
import time
import warnings

import gymnasium
import numpy as np

from mosdb.envs import get_task, make_env, make_vector_env, task_names
from mosdb.envs.velocity import _LOCAL_CATEGORIES


def _raw_mamujoco(spec):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from gymnasium_robotics import mamujoco_v1

        kwargs = {"local_categories": _LOCAL_CATEGORIES[spec.scenario]} if spec.scenario in _LOCAL_CATEGORIES else {}
        return mamujoco_v1.parallel_env(spec.scenario, spec.agent_conf, agent_obsk=1,
                                        gym_env=gymnasium.make(f"{spec.scenario}-v4").unwrapped, **kwargs)


def _time_parallel(env, steps: int, seed: int, with_local: bool = False) -> float:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    shapes = {a: env.action_space(a).shape for a in env.possible_agents}
    start = time.process_time()
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, shapes[a]) for a in env.possible_agents}
        _, _, term, trunc, _ = env.step(actions)
        if with_local:
            env.local_observations()
        if term["agent_0"] or trunc["agent_0"]:
            env.reset()
    return steps / (time.process_time() - start)


def time_vector(name: str, num_envs: int, steps: int, seed: int) -> float:
    """Joint steps per CPU second of a vector env of ``num_envs`` copies under random actions."""
    vec = make_vector_env(name, num_envs, seed=seed)
    vec.reset()
    rng = np.random.default_rng(seed)
    shape = (num_envs, vec.spec.num_agents, vec.max_action_dim)
    rounds = max(1, steps // num_envs)
    start = time.process_time()
    for _ in range(rounds):
        vec.step(rng.uniform(-1, 1, shape))
    return rounds * num_envs / (time.process_time() - start)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    velocity = [t for t in task_names(available_only=True) if get_task(t).suite == "velocity"]  # goal: goal_perf
    parser.add_argument("--tasks", default=",".join(velocity))
    args = parser.parse_args(argv)
    rows = []
    print(f"{'task':<16}{'raw MaMuJoCo':>14}{'wrapper':>10}{'ratio':>7}{'wrapper+local':>15}{'ratio':>7}{'vector N=10':>13}")
    for name in args.tasks.split(","):
        spec = make_env(name).spec
        raw_env, env = _raw_mamujoco(spec), make_env(name)
        best = {"raw": 0.0, "wrapper": 0.0, "wrapper_local": 0.0, "vector10": 0.0}
        for _ in range(args.repeats):
            best["raw"] = max(best["raw"], _time_parallel(raw_env, args.steps, 0))
            best["wrapper"] = max(best["wrapper"], _time_parallel(env, args.steps, 0))
            best["wrapper_local"] = max(best["wrapper_local"], _time_parallel(env, args.steps, 0, with_local=True))
            best["vector10"] = max(best["vector10"], time_vector(name, 10, args.steps, 0))
        raw, wrapped, wrapped_local, vector = best["raw"], best["wrapper"], best["wrapper_local"], best["vector10"]
        rows.append({"task": name, **best})
        print(f"{name:<16}{raw:>14,.0f}{wrapped:>10,.0f}{wrapped / raw:>7.2f}{wrapped_local:>15,.0f}"
              f"{wrapped_local / raw:>7.2f}{vector:>13,.0f}")
    return rows


if __name__ == "__main__":
    main()
