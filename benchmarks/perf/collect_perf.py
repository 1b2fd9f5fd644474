"""Collector env-steps/s against raw task stepping, in one process, on 2x4Ant and 2x3HalfCheetah.

Rates per task, each per second of this process's CPU time; raw and rollout alternate in short
chunks so that other work on the machine weighs on both alike:

- raw: the vector env (10 copies, local observations on, as the collector builds it) stepped with
  random actions, uniform and policy-like (see ``_Raw``);
- rollout: the collector's rollout code (``Collector.rollout_iteration``): batched inference for
  all agents, stepping, rollout storage, episode recording and shard writing. Target >= 0.7x raw;
- end to end: an iteration's rollout (10 envs x ``--steps-per-env``) plus its update (CPU time of the
  update on a real rollout, best of ``--repeats``), for MOSDB's default schedule and SafePO's
  (``--faithful``: 5 full-batch epochs for MAPPO-L, one CPO step for MACPO). The update depends
  on the data (MACPO's CG solves for the cost gradient only once costs appear), so these are the
  figures of an early iteration.

SafePO as shipped ran MAPPO-L on 2x4Ant at ~460 env-steps/s on this machine (10 subprocess envs,
end to end; the project's reference notes (``shared/reference/online_marl.md``, beside the repository) section 5.1).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from collectors.buffer import Rollout
from collectors.recorder import EpisodeRecorder
from collectors.runner import Collector, RunConfig, make_algorithm
from collectors.sweep import algo_config
from mosdb.data import ShardWriter
from mosdb.envs.vector import VectorVelocityEnv
from mosdb.seeding import set_seed

SAFEPO_ANT_MAPPO_L = 460
INITIAL_STD = 0.5 / (1 + np.exp(-1.0))


class _Raw:
    """The vector env stepped with random actions, ``chunk`` steps per call.

    ``uniform``: U(-1, 1). ``policy``: N(0, 0.366^2) clipped, what a fresh SafePO actor samples (mean
    ~0, std sigmoid(1) * 0.5). MuJoCo's cost per step depends on the actions (contacts), so the
    collector is compared with the latter, the same workload without the collector.
    """

    def __init__(self, spec, num_envs: int, kind: str):
        self.env = VectorVelocityEnv(spec, num_envs, seed=0)
        self.env.reset()
        self.rng = np.random.default_rng(0)
        self.shape = (num_envs, spec.num_agents, self.env.max_action_dim)
        self.kind = kind

    def run(self, chunk: int) -> None:
        for _ in range(chunk):
            if self.kind == "uniform":
                actions = self.rng.uniform(-1, 1, self.shape)
            else:
                actions = np.clip(INITIAL_STD * self.rng.standard_normal(self.shape), -1, 1)
            self.env.step(actions)


class _Rollout:
    """The collector's own rollout code (``Collector.rollout_iteration``), ``chunk`` steps per call."""

    def __init__(self, task: str, algo: str, num_envs: int, chunk: int, out: Path):
        run = RunConfig(task=task, algo=algo, num_envs=num_envs, rollout_length=chunk, eval_episodes=0)
        self.collector = Collector(run, algo_config(algo), out)
        spec = self.collector.spec
        self.rng = set_seed(0)
        self.algo = make_algorithm(run, self.collector.algo_config, spec)
        self.env = VectorVelocityEnv(spec, num_envs, seed=0)
        obs, info = self.env.reset()
        self.recorder = EpisodeRecorder(spec.action_dims)
        self.recorder.begin(info)
        self.rollout = Rollout.empty(chunk, num_envs, spec.num_agents, spec.obs_dims[0], spec.state_dim,
                                     self.env.max_action_dim)
        self.rollout.obs[0], self.rollout.states[0] = obs, info["states"]
        self.writer = ShardWriter(out / f"{algo}.h5", spec, self.collector.info)
        self.writer.open()
        self.actors = self.algo.batched_actors()

    def run(self, chunk: int) -> None:
        self.collector.rollout_iteration(self.actors, self.env, self.recorder, self.rollout, self.rng, 1, 0,
                                         self.writer)
        self.rollout.carry_over()


