"""Dataset recipes: what runs, filter and budget make a named dataset (kept as data in ``recipes/``).

A preset file (``recipes/<preset>.json``) holds run templates and, per task, the template it uses
with per-run overrides (``runs``) and runs of its own (``extra_runs``). A run is one collection (:class:`collectors.runner.RunConfig`); a run with
``fork`` starts from the final checkpoint of the run it names. The dataset a recipe builds is named
``mosdb/<task>/<collector>-<cost limit>-<preset>-v<version>`` (``collector``: the single algorithm
of its runs, else ``mixed``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import PurePosixPath
from typing import Any

from mosdb.envs.registry import get_task
from mosdb.names import DatasetName, InvalidNameError

PRESETS = ("lite", "paper", "smoke")
_RUN_KEYS = {"id", "algo", "cost_limit", "steps", "fork", "snapshot_every", "eval_episodes", "num_envs",
             "rollout_length", "seed"}


class RecipeError(ValueError):
    """A recipe or dataset name that cannot be built, with what would be valid."""


@dataclass(frozen=True)
class RunSpec:
    """One collection of a recipe."""

    id: str
    """Unique within the task's recipe; the run's folder name."""
    algo: str
    cost_limit: float
    steps: int
    """This run's own env steps (a fork's parent steps are not counted)."""
    snapshot_every: int
    eval_episodes: int
    num_envs: int
    rollout_length: int
    seed: int
    fork: str | None = None
    """Id of the run whose final checkpoint this one starts from."""

    @property
    def iterations(self) -> int:
        return max(1, -(-self.steps // (self.num_envs * self.rollout_length)))


@dataclass(frozen=True)
class Recipe:
    """Everything that makes one dataset."""

    name: DatasetName
    task: str
    preset: str
    runs: tuple[RunSpec, ...]
    filter: dict[str, Any]
    """:class:`mosdb.filter.FilterConfig` fields plus ``seed``."""
    about: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    """The recipe as resolved data (for the card)."""

    def run(self, run_id: str) -> RunSpec:
        for run in self.runs:
            if run.id == run_id:
                return run
        raise KeyError(run_id)

    def fork_iteration(self, run: RunSpec) -> int:
        """Iterations trained before ``run`` starts (its ancestors' iterations)."""
        if run.fork is None:
            return 0
        parent = self.run(run.fork)
        return self.fork_iteration(parent) + parent.iterations

    def phases(self) -> list[list[RunSpec]]:
        """Runs grouped so that every run's parent is in an earlier group."""
        depth = {run.id: self._depth(run) for run in self.runs}
        return [[r for r in self.runs if depth[r.id] == d] for d in range(max(depth.values()) + 1)]

    def _depth(self, run: RunSpec) -> int:
        return 0 if run.fork is None else 1 + self._depth(self.run(run.fork))

    @property
    def total_steps(self) -> int:
        return sum(run.steps for run in self.runs)


def load_preset(preset: str) -> dict[str, Any]:
    if preset not in PRESETS:
        raise RecipeError(f"unknown preset {preset!r}; expected one of {', '.join(PRESETS)}")
    text = resources.files("mosdb.builder").joinpath("recipes").joinpath(f"{preset}.json").read_text()
    return json.loads(text)


def recipe_tasks(preset: str = "lite") -> list[str]:
    """The tasks a preset has recipes for, in the preset's order."""
    return list(load_preset(preset)["tasks"])


def dataset_name(task: str, preset: str) -> DatasetName:
    """The name of the dataset a task's recipe builds."""
    data = load_preset(preset)
    runs = _task_runs(data, task)
    algos = sorted({run["algo"] for run in runs})
    collector = algos[0] if len(algos) == 1 else "mixed"
    return DatasetName(task=task, collector=collector, cost_limit=float(data["cost_limit"]),
                       version=_task_version(data, task), variant=preset)


def _task_version(data: dict[str, Any], task: str) -> int:
    """The preset's data version, or the task's own where its data changed since (e.g. a task fix)."""
    return int(data["tasks"].get(task, {}).get("version", data["version"]))


def resolve(target: str, preset: str | None = None) -> Recipe:
    """The recipe of a dataset name (``mosdb/2x4Ant/mappo-lag-25-lite-v0``) or a task (``2x4Ant``).

    A task takes ``preset`` (default ``lite``); a name carries its preset as its variant, and a
    different ``preset`` is an error.
    """
    if target.startswith("mosdb/"):
        try:
            name = DatasetName.parse(target)
        except InvalidNameError as exc:
            raise RecipeError(str(exc)) from None
        if name.variant not in PRESETS:
            raise RecipeError(f"{target}: no recipe builds it; buildable names end in "
                              f"-{'/-'.join(PRESETS)}-v<version>, e.g. {dataset_name('2x4Ant', 'lite')}")
        if preset is not None and preset != name.variant:
            raise RecipeError(f"{target} is a {name.variant} dataset, but --preset {preset} was given")
        preset, task = name.variant, name.task
        expected = dataset_name(task, preset) if task in load_preset(preset)["tasks"] else None
        if expected is not None and expected != name:
            raise RecipeError(f"{target}: the {preset} recipe of {task} builds {expected}")
    else:
        preset = preset or "lite"
        try:
            task = get_task(target).name
        except KeyError as exc:
            raise RecipeError(str(exc)) from None
    data = load_preset(preset)
    runs = tuple(_run_spec(task, raw, int(data["seed"])) for raw in _task_runs(data, task))
    recipe = Recipe(name=dataset_name(task, preset), task=task, preset=preset, runs=runs,
                    filter=dict(data["filter"]), about=data.get("about", ""),
                    raw={"preset": preset, "version": _task_version(data, task), "cost_limit": data["cost_limit"],
                         "filter": data["filter"], "runs": [_run_dict(r) for r in runs]})
    _check(recipe)
    return recipe


def _task_runs(data: dict[str, Any], task: str) -> list[dict[str, Any]]:
    tasks = data["tasks"]
    if task not in tasks:
        raise RecipeError(f"the {data['preset']} preset has no recipe for {task!r}; it has {', '.join(tasks)}")
    entry = tasks[task]
    template = data["templates"][entry["template"]]
    overrides = entry.get("runs", {})
    ids = {run["id"] for run in template["runs"]}
    unknown = sorted(set(overrides) - ids)
    if unknown:
        raise RecipeError(f"{task}: overrides for unknown runs {unknown}; runs are {sorted(ids)}")
    defaults = template.get("run_defaults", {})
    runs = [{**defaults, **run, **overrides.get(run["id"], {})} for run in template["runs"]]
    return runs + [{**defaults, **run} for run in entry.get("extra_runs", [])]


def _run_spec(task: str, raw: dict[str, Any], seed: int) -> RunSpec:
    unknown = sorted(set(raw) - _RUN_KEYS)
    if unknown:
        raise RecipeError(f"{task}: run {raw.get('id')!r} has unknown keys {unknown}; valid: {sorted(_RUN_KEYS)}")
    return RunSpec(id=str(raw["id"]), algo=str(raw["algo"]), cost_limit=float(raw["cost_limit"]),
                   steps=int(raw["steps"]), snapshot_every=int(raw.get("snapshot_every", 10)),
                   eval_episodes=int(raw.get("eval_episodes", 4)), num_envs=int(raw.get("num_envs", 10)),
                   rollout_length=int(raw.get("rollout_length", 1000)), seed=int(raw.get("seed", seed)),
                   fork=raw.get("fork"))


def _run_dict(run: RunSpec) -> dict[str, Any]:
    return {k: v for k, v in run.__dict__.items() if v is not None}


def _check(recipe: Recipe) -> None:
    ids = [run.id for run in recipe.runs]
    if len(set(ids)) != len(ids):
        raise RecipeError(f"{recipe.task}: run ids repeat: {ids}")
    for run in recipe.runs:
        if run.steps < 1 or run.snapshot_every < 1 or run.num_envs < 1 or run.rollout_length < 1:
            raise RecipeError(f"{recipe.task}/{run.id}: steps, snapshot_every, num_envs and rollout_length must be >= 1")
        if run.fork is not None:
            if run.fork not in ids:
                raise RecipeError(f"{recipe.task}/{run.id}: forks from unknown run {run.fork!r}")
            parent = recipe.run(run.fork)
            if parent.algo != run.algo:
                raise RecipeError(f"{recipe.task}/{run.id}: a fork keeps its parent's algorithm ({parent.algo})")
            if recipe.fork_iteration(run) % run.snapshot_every:
                raise RecipeError(f"{recipe.task}/{run.id}: snapshot_every must divide the fork point "
                                  f"({recipe.fork_iteration(run)} iterations)")


def run_folder(recipe: Recipe, run: RunSpec) -> PurePosixPath:
    """A run's folder relative to the build root: ``<preset>/<task>/<run id>/seed<seed>`` for data
    version 0, ``<preset>/<task>/v<version>/<run id>/seed<seed>`` after (older runs stay reusable)."""
    version = recipe.name.version
    task = PurePosixPath(recipe.preset, recipe.task) / (f"v{version}" if version else "")
    return task / run.id / f"seed{run.seed}"
