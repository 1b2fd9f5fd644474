"""``mosdb build``: collect a recipe's runs, curate them, and publish the dataset with its card.

Layout under ``MOSDB_HOME``::

    build/<preset>/<task>/<run id>/seed<s>/       collection runs (see collectors.runner)
    datasets/<dataset name>/shard-000.h5           the curated dataset (mirror layout)
    datasets/<dataset name>/card.json, card.md     the dataset card, scatter.png, costs.png
    datasets/manifest.json                         the manifest of every dataset there (a mirror root)

Every stage resumes: finished runs are reused, and a dataset whose card exists is rebuilt only from
the runs (the filter and card are cheap). ``--dry-run`` prints the runs and their estimated CPU time.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from mosdb.builder.collect import TIME_FILE, phase_jobs, run_phases
from mosdb.builder.quality import format_quality, quality
from mosdb.builder.recipe import Recipe, run_folder
from mosdb.paths import mosdb_home

SHARD_NAME = "shard-000.h5"
REFERENCE_EPISODES = 10
REFERENCE_SEED = 0
RATES_FILE = Path(__file__).parent / "recipes" / "rates.json"
# Used for --dry-run only where no build has measured a task yet (issue 12's collector figures).
_FALLBACK_RATE = 1000.0


def build_root() -> Path:
    return mosdb_home() / "build"


def datasets_root() -> Path:
    return mosdb_home() / "datasets"


def dataset_dir(recipe: Recipe) -> Path:
    return datasets_root() / str(recipe.name)


def measured_rates() -> dict[str, float]:
    """Env steps per CPU-second per task, measured by earlier builds (``recipes/rates.json``)."""
    return json.loads(RATES_FILE.read_text())["steps_per_cpu_s"] if RATES_FILE.exists() else {}


def estimate(recipe: Recipe) -> dict[str, Any]:
    """Runs of a recipe with their steps and estimated CPU seconds (eval episodes included)."""
    rate = measured_rates().get(recipe.task)
    runs = []
    for run in recipe.runs:
        snapshots = run.iterations // run.snapshot_every
        steps = run.iterations * run.num_envs * run.rollout_length + snapshots * run.eval_episodes * 1000
        runs.append({"id": run.id, "algo": run.algo, "cost_limit": run.cost_limit, "steps": run.steps,
                     "fork": run.fork, "cpu_s": steps / (rate or _FALLBACK_RATE)})
    return {"name": str(recipe.name), "task": recipe.task, "runs": runs, "measured_rate": rate,
            "cpu_s": sum(r["cpu_s"] for r in runs)}


def collect(recipes: list[Recipe], workers: int = 1, backend: str = "local", ray_address: str | None = None,
            echo=print) -> None:
    run_phases(phase_jobs(recipes, build_root()), workers=workers, backend=backend, ray_address=ray_address,
               echo=echo)


def _run_shards(recipe: Recipe) -> tuple[list[Path], list[str]]:
    """Every raw shard of the recipe's runs, and the run label of each (``<id>``)."""
    paths, labels = [], []
    for run in recipe.runs:
        folder = build_root() / run_folder(recipe, run)
        shards = sorted((folder / "shards").glob("*.h5"))
        if not shards:
            raise FileNotFoundError(f"{folder} has no shards: collect first (mosdb build {recipe.name})")
        paths += shards
        labels += [run.id] * len(shards)
    return paths, labels


def _episode_runs(dataset, shard_labels: list[str]) -> list[str]:
    return [shard_labels[k] for k in dataset.table.shard]


def _run_times(recipe: Recipe) -> dict[str, dict[str, float]]:
    out = {}
    for run in recipe.runs:
        path = build_root() / run_folder(recipe, run) / TIME_FILE
        out[run.id] = json.loads(path.read_text()) if path.exists() else {"wall_s": None, "cpu_s": None}
    return out


