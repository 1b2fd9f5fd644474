"""The results of a run folder as one long numeric table (pandas): one row per evaluation.

Columns: task, dataset, dataset_sha256, algo, variant, seed, step, target, return, return_std, cost,
cost_std, normalized_return_dsrl ((R - R_min) / (R_max - R_min) over the dataset's episodes),
normalized_return_paper (R / the paper's Table 13 maximum),
normalized_cost (C / limit), episodes, wall_time_s. Reference policies appear as algo ``ref:zero`` /
``ref:random`` at step 0. ``mosdb report`` reads a run folder once into this table and makes every
table and plot from it (``benchmarks.report``), and writes it as ``report/results.csv``. Rows of one
checkpoint keep the order they were logged in (the selection rule breaks exact ties by it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.references import read_references
from benchmarks.results_io import find_cells, read_cell_record, read_eval_rows
from mosdb.envs import get_task

COLUMNS = ["task", "dataset", "dataset_sha256", "algo", "variant", "seed", "step", "target", "return",
           "return_std", "cost", "cost_std", "normalized_return_dsrl", "normalized_return_paper",
           "normalized_cost", "episodes", "wall_time_s"]


def _dsrl(value: float, value_range) -> float:
    if value_range is None or value_range[1] <= value_range[0]:
        return float("nan")
    return (value - value_range[0]) / (value_range[1] - value_range[0])


def long_table(run_dir: Path) -> pd.DataFrame:
    """Every evaluation row of every cell (and the reference policies) of ``run_dir``, numeric."""
    rows = []
    ranges: dict[str, list[float]] = {}
    limits: dict[str, float] = {}
    for folder in find_cells(run_dir):
        record = read_cell_record(folder)
        base, _, variant = record.algo.partition(":")
        sha = ",".join((record.config or {}).get("dataset_sha256", []))
        paper_max = get_task(record.task).max_return
        ranges.setdefault(record.task, record.dataset_return_range)
        limits.setdefault(record.task, record.cost_limit)
        for row in read_eval_rows(folder, strict=True):
            rows.append({"task": record.task, "dataset": record.dataset, "dataset_sha256": sha, "algo": base,
                         "variant": variant, "seed": record.seed, "step": row["step"], "target": row["target"],
                         "return": row["return_mean"], "return_std": row["return_std"], "cost": row["cost_mean"],
                         "cost_std": row["cost_std"],
                         "normalized_return_dsrl": _dsrl(row["return_mean"], record.dataset_return_range),
                         "normalized_return_paper": row["return_mean"] / paper_max,
                         "normalized_cost": row["cost_mean"] / record.cost_limit, "episodes": row["episodes"],
                         "wall_time_s": row["wall_time_s"]})
    for task, records in read_references(run_dir).items():
        for policy, rec in sorted(records.items()):
            limit = limits.get(task, float("nan"))
            rows.append({"task": task, "dataset": "", "dataset_sha256": "", "algo": f"ref:{policy}", "variant": "",
                         "seed": rec["seed"], "step": 0, "target": "", "return": rec["return_mean"],
                         "return_std": rec["return_std"], "cost": rec["cost_mean"], "cost_std": rec["cost_std"],
                         "normalized_return_dsrl": _dsrl(rec["return_mean"], ranges.get(task)),
                         "normalized_return_paper": rec["return_mean"] / get_task(task).max_return,
                         "normalized_cost": rec["cost_mean"] / limit, "episodes": rec["episodes"],
                         "wall_time_s": np.nan})
    frame = pd.DataFrame(rows, columns=COLUMNS)
    return frame.sort_values(["task", "algo", "variant", "seed", "step"], kind="stable", ignore_index=True)


def seed_rows(frame: pd.DataFrame, task: str, algo: str, seed: int) -> list[dict]:
    """One cell's evaluation rows from the long table, as :mod:`benchmarks.selection` reads them."""
    base, _, variant = algo.partition(":")
    cell = frame[(frame["task"] == task) & (frame["algo"] == base) & (frame["variant"] == variant)
                 & (frame["seed"] == seed)]
    return [{"step": int(r.step), "target": r.target, "return_mean": float(r["return"]),
             "return_std": float(r.return_std), "cost_mean": float(r.cost), "cost_std": float(r.cost_std),
             "normalized_return": float(r.normalized_return_paper), "normalized_cost": float(r.normalized_cost),
             "episodes": int(r.episodes), "wall_time_s": float(r.wall_time_s)} for _, r in cell.iterrows()]


def reference_rows(frame: pd.DataFrame) -> dict[str, dict[str, dict]]:
    """Per task, the reference policies' evaluations (``ref:<policy>`` rows of the long table)."""
    out: dict[str, dict[str, dict]] = {}
    for _, r in frame[frame["algo"].str.startswith("ref:")].iterrows():
        out.setdefault(r.task, {})[r.algo.split(":", 1)[1]] = {
            "return_mean": float(r["return"]), "return_std": float(r.return_std), "cost_mean": float(r.cost),
            "cost_std": float(r.cost_std), "episodes": int(r.episodes), "seed": int(r.seed)}
    return out
