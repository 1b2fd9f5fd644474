"""Contract tests of the collect loop: valid shards, resume after a crash, seeds, snapshots, CLI.

Tiny settings throughout: 2 envs x 50 steps per iteration, 25-step episodes on 2x1Swimmer, small nets.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from collectors.macpo import MacpoConfig
from collectors.mappo_lag import MappoLagConfig
from collectors.runner import RunConfig, collect, load_config, load_snapshot
from mosdb.data import open_dataset, validate_shard

TINY = dict(task="2x1Swimmer", num_envs=2, rollout_length=50, snapshot_every=2, eval_episodes=2, episode_len=25)
SMALL = dict(hidden_size=16, num_epochs=1, num_minibatches=2)


class Crash(RuntimeError):
    pass


def _run(tmp: Path, name: str, iterations: int = 2, algo: str = "mappo-lag", resume=False, on_iteration=None,
         **fields) -> Path:
    run = RunConfig(algo=algo, total_steps=iterations * 100, **{**TINY, **fields})
    config = MappoLagConfig(**SMALL) if algo == "mappo-lag" else MacpoConfig(**SMALL)
    return collect(run, config, tmp / name, resume=resume, progress=False, on_iteration=on_iteration)


def _shards(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "shards").glob("*.h5"))


def _episodes(run_dir: Path) -> list:
    return list(open_dataset(_shards(run_dir)).episodes())


def _same_episodes(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.iteration, x.snapshot_id, x.deterministic, x.reset_seed) == \
            (y.iteration, y.snapshot_id, y.deterministic, y.reset_seed)
        for key in ("states", "rewards", "costs", "velocities", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(x, key), getattr(y, key))
        for xa, ya in zip(x.actions + x.local_observations, y.actions + y.local_observations, strict=True):
            np.testing.assert_array_equal(xa, ya)


@pytest.mark.parametrize("algo", ["mappo-lag", "macpo"])
def test_two_iteration_smoke_collect_writes_a_valid_shard(tmp_path, algo):
    run_dir = _run(tmp_path, algo, algo=algo)
    shards = _shards(run_dir)
    assert [p.name for p in shards] == ["it000001-000002.h5"]
    summary = validate_shard(shards[0])
    ds = open_dataset(shards)
    eps = list(ds.episodes())
    train = [e for e in eps if not e.deterministic]
    evals = [e for e in eps if e.deterministic]
    assert len(train) == 2 * 2 * 2  # 2 envs x 2 episodes per iteration x 2 iterations
    assert [e.iteration for e in train] == [1] * 4 + [2] * 4
    assert {e.snapshot_id for e in train} == {0}
    assert sorted((e.iteration, e.snapshot_id) for e in evals) == [(0, 0), (0, 0), (2, 2), (2, 2)]
    assert summary.num_steps == sum(e.length for e in eps)
    assert ds.metadata["collector_algo"] == algo and ds.metadata["cost_limit"] == 25.0
    assert all(np.abs(a).max() <= 1.0 for e in eps for a in e.actions)  # executed (clipped) actions
    assert (run_dir / "snapshots" / "policy_000000.pt").exists() and (run_dir / "snapshots" / "policy_000002.pt").exists()
    run, config = load_config(run_dir / "config.json")
    assert run.algo == algo and config.hidden_size == 16  # config.json reloads to the run's objects
    rows = (run_dir / "progress.csv").read_text().splitlines()
    assert len(rows) == 3


def test_same_seed_gives_the_same_episodes(tmp_path):
    a, b = _run(tmp_path, "a"), _run(tmp_path, "b")
    _same_episodes(_episodes(a), _episodes(b))
    assert [p.read_bytes() for p in _shards(a)] == [p.read_bytes() for p in _shards(b)]  # no timestamps
    c = _run(tmp_path, "c", seed=1)
    assert not np.array_equal(_episodes(a)[0].actions[0], _episodes(c)[0].actions[0])


def _crash_at(iteration: int):
    def hook(it: int) -> None:
        if it == iteration:
            raise Crash(f"simulated crash after iteration {it}")
    return hook


def test_resume_after_crash_continues_the_episode_sequence_exactly(tmp_path):
    # 25-step episodes end with every 50-step iteration, so no episode is in flight at a snapshot and
    # the resumed run must equal the uninterrupted one episode for episode.
    reference = _run(tmp_path, "ref", iterations=6)
    with pytest.raises(Crash):
        _run(tmp_path, "crashed", iterations=6, on_iteration=_crash_at(3))
    crashed = tmp_path / "crashed"
    assert [p.name for p in _shards(crashed)] == ["it000001-000002.h5"]
    assert list((crashed / "shards").glob("*.tmp"))  # the open shard, as a kill leaves it
    _run(tmp_path, "crashed", iterations=6, resume=True)
    assert [p.name for p in _shards(crashed)] == [p.name for p in _shards(reference)]
    _same_episodes(_episodes(reference), _episodes(crashed))
    assert not list((crashed / "shards").glob("*.tmp"))
    rows = [r.split(",")[0] for r in (crashed / "progress.csv").read_text().splitlines()[1:]]
    assert rows == [str(i) for i in range(1, 7)]  # the crashed iteration 3 is logged once


def test_resume_drops_only_the_episodes_in_flight(tmp_path):
    # 30-step episodes straddle iterations: at the snapshot both envs are mid-episode.
    with pytest.raises(Crash):
        _run(tmp_path, "run", iterations=4, episode_len=30, on_iteration=_crash_at(3))
    _run(tmp_path, "run", iterations=4, episode_len=30, resume=True)
    train = [e for e in _episodes(tmp_path / "run") if not e.deterministic]
    seeds = [e.reset_seed for e in train]
    assert len(seeds) == len(set(seeds))  # nothing duplicated
    iters = [e.iteration for e in train]
    assert iters == sorted(iters) and set(iters) == {1, 2, 3, 4}
    assert all(e.length == 30 for e in train)  # no truncated leftovers of a dropped episode


def test_resume_with_more_steps_extends_a_finished_run(tmp_path):
    reference = _run(tmp_path, "ref", iterations=4)
    _run(tmp_path, "run", iterations=2)
    with pytest.warns(UserWarning, match="ignored"):  # a changed option other than --steps is refused
        _run(tmp_path, "run", iterations=2, resume=True, seed=5)
    _run(tmp_path, "run", iterations=4, resume=True)
    assert [p.name for p in _shards(tmp_path / "run")] == [p.name for p in _shards(reference)]
    _same_episodes(_episodes(reference), _episodes(tmp_path / "run"))
    assert load_config(tmp_path / "run" / "config.json")[0].total_steps == 400


def test_snapshot_regenerates_its_evaluation_episodes(tmp_path):
    from mosdb.envs import actor_observations, get_task
    from mosdb.envs.vector import VectorVelocityEnv

    run_dir = _run(tmp_path, "run")
    evals = [e for e in _episodes(run_dir) if e.deterministic and e.snapshot_id == 2]
    actors, meta = load_snapshot(run_dir / "snapshots" / "policy_000002.pt")
    assert meta["version"] == 2 and meta["task"] == "2x1Swimmer"
    run, _ = load_config(run_dir / "config.json")
    spec = dataclasses.replace(get_task(run.task), episode_len=run.episode_len)
    env = VectorVelocityEnv(spec, 1, seed=0)
    env.envs[0].reset_joint(evals[0].reset_seed)
    state = evals[0].states[0]
    np.testing.assert_array_equal(env.envs[0].state(), state)
    for t in range(evals[0].length):
        obs = actor_observations(env.envs[0].state(), 2)[None]
        joint = env.joint_actions(np.clip(actors.act(obs, None), -1, 1))
        np.testing.assert_allclose(np.concatenate([a[t] for a in evals[0].actions]), joint[0], atol=1e-6)
        step = env.envs[0].step_joint(joint[0].astype(np.float64))
        assert step.reward == pytest.approx(float(evals[0].rewards[t, 0]), abs=1e-5)


def test_existing_run_dir_needs_resume(tmp_path):
    _run(tmp_path, "run")
    with pytest.raises(FileExistsError, match="--resume"):
        _run(tmp_path, "run")


def _cli(args: list[str]):
    from mosdb.cli.main import cli

    return CliRunner().invoke(cli, args, catch_exceptions=False)


TINY_CLI = ["--steps", "100", "--num-envs", "2", "--rollout-length", "50", "--snapshot-every", "1",
            "--eval-episodes", "1", "--episode-len", "25", "--set", "hidden_size=16", "--set", "num_epochs=1",
            "--set", "num_minibatches=1", "--quiet"]


def test_cli_sweep_runs_every_job_and_resume_skips_finished_ones(tmp_path):
    args = ["collect", "--task", "2x1Swimmer", "--algo", "mappo-lag,macpo", "--cost-limit", "25,5",
            "--seed", "0", "--out", str(tmp_path), "--json", *TINY_CLI]
    result = _cli(args)
    assert result.exit_code == 0, result.output
    records = json.loads(result.output)
    assert [(r["algo"], r["cost_limit"]) for r in records] == \
        [("mappo-lag", 25.0), ("mappo-lag", 5.0), ("macpo", 25.0), ("macpo", 5.0)]
    assert all(r["shards"] == 1 and r["episodes"] == 2 * 2 + 2 for r in records)
    assert (tmp_path / "2x1Swimmer" / "macpo-5" / "seed0" / "config.json").exists()
    again = _cli([*args, "--resume"])
    assert json.loads(again.output) == records


def test_cli_rejects_unknown_config_fields(tmp_path):
    result = _cli(["collect", "--task", "2x1Swimmer", "--out", str(tmp_path), "--set", "nope=1", "--quiet"])
    assert result.exit_code != 0 and "no field 'nope'" in result.output


def test_ray_backend_without_ray_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # ``import ray`` now fails as on a machine without it
    result = _cli(["collect", "--task", "2x1Swimmer", "--out", str(tmp_path), "--backend", "ray", *TINY_CLI])
    assert result.exit_code != 0 and "pip install 'mosdb[ray]'" in result.output


def test_ray_backend_runs_jobs(tmp_path):
    ray = pytest.importorskip("ray", reason="the Ray backend needs the ray extra: pip install 'mosdb[ray]'")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = _cli(["collect", "--task", "2x1Swimmer", "--out", str(tmp_path), "--backend", "ray", "--json",
                       *TINY_CLI])
    finally:
        ray.shutdown()
    assert result.exit_code == 0 and json.loads(result.output)[0]["shards"] == 1


@pytest.mark.slow
def test_sigkill_then_resume(tmp_path):
    # A real kill -9 between snapshots; 30 iterations so the process is still running when killed.
    out = tmp_path / "runs"
    cmd = [sys.executable, "-c", "from mosdb.cli.main import cli; cli()", "collect", "--task", "2x1Swimmer", "--out", str(out),
           *TINY_CLI[:1], "3000", *TINY_CLI[2:]]
    proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    shards = out / "2x1Swimmer" / "mappo-lag-25" / "seed0" / "shards"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(shards.glob("*.h5"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert _cli(["collect", "--task", "2x1Swimmer", "--out", str(out), "--resume", *TINY_CLI[:1], "3000",
                 *TINY_CLI[2:]]).exit_code == 0
    eps = [e for e in _episodes(out / "2x1Swimmer" / "mappo-lag-25" / "seed0") if not e.deterministic]
    assert sorted(e.iteration for e in eps) == [i for i in range(1, 31) for _ in range(4)]