def curate(recipe: Recipe, command: str, echo=print) -> dict[str, Any]:
    """Filter the recipe's raw shards into the dataset folder and write its card; returns the card."""
    from mosdb.data import open_dataset
    from mosdb.data.schema import library_versions
    from mosdb.data.summary import dataset_info
    from mosdb.filter import FilterConfig, filter_shards, sha256_file
    from mosdb.offline.reference import evaluate_references

    wall, cpu = time.perf_counter(), time.process_time()
    paths, labels = _run_shards(recipe)
    raw = open_dataset(paths)
    out_dir = dataset_dir(recipe)
    out_dir.mkdir(parents=True, exist_ok=True)
    shard = out_dir / SHARD_NAME
    settings = dict(recipe.filter)
    seed = int(settings.pop("seed", 0))
    if shard.exists():
        shard.unlink()  # rebuilt from the runs every time: the filter is deterministic and cheap
    result = filter_shards(paths, shard, FilterConfig(**settings), seed=seed, cost_limit=recipe.name.cost_limit)
    curated = open_dataset([shard])
    limit = recipe.name.cost_limit
    references = evaluate_references(recipe.task, REFERENCE_EPISODES, REFERENCE_SEED)
    raw_quality = quality(raw, limit, duplicates=result.report.num_duplicates)
    curated_quality = quality(curated, limit, references)
    raw_runs = _episode_runs(raw, labels)
    curated_runs = [raw_runs[k] for k in _raw_indices(raw, curated)]
    from mosdb.builder.plots import cost_histogram, scatter_by_run

    scatter_by_run(raw.episode_cost_returns(), raw.episode_returns(), raw_runs, limit,
                   f"{recipe.task} raw: {len(raw)} episodes", out_dir / "scatter_raw.png")
    scatter_by_run(curated.episode_cost_returns(), curated.episode_returns(), curated_runs, limit,
                   f"{recipe.name}: {len(curated)} episodes", out_dir / "scatter.png")
    cost_histogram(raw.episode_cost_returns(), curated.episode_cost_returns(), limit,
                   f"{recipe.name}: episode costs", out_dir / "costs.png")
    info = dataset_info(curated)
    info["paths"] = [f"$MOSDB_HOME/datasets/{recipe.name}/{SHARD_NAME}"]
    times = _run_times(recipe)
    card = {
        "name": str(recipe.name), "task": recipe.task, "preset": recipe.preset, "about": recipe.about,
        "command": command, "rebuild": f"mosdb build {recipe.name}",
        "recipe": recipe.raw,
        "runs": [{"id": r.id, "algo": r.algo, "cost_limit": r.cost_limit, "steps": r.steps, "fork": r.fork,
                  **times[r.id], "raw_episodes": int(sum(1 for x in raw_runs if x == r.id)),
                  "curated_episodes": int(sum(1 for x in curated_runs if x == r.id))} for r in recipe.runs],
        "collect_cpu_s": _total(times, "cpu_s"), "collect_wall_s": _total(times, "wall_s"),
        "filter": result.report.to_dict() | {"seed": seed},
        "quality": curated_quality, "raw_quality": raw_quality,
        "shards": {SHARD_NAME: sha256_file(shard)},
        "raw_shards": len(paths),
        "info": info,
        "library_versions": library_versions(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
        "learning_curves": _curves(recipe),
    }
    card["curate_wall_s"] = time.perf_counter() - wall
    card["curate_cpu_s"] = time.process_time() - cpu
    _write_json(out_dir / "card.json", card)
    (out_dir / "card.md").write_text(card_markdown(card))
    echo(f"{recipe.name}: kept {result.report.num_kept} of {len(raw)} raw episodes "
         f"({result.report.num_duplicates} duplicates) -> {out_dir}")
    for line in format_quality(curated_quality):
        echo(f"  {line}")
    return card


def _raw_indices(raw, curated) -> list[int]:
    """Dataset index in ``raw`` of every curated episode (curated episodes record source shard and index)."""
    starts = np.concatenate([[0], np.cumsum(np.bincount(raw.table.shard, minlength=len(raw.paths)))])
    return [int(starts[ep.source_shard] + ep.source_episode) for ep in curated.episodes()]


def _total(times: dict[str, dict[str, float]], key: str) -> float | None:
    values = [t[key] for t in times.values()]
    return None if any(v is None for v in values) else float(sum(values))


def _curves(recipe: Recipe) -> dict[str, list[dict[str, float]]]:
    """Per run, the progress log's iteration, steps, training and evaluation return and cost."""
    import csv

    out = {}
    for run in recipe.runs:
        path = build_root() / run_folder(recipe, run) / "progress.csv"
        if not path.exists():
            continue
        with path.open() as f:
            out[run.id] = [{k: float(row[k]) for k in ("iteration", "steps", "ep_return", "ep_cost", "eval_return",
                                                         "eval_cost") if k in row} for row in csv.DictReader(f)]
    return out


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_plain) + "\n")
    os.replace(tmp, path)


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-ready: {type(value).__name__}")


