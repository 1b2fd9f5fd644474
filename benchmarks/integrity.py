"""Run integrity for ``mosdb bench``: option checks, a config hash per cell, and locks.

- Every numeric option is range-checked before anything starts (:func:`check_options`).
- Each cell stores the hash of its full config (task, algorithm, seed, the dataset's sha256, limit,
  steps, evaluation settings) in ``cell.json``; a rerun whose config differs is refused with what
  differs (``force`` starts the cell over).
- A lock per run folder (``bench.lock``) makes a second ``mosdb bench`` on the same folder refuse
  instead of interleaving; a lock per cell (``cell.lock``) guards cells run by pool workers or Ray.
  Locks are ``flock`` locks, released by the kernel when a process dies, so a crash leaves none.
"""

from __future__ import annotations

import hashlib
import json
import math
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mosdb import locks


class BenchIntegrityError(RuntimeError):
    """A rerun that does not match, a folder in use, or an option out of range."""


def check_options(steps: int, eval_every: int, eval_episodes: int, cost_limit: float, seeds: list[int],
                  workers: int, torch_threads: int, num_cpus: float = 1.0, num_gpus: float = 0.0,
                  retries: int = 0) -> None:
    """Raise ValueError naming the first option out of range and what would be valid."""
    checks = [
        (steps >= 1, f"--steps must be >= 1, got {steps}"),
        (1 <= eval_every <= max(steps, 1), f"--eval-every must lie in [1, --steps={steps}], got {eval_every}"),
        (eval_episodes >= 1, f"--eval-episodes must be >= 1, got {eval_episodes}"),
        (math.isfinite(cost_limit) and cost_limit > 0, f"--cost-limit must be a positive number, got {cost_limit}"),
        (bool(seeds) and all(s >= 0 for s in seeds), f"--seeds must be non-negative integers, got {seeds}"),
        (len(set(seeds)) == len(seeds), f"--seeds repeat: {seeds}"),
        (workers >= 1, f"--workers must be >= 1, got {workers}"),
        (torch_threads >= 1, f"--torch-threads must be >= 1, got {torch_threads}"),
        (math.isfinite(num_cpus) and num_cpus > 0, f"--num-cpus must be > 0, got {num_cpus}"),
        (math.isfinite(num_gpus) and num_gpus >= 0, f"--num-gpus must be >= 0 (a fraction shares a GPU), got {num_gpus}"),
        (retries >= 0, f"--retries must be >= 0, got {retries}"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)


def config_hash(config: dict[str, Any]) -> str:
    """sha256 of a JSON-ready config (sorted keys), the identity of a cell's work."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def differences(saved: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``key: saved -> current`` for every key whose value differs."""
    keys = sorted(set(saved) | set(current))
    return [f"{k}: {saved.get(k)!r} -> {current.get(k)!r}" for k in keys if saved.get(k) != current.get(k)]


def check_cell(folder: Path, config: dict[str, Any], force: bool) -> str:
    """``new``, ``same`` or (with ``force``) ``restart`` for a cell folder; refuses a differing config."""
    record_path = folder / "cell.json"
    if not record_path.exists():
        return "new"
    saved = json.loads(record_path.read_text()).get("config")
    if saved is None:
        if force:
            return "restart"
        raise BenchIntegrityError(f"{folder} was made by an older mosdb without a config hash; "
                                  "pass --force to start it over")
    if config_hash(saved) == config_hash(config):
        return "same"
    if force:
        return "restart"
    raise BenchIntegrityError(f"{folder} holds a cell run with another config ("
                              + "; ".join(differences(saved, config))
                              + "); use another --out, or --force to start the cell over")


@contextmanager
def folder_lock(path: Path, what: str):
    """:func:`mosdb.locks.folder_lock` for bench: a held lock is a :class:`BenchIntegrityError`."""
    try:
        with locks.folder_lock(path, what, "wait for it, or use another --out"):
            yield
    except locks.FolderInUseError as exc:
        raise BenchIntegrityError(str(exc).replace("another process", "another mosdb bench")) from None


def dataset_digest(shards: list[Path]) -> list[str]:
    """sha256 of every shard of a cell's dataset, in path order."""
    from mosdb.filter import sha256_file

    return [sha256_file(p) for p in shards]
