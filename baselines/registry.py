"""The registry of baselines (name -> class, imported on first use) and the runner's entry points.

Kept apart from ``__init__`` (which re-exports them) so that ``baselines.registry`` imports even where
``baselines`` still resolves as a namespace package (an editable install made before
``baselines/__init__.py`` existed; ``pip install -e .`` again fixes that)."""

from __future__ import annotations

import importlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

ALGORITHMS: dict[str, str] = {
    "bc-all": "baselines.bc:BC",
    "bc-safe": "baselines.bc:BCSafe",
    "bcq-lag": "baselines.bcq_lag:BCQLag",
    "bear-lag": "baselines.bear_lag:BEARLag",
    "cpq": "baselines.cpq:CPQ",
    "coptidice": "baselines.coptidice:COptiDICE",
    "cdt": "baselines.cdt:CDT",
}
"""Algorithm name -> "module:class"."""


def get_algorithm(name: str):
    """The algorithm class (the builder :func:`mosdb.offline.train` takes) registered as ``name``."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(ALGORITHMS)}")
    module, cls = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_config(name: str, overrides: Mapping[str, Any] | None = None):
    """The algorithm's default config with ``overrides`` applied (unknown keys raise)."""
    cls = get_algorithm(name).config_class
    return replace(cls(), **dict(overrides or {}))


def train(algo: str, dataset_path: str | os.PathLike | Sequence, task: str, out_dir: str | os.PathLike,
          config: Any = None, overrides: Mapping[str, Any] | None = None, **loop_kwargs):
    """Train baseline ``algo`` on a dataset and task into ``out_dir``: the one entry point of the runner.

    ``config`` (a config dataclass) or ``overrides`` of the defaults; ``loop_kwargs`` go to
    :func:`mosdb.offline.train` (steps, seed, eval_every, callback, resume, keep_checkpoints, ...).
    Returns its :class:`mosdb.offline.RunResult`.
    """
    from mosdb.offline import train as train_loop

    if config is None:
        config = make_config(algo, overrides)
    elif overrides:
        config = replace(config, **dict(overrides))
    return train_loop(get_algorithm(algo), config, dataset_path, task, out_dir, **loop_kwargs)


def load(run_dir: str | os.PathLike, checkpoint: str | os.PathLike | None = None, with_dataset: bool = False):
    """The trained algorithm of a run folder (its ``latest`` checkpoint unless one is given)."""
    import json
    from pathlib import Path

    from mosdb.offline import load_algorithm

    name = json.loads((Path(run_dir) / "run.json").read_text())["algorithm"]
    return load_algorithm(get_algorithm(name), run_dir, checkpoint, with_dataset)