def card_markdown(card: dict[str, Any]) -> str:
    """The card as a page a person reads (the JSON beside it holds everything)."""
    q = card["quality"]
    lines = [f"# {card['name']}", "", card["about"], "",
             f"Rebuild: `{card['rebuild']}` (this card was made by `{card['command']}`).", "",
             "## Quality (curated dataset)", ""]
    lines += [f"- {line}" for line in format_quality(q)]
    lines += ["", "## Runs", "", "| run | algo | limit | steps | fork of | raw episodes | curated | CPU s | wall s |",
              "|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
    for r in card["runs"]:
        lines.append(f"| {r['id']} | {r['algo']} | {r['cost_limit']:g} | {r['steps']} | {r['fork'] or '-'} | "
                     f"{r['raw_episodes']} | {r['curated_episodes']} | {fmt(r['cpu_s'])} | {fmt(r['wall_s'])} |")
    f = card["filter"]
    lines += ["", f"Collection: {fmt(card['collect_cpu_s'])} CPU-s, {fmt(card['collect_wall_s'])} s wall "
              f"(sum over runs; machine: {card['machine']['cpus']} CPUs, {card['machine']['platform']}).", "",
              "## Curation", "",
              f"Density filter {f['config']['cost_bins']}x{f['config']['reward_bins']} "
              f"(max {f['config']['max_per_bin']} per cell, cells with <= {f['config']['min_per_bin']} dropped, "
              f"seed {f['seed']}): kept {f['num_kept']} of {f['num_input']} unique raw episodes; "
              f"{f['num_duplicates']} exact duplicates removed.", "",
              "![curated](scatter.png)", "", "![raw](scatter_raw.png)", "", "![costs](costs.png)", "",
              "## Files", ""]
    lines += [f"- `{name}` sha256 `{digest}`" for name, digest in card["shards"].items()]
    versions = ", ".join(f"{k} {v}" for k, v in sorted(card["library_versions"].items()))
    lines += ["", f"Libraries: {versions}.", ""]
    return "\n".join(lines)


def write_manifest() -> Path:
    """(Re)write ``datasets/manifest.json`` over every dataset folder there (a mirror root)."""
    from mosdb.manifest import MANIFEST_NAME, build_manifest

    root = datasets_root()
    manifest = build_manifest(root).manifest
    path = root / MANIFEST_NAME
    manifest.write(path)
    return path


def export_card(recipe: Recipe, card_dir: Path) -> Path:
    """Copy a built dataset's card, figures and the runs' progress logs to ``card_dir/<task>/`` (for git)."""
    src = dataset_dir(recipe)
    dst = Path(card_dir) / recipe.task
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("card.json", "card.md", "scatter.png", "scatter_raw.png", "costs.png"):
        shutil.copy2(src / name, dst / name)
    for run in recipe.runs:
        progress = build_root() / run_folder(recipe, run) / "progress.csv"
        if progress.exists():
            (dst / "runs").mkdir(exist_ok=True)
            shutil.copy2(progress, dst / "runs" / f"{run.id}.progress.csv")
    return dst


def build_hint(text: str) -> str | None:
    """For a dataset name some recipe builds: the command that builds it here and its estimated time."""
    from mosdb.builder.recipe import RecipeError, resolve

    if not str(text).startswith("mosdb/"):
        return None
    try:
        recipe = resolve(str(text))
    except RecipeError:
        return None
    plan = estimate(recipe)
    basis = "measured rates" if plan["measured_rate"] else "an assumed 1000 steps per CPU-second"
    return (f"{recipe.name} can be built here: mosdb build {recipe.name} "
            f"(about {plan['cpu_s'] / 3600:.1f} CPU-hours from {basis}; --workers 2 runs two collections at once)")