def _update_seconds(task: str, algo: str, faithful: bool, num_envs: int, steps_per_env: int, out: Path) -> float:
    """CPU seconds of one iteration's update (plus re-exporting the numpy actors) on a real rollout."""
    probe = _Rollout(task, algo, num_envs, steps_per_env, out)
    probe.run(steps_per_env)
    config = algo_config(algo, faithful)
    algo_obj = make_algorithm(probe.collector.run, config, probe.collector.spec)
    start = time.process_time()
    algo_obj.update(probe.rollout)
    algo_obj.batched_actors()
    return time.process_time() - start


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", default="2x4Ant,2x3HalfCheetah")
    parser.add_argument("--num-envs", type=int, default=10)
    parser.add_argument("--steps-per-env", type=int, default=1000, help="Rollout length of one iteration.")
    parser.add_argument("--chunk", type=int, default=50, help="Steps per alternation of raw and rollout.")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from mosdb.envs import get_task

    rows = []
    print(f"{'task':<16}{'raw U(-1,1)':>12}{'raw policy':>11}{'rollout':>9}{'ratio':>7}   end to end "
          f"(ratio to raw policy): {'mappo-lag':>12}{'faithful':>12}{'macpo':>12}{'faithful':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks.split(","):
            spec = get_task(task)
            runners = {"raw_uniform": _Raw(spec, args.num_envs, "uniform"),
                       "raw": _Raw(spec, args.num_envs, "policy"),
                       "rollout": _Rollout(task, "mappo-lag", args.num_envs, args.chunk, Path(tmp) / f"{task}-r")}
            # Alternate short chunks of each for ``repeats`` iterations' worth of steps, so that load
            # from other processes falls on all alike; ratios are CPU-time ratios.
            spent = dict.fromkeys(runners, 0.0)
            chunks = args.repeats * args.steps_per_env // args.chunk
            for _ in range(chunks):
                for key, obj in runners.items():
                    start = time.process_time()
                    obj.run(args.chunk)
                    spent[key] += time.process_time() - start
            steps = chunks * args.chunk * args.num_envs
            rates = {key: steps / value for key, value in spent.items()}
            per_iteration = spent["rollout"] / (chunks * args.chunk / args.steps_per_env)
            updates: dict[str, float] = {}
            for algo in ("mappo-lag", "macpo"):
                for faithful in (False, True):
                    key = f"{algo}{'-faithful' if faithful else ''}"
                    update = min(_update_seconds(task, algo, faithful, args.num_envs, args.steps_per_env,
                                                 Path(tmp) / f"{task}-{key}-{r}") for r in range(args.repeats))
                    rates[key] = args.num_envs * args.steps_per_env / (per_iteration + update)
                    updates[key] = update
            rows.append({"task": task, **{k: round(v, 1) for k, v in rates.items()},
                         "update_s": {k: round(v, 3) for k, v in updates.items()}})
            cells = "".join(f"{rates[k]:>7,.0f} {rates[k] / rates['raw']:.2f}" for k in
                            ("mappo-lag", "mappo-lag-faithful", "macpo", "macpo-faithful"))
            print(f"{task:<16}{rates['raw_uniform']:>12,.0f}{rates['raw']:>11,.0f}{rates['rollout']:>9,.0f}"
                  f"{rates['rollout'] / rates['raw']:>7.2f}   {cells}", flush=True)
    print(f"(SafePO as shipped, MAPPO-L on 2x4Ant, end to end: ~{SAFEPO_ANT_MAPPO_L} steps/s wall)")
    per = args.num_envs * args.steps_per_env
    print(f"\nCPU seconds of one iteration's update ({per:,} env steps), best of {args.repeats}:")
    for row in rows:
        print(f"{row['task']:<16}" + "".join(f"{key:>20} {value:.2f}" for key, value in row["update_s"].items()))
    return rows


if __name__ == "__main__":
    main()
