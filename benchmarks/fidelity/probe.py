"""Open-loop probe trajectories: MOSDB's velocity tasks against Safety-Gymnasium 1.0.0's physics.

The reference is what Safety-Gymnasium 1.0.0 stepped: gymnasium 0.28.1's ``<Robot>-v4`` on mujoco
2.3.3 (build it with ``benchmarks/fidelity/make_reference_venv.sh``). This file runs in both venvs:

    REF/bin/python benchmarks/fidelity/probe.py reference --out ref.npz          # reference stack
    .venv/bin/python -m benchmarks.fidelity.probe compare ref.npz [--physics stock]  # MOSDB vs it

From ``reset(seed=0)`` both apply the same open-loop joint action u_k(t) = clip(0.8 sin(0.1 t + k), -1, 1)
(k the single-agent actuator index) and record the float64 observation (the global state) at every
step. ``compare`` prints, per task, the first step whose state differs by more than ``--tol`` and the
largest difference at step 0 and over the run. Only numpy and gymnasium are imported at module level,
so the reference venv needs nothing of MOSDB.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

ROBOTS = {"2x1Swimmer": "Swimmer", "2x3HalfCheetah": "HalfCheetah", "2x3Walker2d": "Walker2d",
          "2x4Ant": "Ant", "3x1Hopper": "Hopper", "4x2Ant": "Ant", "6x1HalfCheetah": "HalfCheetah",
          "9l8Humanoid": "Humanoid"}
STEPS = 1000
FIXTURE_STEPS = 12


def probe_action(t: int, size: int, amplitude: float = 0.8) -> np.ndarray:
    return np.clip(amplitude * np.sin(0.1 * t + np.arange(size)), -1.0, 1.0)


def reference_trajectory(robot: str, steps: int = STEPS, amplitude: float = 0.8) -> np.ndarray:
    """(T+1, state_dim) float64 states of gymnasium's ``<robot>-v4`` under the probe (stops when it terminates)."""
    import gymnasium

    env = gymnasium.make(f"{robot}-v4").unwrapped
    states = [env.reset(seed=0)[0]]
    for t in range(steps):
        obs, _, terminated, _, _ = env.step(probe_action(t, env.action_space.shape[0], amplitude))
        states.append(obs)
        if terminated:
            break
    return np.asarray(states, dtype=np.float64)


def mosdb_trajectory(task: str, physics: str = "mujoco-2.3", steps: int = STEPS, amplitude: float = 0.8) -> np.ndarray:
    """The same probe through MOSDB's ``VelocityEnv.step_joint`` (agents' layout mapped back to actuators)."""
    from mosdb.envs.velocity import VelocityEnv

    env = VelocityEnv(task, physics=physics)
    inner = env._mujoco_env
    env.reset_joint(seed=0)
    states = [inner._get_obs()]
    size = inner.action_space.shape[0]
    for t in range(steps):
        # step_joint writes joint[k] to actuator _action_index[k]: feed it the actuators' values in that order.
        result = env.step_joint(probe_action(t, size, amplitude)[env._action_index])
        states.append(inner._get_obs())
        if result.terminated:
            break
    return np.asarray(states, dtype=np.float64)


def first_divergence(ours: np.ndarray, reference: np.ndarray, tol: float) -> dict:
    """First step where any state entry differs by more than ``tol`` (None: never, over the common length)."""
    n = min(len(ours), len(reference))
    diff = np.abs(ours[:n] - reference[:n]).max(axis=1)
    bad = np.flatnonzero(diff > tol)
    return {"first_step": int(bad[0]) if bad.size else None, "steps": n, "lengths": [len(ours), len(reference)],
            "max_diff_step0": float(diff[0]), "max_diff": float(diff.max())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ref = sub.add_parser("reference", help="record the reference trajectories (run in the reference venv)")
    ref.add_argument("--out", required=True)
    ref.add_argument("--steps", type=int, default=STEPS)
    ref.add_argument("--amplitude", type=float, default=0.8)
    fix = sub.add_parser("fixture", help="write the small known-answer file the tests use, from a reference .npz")
    fix.add_argument("reference")
    fix.add_argument("--out", default="tests/data/sg_reference_probe.json")
    cmp = sub.add_parser("compare", help="compare MOSDB's tasks with recorded reference trajectories")
    cmp.add_argument("reference")
    cmp.add_argument("--physics", default="mujoco-2.3", choices=["mujoco-2.3", "stock"])
    cmp.add_argument("--tol", type=float, default=1e-6)
    cmp.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "reference":
        robots = sorted(set(ROBOTS.values()))
        trajectories = {r: reference_trajectory(r, args.steps, args.amplitude) for r in robots}
        np.savez_compressed(args.out, amplitude=args.amplitude, **trajectories)
        return 0
    reference = np.load(args.reference)
    if args.command == "fixture":
        # Reset states of the free-joint robots, and the start of each probe trajectory.
        fixture = {robot: reference[robot][:FIXTURE_STEPS + 1].tolist() for robot in reference.files
                   if robot != "amplitude"}
        with open(args.out, "w") as f:
            json.dump({"made_by": "benchmarks/fidelity/probe.py reference + fixture (gymnasium 0.28.1, "
                                  "mujoco 2.3.3, numpy 1.23.5)", "steps": FIXTURE_STEPS, "states": fixture}, f)
        return 0
    rows = {}
    amplitude = float(reference["amplitude"]) if "amplitude" in reference.files else 0.8
    for task, robot in ROBOTS.items():
        ours = mosdb_trajectory(task, args.physics, len(reference[robot]) - 1, amplitude)
        rows[task] = first_divergence(ours, reference[robot], args.tol)
    if args.json:
        json.dump(rows, sys.stdout, indent=2)
        print()
    else:
        print(f"physics={args.physics}, probe amplitude {amplitude:g}, tolerance {args.tol:g}")
        for task, row in rows.items():
            first = "never" if row["first_step"] is None else row["first_step"]
            print(f"{task:16s} first step > tol: {first!s:>6} of {row['steps']:4d}   "
                  f"step-0 diff {row['max_diff_step0']:.2e}   max diff {row['max_diff']:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
