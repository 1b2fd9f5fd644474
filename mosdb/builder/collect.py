"""The collection stage of a build: a recipe's runs as collector jobs, run phase by phase.

Every run resumes (a finished run is reused as it is), so a build that was interrupted, or one that
adds tasks, redoes nothing. Each run folder gets ``build_time.json`` (wall and CPU seconds of the
process that trained it, summed over resumptions) for the dataset card and for ``--dry-run``'s
estimates.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from mosdb.builder.recipe import Recipe, RunSpec, run_folder

TIME_FILE = "build_time.json"


def run_config(recipe: Recipe, run: RunSpec):
    """The :class:`collectors.runner.RunConfig` of one recipe run."""
    from collectors.runner import RunConfig

    fork_from = None
    if run.fork is not None:
        parent = recipe.run(run.fork)
        # Relative to this run's folder (<preset>/<task>/<id>/seed<s>), so builds move freely.
        fork_from = f"../../{parent.id}/seed{parent.seed}"
    return RunConfig(task=recipe.task, algo=run.algo, cost_limit=run.cost_limit, seed=run.seed,
                     total_steps=run.steps, num_envs=run.num_envs, rollout_length=run.rollout_length,
                     snapshot_every=run.snapshot_every, eval_episodes=run.eval_episodes, torch_threads=1,
                     fork_from=fork_from, fork_iteration=recipe.fork_iteration(run))


def phase_jobs(recipes: list[Recipe], build_root: Path) -> list[list[Any]]:
    """Jobs of every recipe, grouped into phases that can each run in parallel (parents first)."""
    from collectors.sweep import Job

    phases: list[list[Any]] = []
    for recipe in recipes:
        for depth, runs in enumerate(recipe.phases()):
            while len(phases) <= depth:
                phases.append([])
            phases[depth] += [Job(run_config(recipe, run), str(build_root / run_folder(recipe, run)), resume=True)
                              for run in runs]
    return phases


def timed_job(job) -> dict:
    """Run one collection job (resuming), adding this process's wall and CPU time to its folder's record."""
    from collectors.sweep import run_job

    wall, cpu = time.perf_counter(), time.process_time()
    summary = run_job(job, progress=False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    path = Path(job.run_dir) / TIME_FILE
    record = json.loads(path.read_text()) if path.exists() else {"wall_s": 0.0, "cpu_s": 0.0, "sessions": 0}
    if cpu > 1.0 or record["sessions"] == 0:  # a finished run that was only re-read adds no session
        record = {"wall_s": record["wall_s"] + wall, "cpu_s": record["cpu_s"] + cpu,
                  "sessions": record["sessions"] + 1}
        tmp = path.with_name(TIME_FILE + ".tmp")
        tmp.write_text(json.dumps(record))
        os.replace(tmp, path)
    return {**summary, **record}


def run_phases(phases: list[list[Any]], workers: int = 1, backend: str = "local", ray_address: str | None = None,
               echo=print) -> list[dict]:
    from mosdb import jobs as dispatch

    results = []
    for k, jobs in enumerate(phases):
        echo(f"phase {k + 1}/{len(phases)}: {len(jobs)} run(s) on {workers} worker(s) ({backend})")
        done = dispatch.run_jobs(timed_job, jobs, workers=workers, backend=backend, ray_address=ray_address)
        for r in done:
            echo(f"  {r['task']} {r['algo']} d={r['cost_limit']:g}: {r['episodes']} episodes, "
                 f"{r['steps']} steps, {r['cpu_s']:.0f} CPU-s")
        results += done
    return results
