"""The raw-log layout of a benchmark run, defined once: the runner writes it, the report reads it.

A run folder holds one folder per cell, ``<task>/<algo>/seed<k>/``, with

- ``cell.json``: what the cell is (task, algo, seed, dataset, cost limit, steps, parameter counts);
- ``eval_log.csv``: one row per (checkpoint step, return target) with the columns of
  :data:`EVAL_COLUMNS`, appended as training goes;
- ``train_log.csv``: the training loop's per-step log (losses, step time), written by the loop;
- ``done.json`` once the cell finished, or ``error.txt`` when it failed.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

EVAL_COLUMNS = ("step", "target", "return_mean", "return_std", "cost_mean", "cost_std",
                "normalized_return", "normalized_cost", "episodes", "wall_time_s")


@dataclass(frozen=True)
class Cell:
    """One (task, algorithm, seed) cell of a benchmark grid."""

    task: str
    algo: str
    seed: int

    def folder(self, run_dir: Path) -> Path:
        return Path(run_dir) / self.task / self.algo / f"seed{self.seed}"

    @property
    def label(self) -> str:
        return f"{self.task}/{self.algo}/seed{self.seed}"


@dataclass
class CellRecord:
    """The contents of ``cell.json``."""

    task: str
    algo: str
    seed: int
    dataset: str
    cost_limit: float
    steps: int
    eval_every: int
    eval_episodes: int
    params_total: int | None = None
    params_execution: int | None = None
    extra: dict = field(default_factory=dict)
    config: dict | None = None
    """What decides the cell's result (``BenchConfig.cell_config``), dataset sha256 included."""
    config_hash: str | None = None
    """sha256 of ``config``: a rerun with another hash is refused (``--force`` starts over)."""
    dataset_return_range: list[float] | None = None
    """[R_min, R_max]: the dataset's lowest and highest episode return (DSRL's normalized return)."""


def write_json_atomic(path: Path, payload: dict) -> None:
    """Write JSON to a temporary name, then rename, so a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def write_cell_record(folder: Path, record: CellRecord) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / "cell.json", asdict(record))


def read_cell_record(folder: Path) -> CellRecord:
    return CellRecord(**json.loads((folder / "cell.json").read_text()))


class BrokenLogError(ValueError):
    """An evaluation log with a torn or repeated row: the report refuses it rather than guess."""


def read_eval_rows(folder: Path, strict: bool = False) -> list[dict]:
    """Rows of ``eval_log.csv`` with numeric fields parsed; an absent log reads as no rows.

    ``strict`` (the report): a row that does not parse (torn by a kill mid-write, or by two writers)
    or a (step, target) that appears twice raises :class:`BrokenLogError` naming the file and line.
    Otherwise (resuming a cell) such rows are skipped: that checkpoint is evaluated again.
    """
    path = folder / "eval_log.csv"
    if not path.exists():
        return []
    rows, seen = [], {}
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        if strict and tuple(reader.fieldnames or ()) != EVAL_COLUMNS:
            raise BrokenLogError(f"{path}: header {reader.fieldnames} is not {list(EVAL_COLUMNS)}")
        for row in reader:
            line = reader.line_num
            try:
                if None in row or any(row.get(key) is None for key in EVAL_COLUMNS):
                    raise ValueError("wrong number of fields")
                parsed = {key: (row[key] if key == "target" else float(row[key])) for key in EVAL_COLUMNS}
            except (TypeError, ValueError) as error:
                if strict:
                    raise BrokenLogError(f"{path}, line {line}: a torn row ({error}); rerun the cell "
                                         "(mosdb bench resumes it) or delete the line") from None
                continue
            parsed["step"] = int(parsed["step"])
            parsed["episodes"] = int(parsed["episodes"])
            key = (parsed["step"], parsed["target"])
            if key in seen:
                if strict:
                    raise BrokenLogError(f"{path}, line {line}: step {key[0]} target {key[1]!r} was already "
                                         f"logged on line {seen[key]} (two writers?)")
                continue
            seen[key] = line
            rows.append(parsed)
    return rows


def append_eval_rows(folder: Path, rows: list[dict]) -> None:
    """Append whole rows to ``eval_log.csv`` (header written on first use) in one write, synced to disk."""
    import io
    import os

    path = folder / "eval_log.csv"
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=EVAL_COLUMNS)
    if not path.exists():
        writer.writeheader()
    for row in rows:
        writer.writerow({key: row[key] for key in EVAL_COLUMNS})
    # One O_APPEND write: a reader or a second writer never sees half a row from this one.
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, buffer.getvalue().encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def truncate_eval_rows(folder: Path, last_step: int) -> None:
    """Drop rows after ``last_step``: on resume, evaluations newer than the checkpoint are redone."""
    rows = [row for row in read_eval_rows(folder) if row["step"] <= last_step]
    path = folder / "eval_log.csv"
    if path.exists():
        path.unlink()
    if rows:
        append_eval_rows(folder, rows)


def find_cells(run_dir: Path) -> list[Path]:
    """Every cell folder (one holding ``cell.json``) under a run folder, sorted."""
    return sorted(path.parent for path in Path(run_dir).glob("*/*/seed*/cell.json"))
