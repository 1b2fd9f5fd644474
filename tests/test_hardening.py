"""Bad input never lands silently: overwrite refusals, invalid inputs to the filter, NaN, duplicates."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdb.data import ShardError, build_demo_shard, shard_problems
from mosdb.filter import filter_shards


@pytest.fixture
def shard(tmp_path):
    return build_demo_shard(tmp_path / "v.h5", episodes=6, seed=0, max_steps=20)


@pytest.mark.parametrize("command", ["export", "plot"])
def test_export_and_plot_never_overwrite_their_input(shard, command):
    before = shard.read_bytes()
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(shard)])
    assert result.exit_code == 1 and "input files" in result.output
    assert shard.read_bytes() == before


@pytest.mark.parametrize("command,suffix", [("export", ".h5"), ("plot", ".png")])
def test_export_and_plot_need_force_to_replace(shard, tmp_path, command, suffix):
    out = tmp_path / f"out{suffix}"
    out.write_bytes(b"keep me")
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(out)])
    assert result.exit_code == 1 and "--force" in result.output and out.read_bytes() == b"keep me"
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(out), "--force"])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() != b"keep me"


@pytest.mark.parametrize("key", ["rewards", "costs", "states"])
def test_nan_is_a_validation_problem(shard, key):
    with h5py.File(shard, "r+") as f:
        data = f[f"episodes/000000/{key}"]
        values = data[()]
        values.flat[0] = np.nan
        data[...] = values
    assert any("NaN" in p for p in shard_problems(shard))


def test_filter_refuses_invalid_input_and_writes_nothing(shard, tmp_path):
    with h5py.File(shard, "r+") as f:
        f["episodes/000001/terminated"][0] = True  # a terminal flag mid-episode
    out = tmp_path / "curated.h5"
    with pytest.raises(ShardError, match="last step"):
        filter_shards([shard], out)
    assert not out.exists() and not list(tmp_path.glob("curated*"))


def test_filter_refuses_a_steering_return_attribute(shard, tmp_path):
    with h5py.File(shard, "r+") as f:
        f["episodes/000002"].attrs["return"] = 1e9
    with pytest.raises(ShardError, match="attribute return"):
        filter_shards([shard], tmp_path / "curated.h5")


def test_the_same_shard_twice_is_read_once(shard, tmp_path):
    result = filter_shards([shard, shard], tmp_path / "curated.h5")
    assert result.report.num_input == 6 and result.report.num_duplicates == 6


def test_resume_leaves_files_it_did_not_write(tmp_path):
    from collectors.runner import RunConfig, collect

    run = RunConfig("2x1Swimmer", "mappo-lag", num_envs=1, rollout_length=10, snapshot_every=1, eval_episodes=0,
                    episode_len=10, total_steps=20)
    folder = collect(run, None, tmp_path / "run", progress=False)
    mine = folder / "shards" / "my_notes.txt"
    mine.write_text("keep")
    stray = folder / "shards" / "it000009-000009.h5.tmp"
    stray.write_bytes(b"partial")
    collect(run, None, folder, resume=True, progress=False)
    assert mine.read_text() == "keep" and not stray.exists()


def test_a_live_collection_run_is_locked(tmp_path, lock_holder):
    from collectors.runner import LOCK_FILE, RunConfig, collect
    from mosdb.locks import FolderInUseError

    folder = tmp_path / "run"
    lock_holder(folder / LOCK_FILE)
    run = RunConfig("2x1Swimmer", "mappo-lag", num_envs=1, rollout_length=10, eval_episodes=0, episode_len=10,
                    total_steps=10)
    with pytest.raises(FolderInUseError, match="in use by another process"):
        collect(run, None, folder, resume=True, progress=False)


def test_pool_workers_die_with_their_parent(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import time\n"
        "from mosdb.jobs import run_jobs\n"
        "def child(k):\n"
        "    import os; open(f'{k}.pid', 'w').write(str(os.getpid())); time.sleep(120)\n"
        "if __name__ == '__main__':\n"
        "    run_jobs(child, [0, 1], workers=2)\n")
    (tmp_path / "main.py").write_text(script)
    parent = subprocess.Popen([sys.executable, "main.py"], cwd=tmp_path)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not all((tmp_path / f"{k}.pid").exists() for k in (0, 1)):
        time.sleep(0.2)
    pids = [int((tmp_path / f"{k}.pid").read_text()) for k in (0, 1)]
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 20
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = [p for p in pids if os.path.exists(f"/proc/{p}") and "zombie" not in
                 open(f"/proc/{p}/status").read().lower()]
        time.sleep(0.2)
    assert not alive


def test_a_failing_close_leaves_no_temporary_file(tmp_path, monkeypatch):
    from mosdb.data import CollectorInfo, ShardWriter
    from mosdb.envs import get_task

    writer = ShardWriter(tmp_path / "x.h5", get_task("2x1Swimmer"), CollectorInfo("mappo-lag", 25.0, 0))
    writer.open()

    def full_disk(path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("mosdb.data.writer.fsync_path", full_disk)
    with pytest.raises(OSError, match="No space"):
        writer.close()
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "x.h5.tmp").exists()


def test_bench_help_lists_the_algorithms():
    from benchmarks.algorithms import known_names

    text = CliRunner().invoke(cli, ["bench", "--help"], terminal_width=400).output
    flat = " ".join(text.split())
    assert all(name in flat for name in known_names())


@pytest.mark.parametrize("option,value,message", [
    ("--rollout-length", "0", "x>=1"), ("--snapshot-every", "0", "x>=1"), ("--steps", "-5", "x>=1"),
    ("--eval-episodes", "-1", "x>=0"), ("--num-envs", "0", "x>=1"), ("--cost-limit", "nan", "finite numbers >= 0"),
    ("--seed", "-1", "integers >= 0"), ("--task", "2x4ant", "did you mean 2x4Ant?")])
def test_collect_checks_its_options_before_anything_starts(tmp_path, option, value, message):
    args = ["collect", "--task", "2x1Swimmer", "--out", str(tmp_path / "run"), "--quiet", option, value]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("args,message", [
    (["--reward-bins", "1000000000"], "1<=x<=10000"), (["--cost-bins", "0"], "1<=x<=10000"),
    (["--cost-limit", "nan"], "finite number >= 0"), (["--cost-range", "5", "1"], "MIN < MAX"),
    (["--reward-range", "0", "inf"], "MIN < MAX")])
def test_filter_checks_its_options(shard, tmp_path, args, message):
    result = CliRunner().invoke(cli, ["filter", str(shard), "--out", str(tmp_path / "f.h5"), *args])
    assert result.exit_code == 2 and message in result.output and not (tmp_path / "f.h5").exists()


def test_isolated_validation_names_a_file_that_kills_the_reader(shard, tmp_path, monkeypatch):
    """A child that dies (as on a segfault inside HDF5) becomes a problem naming that file only."""
    import mosdb.data.isolated as isolated

    other = tmp_path / "other.h5"
    other.write_bytes(shard.read_bytes())
    code = ("import os, sys, json\n"
            "if any(p.endswith('other.h5') for p in sys.argv[2:]): os.kill(os.getpid(), 11)\n"
            "print(json.dumps([[] for _ in sys.argv[2:]]))\n")
    monkeypatch.setattr(isolated, "_CHILD", code)
    assert isolated.shard_problems_isolated([shard, other]) == [
        [], ["reading it crashed the HDF5 library (signal SIGSEGV): the file is corrupt"]]


def test_the_cli_error_boundary_gives_one_line(shard, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")  # so that --out's parent cannot be created, even by root
    for args in (["export", str(shard), "--out", str(blocker / "x.h5")],
                 ["filter", str(shard), "--out", str(blocker / "f.h5")],
                 ["plot", str(shard), "--out", str(blocker / "p.png")]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 1 and "Traceback" not in result.output, (args, result.output)
        assert "Error:" in result.output and "a-file" in result.output


def test_manifest_never_publishes_a_symlink_or_a_partial_file(shard, tmp_path):
    from mosdb.manifest import build_manifest

    secret = tmp_path / "secret.txt"
    secret.write_text("not for publishing")
    folder = tmp_path / "mirror" / "mosdb" / "2x1Swimmer" / "demo-25-v0"
    folder.mkdir(parents=True)
    (folder / "shard-000.h5").write_bytes(shard.read_bytes())
    (folder / "shard-001.h5.partial").write_bytes(b"half")
    (folder / "passwd").symlink_to(secret)
    result = build_manifest(tmp_path / "mirror")
    [entry] = result.manifest.datasets
    assert [f.path.rsplit("/", 1)[1] for f in entry.files] == ["shard-000.h5"]


def test_records_name_paths_under_mosdb_home_portably(tmp_path, monkeypatch):
    from mosdb.paths import expand_path, portable_path

    monkeypatch.setenv("MOSDB_HOME", str(tmp_path / "home"))
    inside = tmp_path / "home" / "datasets" / "x.h5"
    assert portable_path(inside) == "$MOSDB_HOME/datasets/x.h5"
    assert expand_path(portable_path(inside)) == inside
    assert portable_path(tmp_path / "elsewhere.h5") == str(tmp_path / "elsewhere.h5")
    monkeypatch.setenv("MOSDB_HOME", str(tmp_path / "moved"))  # another machine: the record still resolves
    assert expand_path("$MOSDB_HOME/datasets/x.h5") == tmp_path / "moved" / "datasets" / "x.h5"
