"""Reading untrusted shards where a crash of the HDF5 library cannot take the caller with it.

A shard with random byte flips can make the HDF5 C library segfault; in-process, that kills the
command with no word about which file. :func:`shard_problems_isolated` runs the validator in a child
Python process: a child that dies (a signal, or no answer) turns into a problem naming the file.
Used by ``mosdb verify``, the download's validation and ``mosdb manifest``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

TIMEOUT_S = 600.0
_CHILD = ("import json, sys\n"
          "from mosdb.data.validate import shard_problems\n"
          "episodes = sys.argv[1] == 'episodes'\n"
          "print(json.dumps([shard_problems(p, episodes=episodes) for p in sys.argv[2:]]))\n")


def _death(code: int) -> str:
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def _run(paths: list[str], timeout: float, episodes: bool) -> list[list[str]] | str:
    """The child's answer, or why it gave none."""
    depth = "episodes" if episodes else "root"
    try:
        done = subprocess.run([sys.executable, "-c", _CHILD, depth, *paths], capture_output=True, text=True,
                              timeout=timeout, env={**os.environ, "PYTHONFAULTHANDLER": ""})
    except subprocess.TimeoutExpired:
        return f"reading it took over {timeout:.0f} s and was stopped"
    if done.returncode != 0:
        return f"reading it crashed the HDF5 library ({_death(done.returncode)}): the file is corrupt"
    try:
        answer = json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return "the validator gave no answer: the file is corrupt"
    return answer


def shard_problems_isolated(paths: Sequence[str | os.PathLike], timeout: float = TIMEOUT_S,
                            episodes: bool = True) -> list[list[str]]:
    """``shard_problems(path, episodes=episodes)`` of every path (same order), computed in a child process.

    All files are checked in one child; if it dies, each file is checked in its own child so that the
    problem names the file that crashed it.
    """
    names = [str(Path(p)) for p in paths]
    if not names:
        return []
    answer = _run(names, timeout, episodes)
    if isinstance(answer, list):
        return answer
    if len(names) == 1:
        return [[answer]]
    return [problems for name in names for problems in shard_problems_isolated([name], timeout, episodes)]
