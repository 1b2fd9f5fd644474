"""Fuzz: every reading command on seeded corruptions of a real shard.

Each case corrupts a valid shard one way (random byte flips, a zeroed range, a truncation, an edited
attribute or dataset, or a huge episode length in the index), then runs verify, info, filter, export, plot and manifest on it. Every command
must end with exit code 0, 1 or 2 and no traceback, and a file it writes under its final name must pass
verify. The cases run in a child process, so that a crash inside the HDF5 library fails the test
(naming the case) instead of killing pytest. A few cases run by default; many under ``-m slow``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

KINDS = ("flips", "zeros", "truncate", "attribute", "dataset", "index")


def corrupt(source: Path, target: Path, seed: int) -> str:
    """Write a corrupted copy of ``source``; returns what was done."""
    import h5py

    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    data = bytearray(source.read_bytes())
    if kind == "flips":
        where = rng.integers(0, len(data), 50)
        for i, value in zip(where, rng.integers(0, 256, 50), strict=True):
            data[i] = value
        target.write_bytes(bytes(data))
    elif kind == "zeros":
        start, length = int(rng.integers(0, len(data) - 4096)), int(rng.integers(64, 4096))
        data[start:start + length] = b"\0" * length
        target.write_bytes(bytes(data))
    elif kind == "truncate":
        target.write_bytes(bytes(data[: int(rng.integers(0, len(data)))]))
    else:
        shutil.copy(source, target)
        with h5py.File(target, "r+") as f:
            episode = f["episodes"][sorted(f["episodes"])[int(rng.integers(0, len(f["episodes"])))]]
            if kind == "index":  # a length readers would allocate by: 1e11 steps
                f["index"]["length"][int(rng.integers(0, len(f["index"]["length"])))] = 10**11
            elif kind == "attribute":
                key = ["num_episodes", "num_steps", "cost_limit", "team_signal", "state_dim", "task"][seed % 6]
                f.attrs[key] = [np.nan, "x" * 10, 10**11, -1, b"\xff"][int(rng.integers(0, 5))]
            else:
                name = sorted(episode)[int(rng.integers(0, len(episode)))]
                del episode[name]
                episode.create_dataset(name, data=np.full(3, np.nan))
    return kind


def _commands(path: Path, out: Path) -> list[tuple[list[str], Path | None]]:
    root = out / "mirror"
    return [(["verify", str(path)], None), (["info", str(path)], None), (["info", str(path), "--json"], None),
            (["filter", str(path), "--out", str(out / "filtered.h5")], out / "filtered.h5"),
            (["export", str(path), "--out", str(out / "dsrl.h5")], None),
            (["plot", str(path), "--out", str(out / "scatter.png")], None),
            (["manifest", str(root)], None)]


def run_cases(seeds: list[int], work: Path) -> list[str]:
    """Run every command on each seed's corruption; returns the failures (empty: all held)."""
    from click.testing import CliRunner

    from mosdb.cli.main import cli
    from mosdb.data import build_demo_shard
    from mosdb.data.validate import shard_problems

    source = build_demo_shard(work / "valid.h5", episodes=6, seed=0, max_steps=20)
    failures = []
    for seed in seeds:
        case = work / f"case{seed}"
        case.mkdir()
        path = case / "shard.h5"
        kind = corrupt(source, path, seed)
        mirror_folder = case / "mirror" / "mosdb" / "2x1Swimmer" / "fuzz-25-v0"
        mirror_folder.mkdir(parents=True)
        shutil.copy(path, mirror_folder / "shard-000.h5")
        for args, written in _commands(path, case):
            result = CliRunner().invoke(cli, args)
            label = f"seed {seed} ({kind}): mosdb {' '.join(args[:1])}"
            if result.exit_code not in (0, 1, 2) or "Traceback" in result.output:
                failures.append(f"{label}: exit {result.exit_code}: {result.output[-300:]}")
            elif result.exception is not None and not isinstance(result.exception, SystemExit):
                failures.append(f"{label}: raised {type(result.exception).__name__}: {result.exception}")
            if written is not None and written.exists() and shard_problems(written):
                failures.append(f"{label}: wrote {written.name}, which fails verify: {shard_problems(written)[:2]}")
    return failures


def _run_in_child(seeds: list[int], tmp_path: Path) -> None:
    code = ("import json, sys; from pathlib import Path; from tests.test_fuzz import run_cases; "
            "print(json.dumps(run_cases(json.loads(sys.argv[1]), Path(sys.argv[2]))))")
    done = subprocess.run([sys.executable, "-c", code, json.dumps(seeds), str(tmp_path)], capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parents[1], timeout=3000)
    assert done.returncode == 0, f"the fuzz child died (exit {done.returncode}): {done.stderr[-2000:]}"
    failures = json.loads(done.stdout.strip().splitlines()[-1])
    assert not failures, "\n".join(failures)


def test_a_few_corruptions(tmp_path):
    _run_in_child(list(range(len(KINDS))), tmp_path)


@pytest.mark.slow
def test_many_corruptions(tmp_path):
    _run_in_child(list(range(5, 205)), tmp_path)
