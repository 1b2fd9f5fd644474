"""``mosdb bench --dry-run``: the grid, what each cell still has to do, and the CPU-hours it needs.

Times come from measurements, not guesses: every committed finished cell under
``benchmarks/results/`` records its training ms per update step and its evaluation seconds
(``done.json``), on the machine that ran it (the 2-core development machine, 1 torch thread).
A cell's estimate is its remaining steps times the algorithm's median ms per step, plus its
remaining evaluation episodes times the median seconds per episode of that algorithm on that task
(on any task where that one was never measured).
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from pathlib import Path

from benchmarks.algorithms import SEQUENCE_MODELS, parse_algorithm

MEASUREMENTS = Path(__file__).parent / "results"


@dataclass
class StepTimes:
    """Medians of the committed measurements."""

    train_ms: dict[str, float]
    """Per algorithm (base name): ms per update step."""
    eval_s: dict[tuple[str, str], float]
    """Per (task, algorithm): seconds per evaluation episode."""
    cells: int
    """How many finished cells they come from."""

    def train_ms_per_step(self, algo: str) -> float | None:
        return self.train_ms.get(algo)

    def eval_s_per_episode(self, task: str, algo: str) -> float | None:
        if (task, algo) in self.eval_s:
            return self.eval_s[(task, algo)]
        same_algo = [v for (_, a), v in self.eval_s.items() if a == algo]
        return statistics.median(same_algo) if same_algo else None


def _targets(algo: str) -> int:
    return 2 if algo in SEQUENCE_MODELS else 1


def measured_step_times(root: Path = MEASUREMENTS) -> StepTimes:
    train: dict[str, list[float]] = {}
    evals: dict[tuple[str, str], list[float]] = {}
    cells = 0
    for done_path in sorted(root.glob("**/done.json")):
        cell_path = done_path.with_name("cell.json")
        if not cell_path.exists():
            continue
        done, cell = json.loads(done_path.read_text()), json.loads(cell_path.read_text())
        algo = cell["algo"].partition(":")[0]
        cells += 1
        train.setdefault(algo, []).append(float(done["train_ms_per_step"]))
        evaluations = -(-int(cell["steps"]) // int(cell["eval_every"]))
        episodes = evaluations * _targets(algo) * int(cell["eval_episodes"])
        evals.setdefault((cell["task"], algo), []).append(float(done["eval_seconds"]) / max(episodes, 1))
    return StepTimes({k: statistics.median(v) for k, v in train.items()},
                     {k: statistics.median(v) for k, v in evals.items()}, cells)


def _done_step(folder: Path) -> int:
    """Steps a cell has already trained: all if finished, else its newest checkpoint's, else 0."""
    if (folder / "done.json").exists():
        return int(json.loads((folder / "done.json").read_text())["steps"])
    pointer = folder / "latest"
    if pointer.exists():
        name = pointer.read_text().strip()  # checkpoint_<step>.pt
        digits = "".join(ch for ch in name if ch.isdigit())
        return int(digits) if digits else 0
    return 0


def plan(config, times: StepTimes | None = None) -> dict:
    """Per cell: status, steps left and estimated CPU seconds; totals. ``config``: a BenchConfig."""
    times = times or measured_step_times()
    rows, total, unknown = [], 0.0, []
    for cell in config.cells():
        algo = parse_algorithm(cell.algo).base
        folder = cell.folder(Path(config.out))
        done = min(_done_step(folder), config.steps)
        left = config.steps - done
        evals_left = len([s for s in range(config.eval_every, config.steps + 1, config.eval_every) if s > done])
        if config.steps % config.eval_every and left:
            evals_left += 1  # the last step is always evaluated
        train_ms, eval_s = times.train_ms_per_step(algo), times.eval_s_per_episode(cell.task, algo)
        if train_ms is None or eval_s is None:
            unknown.append(cell.algo)
            seconds = None
        else:
            seconds = left * train_ms / 1000 + evals_left * _targets(algo) * config.eval_episodes * eval_s
            total += seconds
        status = "done" if left == 0 else ("resume" if done else "new")
        rows.append({"cell": cell.label, "status": status, "steps_done": done, "steps_left": left,
                     "cpu_s": None if seconds is None else round(seconds, 3)})
    return {"cells": rows, "cpu_hours": round(total / 3600, 2), "workers": config.workers,
            "unmeasured": sorted(set(unknown)), "measured_cells": times.cells}


def format_plan(result: dict, num_gpus: float = 0.0) -> str:
    lines = [f"{'cell':<40}{'status':<8}{'steps left':>11}{'est. CPU-min':>14}"]
    for row in result["cells"]:
        minutes = "?" if row["cpu_s"] is None else f"{row['cpu_s'] / 60:.1f}"
        lines.append(f"{row['cell']:<40}{row['status']:<8}{row['steps_left']:>11,}{minutes:>14}")
    hours, workers = result["cpu_hours"], max(result["workers"], 1)
    lines.append(f"total ~{hours:.2f} CPU-hours (~{hours / workers:.2f} h wall on {workers} worker(s)), from "
                 f"{result['measured_cells']} measured cells (benchmarks/results/**/done.json: 2-core machine, "
                 "1 torch thread)")
    if result["unmeasured"]:
        lines.append(f"no measurement yet for {', '.join(result['unmeasured'])}: not in the total")
    if num_gpus:
        lines.append("no GPU step time has been measured (python -m benchmarks.perf.gpu_perf): GPU-hours unknown")
    return "\n".join(lines)
