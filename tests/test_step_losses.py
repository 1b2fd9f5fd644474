"""Speed work must not change what is learned: the fp32 losses of the first CDT and MOSDT training
steps (and MAPPO-L's and MACPO's first update statistics) are pinned to the values the code gave
before the speed issue's changes, to 1e-6 relative (bit-equal on the machine that recorded them).

Re-record (only for an intended change of the math, saying so in the commit):
``python -m tests.test_step_losses``, which rewrites ``tests/data/step_losses.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.cdt import CDT, CDTConfig
from collectors.buffer import Rollout
from collectors.recorder import EpisodeRecorder
from collectors.runner import Collector, RunConfig, make_algorithm
from collectors.sweep import algo_config
from mosdb.data import ShardWriter, build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdb.envs.vector import VectorVelocityEnv
from mosdb.seeding import set_seed
from mosdt.algorithm import MOSDTAlgorithm
from mosdt.config import MOSDTConfig

TASK = "2x3HalfCheetah"
EXPECTED = Path(__file__).parent / "data" / "step_losses.json"


def offline_losses(tmp: Path) -> dict[str, list[dict[str, float]]]:
    """Three updates of CDT and MOSDT from seed 0 on a short demo shard, torch reseeded per step."""
    dataset = open_dataset(build_demo_shard(tmp / "demo.h5", TASK, episodes=2, seed=0, max_steps=120))
    out = {}
    for name, cls, config in (("cdt", CDT, CDTConfig(seed=0)), ("mosdt", MOSDTAlgorithm, MOSDTConfig(seed=0))):
        torch.manual_seed(0)
        algo, rng = cls(config, get_task(TASK), dataset), np.random.default_rng(0)
        steps = []
        for k in range(3):
            torch.manual_seed(k)
            steps.append(algo.update(algo.sample(rng)))
        out[name] = steps
    return out


def collector_stats(tmp: Path) -> dict[str, list[dict[str, float]]]:
    """One update of MAPPO-L and MACPO (seed 0) on a 2-env, 64-step rollout of their fresh actors,
    collected by the collector's own rollout loop."""
    out = {}
    spec = get_task(TASK)
    for algo_name in ("mappo-lag", "macpo"):
        run = RunConfig(task=TASK, algo=algo_name, num_envs=2, rollout_length=64, eval_episodes=0)
        collector = Collector(run, algo_config(algo_name), tmp / algo_name)
        rng = set_seed(0)
        algo = make_algorithm(run, collector.algo_config, spec)
        env = VectorVelocityEnv(spec, 2, seed=0)
        obs, info = env.reset()
        recorder = EpisodeRecorder(spec.action_dims)
        recorder.begin(info)
        rollout = Rollout.empty(64, 2, spec.num_agents, spec.obs_dims[0], spec.state_dim, env.max_action_dim)
        rollout.obs[0], rollout.states[0] = obs, info["states"]
        with ShardWriter(tmp / f"{algo_name}.h5", spec, collector.info) as writer:
            collector.rollout_iteration(algo.batched_actors(), env, recorder, rollout, rng, 1, 0, writer)
        out[algo_name] = [algo.update(rollout)]
    return out


def _all(tmp: Path) -> dict:
    torch.set_num_threads(1)
    return {**offline_losses(tmp), **collector_stats(tmp)}


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    threads = torch.get_num_threads()
    try:
        return _all(tmp_path_factory.mktemp("step_losses"))
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("algo", ["cdt", "mosdt", "mappo-lag", "macpo"])
def test_training_statistics_equal_the_recorded_ones(measured, algo):
    expected = json.loads(EXPECTED.read_text())[algo]
    assert len(measured[algo]) == len(expected)
    for step, (got, want) in enumerate(zip(measured[algo], expected, strict=True)):
        assert set(got) == set(want), f"{algo} step {step}: statistics {sorted(got)} != {sorted(want)}"
        for key, value in want.items():
            assert math.isclose(got[key], value, rel_tol=1e-6, abs_tol=1e-9), \
                f"{algo} step {step} {key}: {got[key]!r} != recorded {value!r}"


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        EXPECTED.write_text(json.dumps(_all(Path(tmp)), indent=1) + "\n")
    print(f"wrote {EXPECTED}")
