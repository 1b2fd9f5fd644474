"""One training loop for every offline algorithm: run folder, checkpoints, per-step log, NaN guard.

A run folder holds ``config.json`` (the resolved config, ``dataclasses.asdict``), ``run.json``
(algorithm, task, dataset, seed, steps), ``train_log.csv`` (one row per update: step, seconds since
the run started, every loss), ``checkpoint_<step>.pt`` files (``torch.load(weights_only=True)``),
``latest`` (the newest checkpoint's file name) and, when a callback returns metrics, ``eval_log.csv``.
torch is imported inside functions only: ``mosdb`` stays importable without it.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHECKPOINT_FORMAT = "mosdb-offline-checkpoint"
CHECKPOINT_VERSION = 1
DEFAULT_CHECKPOINT_EVERY = 2500
"""OSRL evaluates (and saves) every 2500 steps: 40 checkpoints in 100k steps, as the paper."""

Callback = Callable[[int, Any, Path], "Mapping[str, Any] | None"]


class NaNLossError(RuntimeError):
    """A loss turned NaN or infinite; training stopped and the last good checkpoint was kept."""

    def __init__(self, step: int, losses: Mapping[str, float], checkpoint: Path | None):
        self.step, self.losses, self.checkpoint = step, dict(losses), checkpoint
        bad = ", ".join(f"{k}={v}" for k, v in losses.items() if not math.isfinite(v))
        kept = f"the last good checkpoint is {checkpoint}" if checkpoint else "no checkpoint had been written yet"
        super().__init__(f"non-finite loss at step {step} ({bad}); training stopped, {kept}")


@dataclass
class RunResult:
    """What :func:`train` did."""

    out_dir: Path
    steps: int
    """The step the run ended at (its last update)."""
    checkpoint: Path
    """The final checkpoint."""
    losses: dict[str, float] = field(default_factory=dict)
    """The last update's losses."""
    seconds: float = 0.0
    """Wall time of this call's updates (excluding setup)."""
    start_step: int = 0
    """0, or the checkpoint step a resumed run continued from."""


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed memory for reuse instead of handing it back to the OS after every step.

    Training allocates and frees the same few-MB activations every step; with glibc's defaults they
    come from fresh mmap pages each time, and the page faults cost about 15% of a CDT step on CPU.
    Returns whether the setting took (False off glibc). Process-wide; the loop calls it once.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(mallopt(m_mmap_threshold, 32 * 1024 * 1024)) and bool(mallopt(m_trim_threshold, 1 << 30))


def checkpoint_path(out_dir: str | os.PathLike, step: int) -> Path:
    return Path(out_dir) / f"checkpoint_{step}.pt"


def latest_checkpoint(out_dir: str | os.PathLike) -> Path | None:
    """The checkpoint ``latest`` names, or None for a run without one."""
    pointer = Path(out_dir) / "latest"
    if not pointer.exists():
        return None
    path = Path(out_dir) / pointer.read_text().strip()
    return path if path.exists() else None


def save_checkpoint(out_dir: Path, step: int, algorithm, rng) -> Path:
    """Write ``checkpoint_<step>.pt`` (via a temporary name) and point ``latest`` at it."""
    import torch

    path = checkpoint_path(out_dir, step)
    state = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": step,
             "algorithm": algorithm.state_dict(), "numpy_rng": rng.bit_generator.state,
             "torch_rng": torch.get_rng_state()}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    pointer = out_dir / "latest.tmp"
    pointer.write_text(path.name + "\n")
    os.replace(pointer, out_dir / "latest")
    return path


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read a checkpoint with ``weights_only=True`` and check its format."""
    import torch

    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a MOSDB offline checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: unsupported checkpoint version {state.get('version')!r}")
    return state


def config_from_dict(config_class: type, data: Mapping[str, Any]):
    """Rebuild a config dataclass from ``config.json`` (lists back to tuples where the default is one)."""
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{config_class.__name__} has no fields {unknown}")
    values = {}
    for key, value in data.items():
        default = fields[key].default
        values[key] = tuple(value) if isinstance(default, tuple) and isinstance(value, list) else value
    return config_class(**values)


def _dataset_paths(dataset_path) -> list[str]:
    """The dataset's files as run.json records them: under MOSDB_HOME as ``$MOSDB_HOME/...``."""
    from mosdb.paths import portable_path

    paths = [dataset_path] if isinstance(dataset_path, (str, os.PathLike)) else list(dataset_path)
    return [portable_path(p) for p in paths]


