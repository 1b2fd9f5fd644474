"""Many collection runs: the task x algorithm x cost-limit x seed grid, locally or on Ray.

Each job trains in its own process (torch threads set per process by the run config) and writes
``<out>/<task>/<algo>-<cost limit>/seed<seed>/``. ``workers=1`` runs the jobs one after another in
this process (with a progress bar); ``workers>1`` uses a spawn process pool; ``backend="ray"`` sends
one task per job to a Ray cluster (``out`` must then be on a filesystem every node sees).
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from collectors.runner import ALGORITHMS, RunConfig, collect, format_cost
from mosdb.overrides import coerce_field


@dataclass
class Job:
    """One run of the grid, picklable for a process pool or Ray."""

    run: RunConfig
    run_dir: str
    faithful: bool = False
    """Use SafePO's exact update schedule and multiplier (``<Config>.safepo()``)."""
    overrides: dict = field(default_factory=dict)
    """Algorithm-config fields to set, as strings (``{"num_minibatches": "4"}``)."""
    resume: bool = False


def run_dir_for(out: str | os.PathLike, task: str, algo: str, cost_limit: float, seed: int) -> Path:
    return Path(out) / task / f"{algo}-{format_cost(cost_limit)}" / f"seed{seed}"


def algo_config(algo: str, faithful: bool = False, overrides: dict | None = None):
    """The algorithm config of a job: MOSDB defaults (or SafePO's with ``faithful``) plus overrides."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; expected one of {sorted(ALGORITHMS)}")
    cls = ALGORITHMS[algo][1]
    values = {k: coerce_field(cls, k, str(v)) for k, v in (overrides or {}).items()}
    return cls.safepo(**values) if faithful else cls(**values)


def expand(tasks: list[str], algos: list[str], cost_limits: list[float], seeds: list[int],
           out: str | os.PathLike, faithful: bool = False, overrides: dict | None = None,
           resume: bool = False, **run_fields) -> list[Job]:
    """The grid as jobs, in task, algorithm, cost-limit, seed order."""
    jobs = []
    for task in tasks:
        for algo in algos:
            algo_config(algo, faithful, overrides)  # fail before any job starts
            for cost in cost_limits:
                for seed in seeds:
                    run = RunConfig(task=task, algo=algo, cost_limit=float(cost), seed=int(seed), **run_fields)
                    jobs.append(Job(run, str(run_dir_for(out, task, algo, cost, seed)), faithful,
                                    dict(overrides or {}), resume))
    return jobs


def run_job(job: Job, progress: bool = False) -> dict:
    """Run one job; returns a JSON-ready summary (run folder, shards, episodes, steps)."""
    config = algo_config(job.run.algo, job.faithful, job.overrides)
    run_dir = collect(job.run, config, job.run_dir, resume=job.resume, progress=progress)
    return summarize(run_dir)


def summarize(run_dir: str | os.PathLike) -> dict:
    from mosdb.data import open_dataset

    run_dir = Path(run_dir)
    shards = sorted(str(p) for p in (run_dir / "shards").glob("*.h5"))
    config = json.loads((run_dir / "config.json").read_text())["run"]
    out = {"run_dir": str(run_dir), "task": config["task"], "algo": config["algo"],
           "cost_limit": config["cost_limit"], "seed": config["seed"], "shards": len(shards),
           "episodes": 0, "steps": 0}
    if shards:
        dataset = open_dataset(shards)
        out["episodes"] = len(dataset)
        out["steps"] = int(dataset.num_steps)
    return out


def _run_quiet(job: Job) -> dict:
    return run_job(job, progress=False)


def run_jobs(jobs: list[Job], workers: int = 1, backend: str = "local", progress: bool = True,
             ray_address: str | None = None) -> list[dict]:
    """Run every job (serially, in a local process pool, or on Ray); results come back in job order."""
    from mosdb import jobs as dispatch

    serial = backend == "local" and (workers <= 1 or len(jobs) <= 1)
    # Only a run in this process may draw a progress bar; pool workers and Ray tasks stay quiet.
    function = functools.partial(run_job, progress=progress) if serial else _run_quiet
    return dispatch.run_jobs(function, jobs, workers=workers, backend=backend, ray_address=ray_address)
