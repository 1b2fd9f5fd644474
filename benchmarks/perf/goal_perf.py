"""Steps/s of the four MOS Goal tasks against Safety-Gymnasium's MultiGoal envs.

Each measurement steps seeded random actions for a fixed number of joint steps, resets included,
through the PettingZoo API (``env.step`` with action dicts, actor observations built), the array
path (``step_joint``, what the vector env calls) and the vector env with 10 copies. Rates are per
second of this process's CPU time, best of ``--repeats`` rounds, so that other work on the machine
skews them less. Safety-Gymnasium cannot be installed on Python 3.11: its rates are the ones measured
on this kind of 2-core machine (the project's reference notes, ``shared/reference/env_notes.md``, beside the repository); the target is >= 3x them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.perf.env_perf import time_vector
from mosdb.envs import make_env

SAFETY_GYMNASIUM = {"Multi-Point1": 425.0, "Multi-Point2": 233.0, "Multi-Ant1": 200.0, "Multi-Ant2": 113.0}
"""Steps/s of SafetyPointMultiGoal1/2-v0 and SafetyAntMultiGoal1/2-v0 (Safety-Gymnasium 1.2.0)."""
TARGET_RATIO = 3.0


def _time_parallel(env, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    shapes = {a: env.action_space(a).shape for a in env.possible_agents}
    start = time.process_time()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step({a: rng.uniform(-1, 1, shapes[a]) for a in env.possible_agents})
        if term["agent_0"] or trunc["agent_0"]:
            env.reset()
    return steps / (time.process_time() - start)


def _time_joint(env, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    env.reset_joint(seed)
    actions = rng.uniform(-1, 1, (steps, sum(env.spec.action_dims)))
    start = time.process_time()
    for t in range(steps):
        result = env.step_joint(actions[t])
        if result.terminated or result.truncated:
            env.reset_joint()
    return steps / (time.process_time() - start)


def _time_raw_physics(env, steps: int, seed: int) -> float:
    """The floor: the same random ctrl through 10 x mj_step + mj_forward, nothing of ours around it."""
    import mujoco

    rng = np.random.default_rng(seed)
    env.reset_joint(seed)
    m, d = env.model, env.data
    controls = rng.uniform(-1, 1, (steps, m.nu))
    start = time.process_time()
    for t in range(steps):
        d.ctrl[:] = controls[t]
        mujoco.mj_step(m, d, nstep=10)
        mujoco.mj_forward(m, d)
    return steps / (time.process_time() - start)


def _profile(env, steps: int, top: int = 8) -> None:
    """cProfile of ``env.step`` (random actions): each function's share of the total time."""
    import cProfile
    import pstats

    rng = np.random.default_rng(0)
    env.reset(seed=0)
    shapes = {a: env.action_space(a).shape for a in env.possible_agents}
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step({a: rng.uniform(-1, 1, shapes[a]) for a in env.possible_agents})
        if term["agent_0"] or trunc["agent_0"]:
            env.reset()
    profiler.disable()
    stats = pstats.Stats(profiler)
    total = stats.total_tt
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]  # by own time
    for (file, line, function), (_, _, own, _, _) in rows:
        print(f"    {100 * own / total:5.1f}%  {function} ({file.rsplit('/', 1)[-1]}:{line})")


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=1000, help="joint steps per measurement")
    parser.add_argument("--repeats", type=int, default=4, help="rounds; the best is reported")
    parser.add_argument("--tasks", default=",".join(SAFETY_GYMNASIUM))
    parser.add_argument("--no-vector", action="store_true", help="skip the 10-copy vector env")
    parser.add_argument("--profile", action="store_true", help="also print each task's cProfile shares")
    args = parser.parse_args(argv)
    rows = []
    print(f"{'task':<14}{'Safety-Gym':>11}{'env.step':>10}{'step_joint':>12}{'vector N=10':>13}"
          f"{'raw physics':>13}{'x SG':>7}  target >= {TARGET_RATIO:g}x")
    for name in args.tasks.split(","):
        env = make_env(name)
        best = {"step": 0.0, "step_joint": 0.0, "vector10": 0.0, "raw_physics": 0.0}
        for r in range(args.repeats):
            best["raw_physics"] = max(best["raw_physics"], _time_raw_physics(env, args.steps, r))
            best["step"] = max(best["step"], _time_parallel(env, args.steps, r))
            best["step_joint"] = max(best["step_joint"], _time_joint(env, args.steps, r))
            if not args.no_vector:
                best["vector10"] = max(best["vector10"], time_vector(name, 10, args.steps, r))
        reference = SAFETY_GYMNASIUM.get(name, float("nan"))
        ratio = best["step"] / reference
        rows.append({"task": name, "safety_gymnasium": reference, **best, "ratio": ratio})
        vector = f"{best['vector10']:>13,.0f}" if not args.no_vector else f"{'-':>13}"
        print(f"{name:<14}{reference:>11,.0f}{best['step']:>10,.0f}{best['step_joint']:>12,.0f}{vector}"
              f"{best['raw_physics']:>13,.0f}{ratio:>7.1f}  {'ok' if ratio >= TARGET_RATIO else 'BELOW'}", flush=True)
        if args.profile:
            _profile(env, args.steps)
    return rows


if __name__ == "__main__":
    main()
