"""The validator catches each kind of damage; a killed writer leaves nothing that looks like a shard."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from mosdb.data import CollectorInfo, ShardError, ShardWriter, open_dataset, shard_problems, validate_shard
from mosdb.data.demo import synthetic_episode
from mosdb.envs import get_task


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("good") / "good.h5"
    with ShardWriter(path, spec, CollectorInfo("synthetic", 25.0, 0)) as w:
        for T in (40, 25, 60):
            w.add(synthetic_episode(spec, T, rng))
    return path


@pytest.fixture
def copy(good, tmp_path):
    target = tmp_path / "shard.h5"
    shutil.copy(good, target)
    return target


def assert_invalid(path, match: str) -> None:
    with pytest.raises(ShardError, match=match) as info:
        validate_shard(path)
    assert str(path) in str(info.value)


def test_good_shard_passes(good):
    assert shard_problems(good) == []
    assert validate_shard(good).num_steps == 125


def test_truncated_file(copy):
    size = copy.stat().st_size
    with open(copy, "r+b") as fh:
        fh.truncate(size // 2)
    assert_invalid(copy, "truncated|corrupt")
    with pytest.raises(ShardError, match="truncated|corrupt"):
        open_dataset(copy)


def test_corrupt_bytes(copy):
    # Scribble over the back half, where compressed chunks live; the header stays readable.
    size = copy.stat().st_size
    with open(copy, "r+b") as fh:
        fh.seek(size // 2)
        fh.write(np.random.default_rng(0).bytes(size // 4))
    assert shard_problems(copy)  # reported, not raised from deep inside h5py
    assert_invalid(copy, "corrupt|episode|cannot")


@pytest.mark.parametrize("key", ["episodes/000001/costs", "episodes/000000/actions/agent_1",
                                 "episodes/000002/local_observations/agent_0"])
def test_dropped_key(copy, key):
    with h5py.File(copy, "r+") as f:
        del f[key]
    assert_invalid(copy, f"lacks datasets.*{key.split('/', 2)[2]}")


def test_dropped_attribute(copy):
    with h5py.File(copy, "r+") as f:
        del f.attrs["cost_limit"]
    assert_invalid(copy, "missing root attributes.*cost_limit")


def test_wrong_version(copy):
    with h5py.File(copy, "r+") as f:
        f.attrs["format_version"] = 2
    assert_invalid(copy, "unsupported format_version 2")
    with pytest.raises(ShardError, match="unsupported format_version"):
        open_dataset(copy)


def test_foreign_files(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not a shard")
    assert_invalid(text, "cannot open as HDF5")
    other = tmp_path / "dsrl.h5"
    with h5py.File(other, "w") as f:
        f["observations"] = np.zeros((3, 2))
    assert_invalid(other, "not a MOSDB shard")
    assert_invalid(tmp_path / "missing.h5", "no such file")


def test_counts_and_values(copy):
    with h5py.File(copy, "r+") as f:
        f.attrs["num_steps"] = 7
        f["episodes/000000/actions/agent_0"][3] = 5.0
        f["episodes/000001/costs"][0] = 2.0
        f["episodes/000002/truncated"][0] = True
    problems = " | ".join(shard_problems(copy))
    assert "num_steps is 7" in problems
    assert "outside the action space" in problems
    assert "costs must lie in [0, 1]" in problems
    assert "nowhere before" in problems


def test_index_must_match_the_attributes(copy):
    with h5py.File(copy, "r+") as f:
        f["index/return"][1] = 1e6
    assert_invalid(copy, "index/return disagrees")
    with h5py.File(copy, "r+") as f:
        del f["index"]
    assert validate_shard(copy).num_episodes == 3  # the index is a cache: optional
    assert len(open_dataset(copy)) == 3


def test_wrong_shape(copy):
    with h5py.File(copy, "r+") as f:
        del f["episodes/000000/states"]
        f["episodes/000000/states"] = np.zeros((40, 8), dtype=np.float32)  # T rows instead of T+1
    assert_invalid(copy, r"states has shape \(40, 8\), expected \(41, 8\)")


_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from mosdb.data import CollectorInfo, ShardWriter
    from mosdb.data.demo import synthetic_episode
    from mosdb.envs import get_task
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    with ShardWriter(sys.argv[1], spec, CollectorInfo("synthetic", 25.0, 0)) as w:
        for i in range(10**6):
            w.add(synthetic_episode(spec, 200, rng))
            if i == 3:
                print("ready", flush=True)
""")


def _kill_mid_write(path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


def test_killed_writer_leaves_no_shard(tmp_path):
    path = tmp_path / "shard.h5"
    _kill_mid_write(path)
    assert not path.exists()
    assert sorted(p.name for p in tmp_path.glob("*.h5")) == []
    leftovers = list(tmp_path.iterdir())
    assert [p.name for p in leftovers] == ["shard.h5.tmp"]  # scratch, not a shard name


def test_killed_rewrite_keeps_the_old_shard(good, tmp_path):
    path = tmp_path / "shard.h5"
    shutil.copy(good, path)
    before = path.read_bytes()
    _kill_mid_write(path)
    assert path.read_bytes() == before and validate_shard(path).num_episodes == 3


def test_docs_example_writes_a_valid_shard(tmp_path):
    # docs/format.md promises an outsider can write a shard with h5py alone: run its example.
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "format.md").read_text()
    code = text.split("## Writing a shard with h5py alone", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "handmade.h5"
    exec(compile(code, "docs/format.md", "exec"), {"path": path})
    assert shard_problems(path) == []
    ds = open_dataset(path)
    assert len(ds) == 1 and ds.per_agent().observations.shape == (3, 2, 10)