def _prune(out_dir: Path, keep: int | None, current: Path) -> None:
    if keep is None:
        return
    found = sorted(out_dir.glob("checkpoint_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    for old in found[:-keep] if keep > 0 else found:
        if old != current:
            old.unlink()


def _read_log(path: Path, upto: int) -> tuple[list[str], list[dict]]:
    if not path.exists():
        return [], []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = [row for row in reader if int(row["step"]) <= upto]
        return list(reader.fieldnames or []), rows


def train(algorithm: Callable[..., Any], config: Any, dataset_path: str | os.PathLike | Sequence,
          task: str, out_dir: str | os.PathLike, *, steps: int | None = None, seed: int | None = None,
          checkpoint_every: int | None = None, eval_every: int | None = None, callback: Callback | None = None,
          resume: bool = False, keep_checkpoints: int | None = None, device: str = "cpu",
          bf16: bool = False) -> RunResult:
    """Train ``algorithm(config, spec, dataset)`` on a dataset and write a run folder.

    Args:
        algorithm: builder of the algorithm (see :class:`mosdb.offline.policy.Algorithm`).
        config: its config dataclass; ``steps`` and ``seed`` default to ``config.update_steps`` and
            ``config.seed``.
        dataset_path: a shard, or several shards of one task.
        task: the task name; must be the dataset's.
        out_dir: the run folder (created).
        checkpoint_every: steps between checkpoints (default ``eval_every`` or 2500); the last step
            always gets one.
        eval_every: steps between ``callback(step, algorithm, checkpoint_path)`` calls (a checkpoint
            is written first); metrics it returns go to ``eval_log.csv``. Also called at the last step.
        resume: continue from ``latest`` (the config must equal the run's ``config.json``).
        keep_checkpoints: keep only this many newest checkpoints (None: all).
        device: ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` (:mod:`mosdb.offline.device`); batches are
            moved there once per update. Recorded in ``run.json``, not in the config.
        bf16: run each update under bfloat16 autocast (no loss scaling needed); fp32 otherwise.

    Raises:
        NaNLossError: a loss became NaN/inf (the row is logged; no checkpoint is written after it).
    """
    import torch

    from mosdb.data import open_dataset
    from mosdb.envs import get_task
    from mosdb.offline.device import place, to_device
    from mosdb.seeding import set_seed

    keep_freed_memory()
    spec = get_task(task)
    steps = int(config.update_steps if steps is None else steps)
    seed = int(config.seed if seed is None else seed)
    checkpoint_every = int(checkpoint_every or eval_every or DEFAULT_CHECKPOINT_EVERY)
    dataset = open_dataset(dataset_path)
    if dataset.spec.name != spec.name:
        raise ValueError(f"the dataset is for task {dataset.spec.name!r}, not {spec.name!r}")
    rng = set_seed(seed)
    algo = algorithm(config, spec, dataset)
    device = place(algo, device)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    resolved = dataclasses.asdict(getattr(algo, "config", config))
    start = 0
    if resume and latest_checkpoint(out) is not None:
        previous = json.loads((out / "config.json").read_text())
        current = json.loads(json.dumps(resolved))  # tuples become lists, as in the file
        # A field the saved run predates (a knob added later) matches when it holds its default.
        defaults = json.loads(json.dumps(dataclasses.asdict(type(config)())))
        previous = {**{k: defaults[k] for k in set(current) - set(previous) if k in defaults}, **previous}
        if previous != current:
            diff = sorted(k for k in set(previous) | set(current) if previous.get(k) != current.get(k))
            raise ValueError(f"cannot resume {out}: the config differs from its config.json in {diff}")
        state = load_checkpoint(latest_checkpoint(out))
        algo.load_state_dict(state["algorithm"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        start = int(state["step"])
    else:
        (out / "config.json").write_text(json.dumps(resolved, indent=2) + "\n")
    run = {"algorithm": getattr(algo, "name", type(algo).__name__), "task": spec.name,
           "dataset": _dataset_paths(dataset_path), "seed": seed, "steps": steps, "device": str(device),
           "bf16": bool(bf16)}
    (out / "run.json").write_text(json.dumps(run, indent=2) + "\n")

    log_path = out / "train_log.csv"
    fieldnames, old_rows = _read_log(log_path, start)
    log_file = open(log_path, "w", newline="")
    writer = csv.DictWriter(log_file, fieldnames=fieldnames, extrasaction="ignore") if fieldnames else None
    if writer:
        writer.writeheader()
        writer.writerows(old_rows)
    last = latest_checkpoint(out) if start else None
    losses: dict[str, float] = {}
    began = time.perf_counter()
    try:
        for step in range(start + 1, steps + 1):
            batch = to_device(algo.sample(rng), device)
            with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=bf16):
                losses = {k: float(v) for k, v in algo.update(batch).items()}
            row = {"step": step, "seconds": round(time.perf_counter() - began, 4), **losses}
            if writer is None:
                writer = csv.DictWriter(log_file, fieldnames=list(row), extrasaction="ignore")
                writer.writeheader()
            writer.writerow(row)
            if not all(math.isfinite(v) for v in losses.values()):
                raise NaNLossError(step, losses, last)
            evaluate_now = callback is not None and eval_every and (step % eval_every == 0 or step == steps)
            if step % checkpoint_every == 0 or step == steps or evaluate_now:
                log_file.flush()
                last = save_checkpoint(out, step, algo, rng)
                _prune(out, keep_checkpoints, last)
            if evaluate_now:
                metrics = callback(step, algo, last)
                if metrics:
                    _append_eval(out / "eval_log.csv", {"step": step, **metrics})
    finally:
        log_file.close()
    if last is None:  # steps <= start: nothing to do, but report the checkpoint we have
        last = latest_checkpoint(out) or save_checkpoint(out, start, algo, rng)
    return RunResult(out_dir=out, steps=max(steps, start), checkpoint=last, losses=losses,
                     seconds=time.perf_counter() - began, start_step=start)


def _append_eval(path: Path, row: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def load_algorithm(algorithm: Callable[..., Any], run_dir: str | os.PathLike,
                   checkpoint: str | os.PathLike | None = None, with_dataset: bool = False, device: str = "cpu"):
    """Rebuild a trained algorithm from a run folder (``latest`` checkpoint unless one is given).

    ``algorithm`` must carry ``config_class``. Without ``with_dataset`` the dataset is not opened
    (enough to act); with it, the algorithm can also sample and train on.
    """
    from mosdb.envs import get_task

    run_dir = Path(run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    config = config_from_dict(algorithm.config_class, json.loads((run_dir / "config.json").read_text()))
    dataset = None
    if with_dataset:
        from mosdb.data import open_dataset
        from mosdb.paths import expand_path

        dataset = open_dataset([expand_path(p) for p in run["dataset"]])
    algo = algorithm(config, get_task(run["task"]), dataset)
    path = Path(checkpoint) if checkpoint is not None else latest_checkpoint(run_dir)
    if path is None:
        raise FileNotFoundError(f"{run_dir} has no checkpoint")
    from mosdb.offline.device import place

    place(algo, device)
    algo.load_state_dict(load_checkpoint(path)["algorithm"])
    return algo
