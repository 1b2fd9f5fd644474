"""``mosdb bench``: train and evaluate every (task, algorithm, seed) cell of a grid.

Each cell trains with the shared offline loop, evaluates at every ``eval_every`` steps (all
episodes of a checkpoint in one vector env) and appends raw rows to its own ``eval_log.csv``. A
rerun skips finished cells and resumes unfinished ones from their last checkpoint. A failing cell
is retried ``retries`` times from its last checkpoint, then recorded as failed (``error.txt``, every
attempt's traceback) while the others go on. Cells run in this process, a local process pool or on
Ray (:mod:`mosdb.jobs`), where each asks for ``num_cpus`` CPUs and ``num_gpus`` (fractional) GPUs.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from benchmarks.results_io import (
    Cell,
    CellRecord,
    append_eval_rows,
    truncate_eval_rows,
    write_cell_record,
    write_json_atomic,
)

EVAL_SEED_OFFSET = 1_000_000
"""Evaluation reset seeds are drawn from (training seed + this), the same at every checkpoint."""


@dataclass
class BenchConfig:
    """One benchmark grid (the options of ``mosdb bench``)."""

    algos: list[str]
    """Algorithm names, e.g. ["mosdt", "cdt", "bc-all", "mosdt:no-cbe"]."""
    tasks: list[str]
    """Task short names."""
    dataset: str
    """A shard, a folder of shards or a dataset name; ``{task}`` is replaced per task."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Training seeds (paper: 3)."""
    steps: int = 100_000
    """Update steps per cell (paper: 1e5)."""
    eval_every: int = 2500
    """Steps between evaluations (paper: 40 checkpoints over 1e5 steps)."""
    eval_episodes: int = 10
    """Episodes per evaluation (paper: 10)."""
    cost_limit: float = 25.0
    """Cost threshold of training targets and of the safety criterion."""
    out: str = "runs/bench"
    """Run folder; cells go to OUT/<task>/<algo>/seed<k>/."""
    workers: int = 1
    """Cells run at once (local process pool)."""
    backend: str = "local"
    """``local`` or ``ray``."""
    ray_address: str | None = None
    """Ray cluster address (None: RAY_ADDRESS or a new local Ray)."""
    torch_threads: int = 1
    """torch threads per cell."""
    num_cpus: float = 1.0
    """CPUs a cell asks of Ray (match ``torch_threads``)."""
    num_gpus: float = 0.0
    """GPUs a cell asks of Ray; a fraction (0.25) lets several cells share one GPU."""
    retries: int = 1
    """Reruns of a failed cell (from its last checkpoint) before it is recorded as failed."""
    device: str = "auto"
    """``auto`` (CUDA when the cell's process sees it), ``cpu``, ``cuda`` or ``cuda:N``; resolved in each
    cell and recorded in its ``done.json``. Like ``torch_threads`` it is not part of a cell's identity."""
    bf16: bool = False
    """Train under bfloat16 autocast (part of a cell's identity when on)."""
    overrides: dict[str, str] = field(default_factory=dict)
    """``--set`` config overrides as given: ``FIELD`` applies to every algorithm whose config has it,
    ``ALGO.FIELD`` (``cdt.embedding_dim``) to that one only. Part of a cell's identity."""
    keep_checkpoints: int = 2
    """Newest checkpoints kept per cell (resume needs one)."""
    progress: bool = True
    """Show a progress bar per cell."""
    force: bool = False
    """Start over every cell whose saved config differs (else such a rerun is refused)."""
    dataset_sha256: dict[str, list[str]] = field(default_factory=dict)
    """Per task, the sha256 of every dataset shard (filled in by :func:`run_bench`, once per run)."""
    dataset_return_range: dict[str, list[float]] = field(default_factory=dict)
    """Per task, the dataset's lowest and highest episode return (DSRL's normalization; filled in)."""

    def cell_config(self, cell: Cell) -> dict:
        """Everything that decides a cell's result; its hash is the cell's identity on reruns."""
        config = {"task": cell.task, "algo": cell.algo, "seed": cell.seed, "dataset": self.dataset,
                  "dataset_sha256": self.dataset_sha256.get(cell.task, []), "cost_limit": float(self.cost_limit),
                  "steps": self.steps, "eval_every": self.eval_every, "eval_episodes": self.eval_episodes}
        if self.bf16:  # only when on, so that the hashes of fp32 cells made before the option stay valid
            config["bf16"] = True
        overrides = self.cell_overrides(cell.algo)
        if overrides:
            config["overrides"] = overrides
        return config

    def cell_overrides(self, algo: str) -> dict[str, str]:
        """The ``--set`` overrides (field -> text) that apply to one algorithm of the grid."""
        import dataclasses

        from benchmarks.algorithms import builder, parse_algorithm

        choice = parse_algorithm(algo)
        fields = {f.name for f in dataclasses.fields(builder(choice).config_class)}
        out = {}
        for key, text in self.overrides.items():
            target, _, name = key.rpartition(".")
            if target and target not in (choice.name, choice.base):
                continue
            if name in fields:
                out[name] = text
        return out

    def typed_overrides(self, algo: str) -> dict:
        """:meth:`cell_overrides` read as the algorithm config's field types (ValueError if one does not parse)."""
        from benchmarks.algorithms import builder, parse_algorithm
        from mosdb.overrides import coerce_field

        config_class = builder(parse_algorithm(algo)).config_class
        return {name: coerce_field(config_class, name, text) for name, text in self.cell_overrides(algo).items()}

    def cells(self) -> list[Cell]:
        return [Cell(task, algo, seed) for task in self.tasks for algo in self.algos for seed in self.seeds]


@dataclass
class CellOutcome:
    label: str
    status: str
    """``finished``, ``skipped`` (already finished) or ``failed``."""
    folder: str
    message: str = ""


def run_cell(job: tuple[Cell, BenchConfig]) -> CellOutcome:
    """Train and evaluate one cell; never raises (a failure is written to ``error.txt``)."""
    from benchmarks.integrity import BenchIntegrityError, check_cell, folder_lock

    cell, config = job
    folder = cell.folder(Path(config.out))
    try:
        with folder_lock(folder / "cell.lock", f"cell {cell.label}"):
            state = check_cell(folder, config.cell_config(cell), config.force)
            if state == "restart":
                _clear_cell(folder)
            if state == "same" and (folder / "done.json").exists():
                return CellOutcome(cell.label, "skipped", str(folder))
            (folder / "error.txt").unlink(missing_ok=True)
            attempts = config.retries + 1
            for attempt in range(1, attempts + 1):
                try:
                    _train_cell(cell, config, folder)
                    break
                except Exception as error:  # one cell's failure must not stop the grid
                    with open(folder / "error.txt", "a") as log:
                        log.write(f"attempt {attempt} of {attempts}:\n{traceback.format_exc()}\n")
                    if attempt == attempts:
                        return CellOutcome(cell.label, "failed", str(folder),
                                           f"{type(error).__name__}: {error} (after {attempts} attempts)")
    except BenchIntegrityError as error:
        return CellOutcome(cell.label, "failed", str(folder), str(error))
    return CellOutcome(cell.label, "finished", str(folder))


def _clear_cell(folder: Path) -> None:
    """Remove everything a cell wrote (``--force`` on a changed config), keeping its lock file."""
    import shutil

    for path in folder.iterdir():
        if path.name == "cell.lock":
            continue
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def _train_cell(cell: Cell, config: BenchConfig, folder: Path) -> None:
    import torch
    from tqdm import tqdm

    from benchmarks.algorithms import builder, count_params, evaluation_policies, make_config, parse_algorithm
    from benchmarks.datasets import resolve_dataset
    from mosdb.offline import evaluate, load_checkpoint, train
    from mosdb.offline.device import resolve_device

    torch.set_num_threads(config.torch_threads)
    device = resolve_device(config.device)
    choice = parse_algorithm(cell.algo)
    shards = resolve_dataset(config.dataset, cell.task)
    params = count_params(choice, cell.task)
    from benchmarks.integrity import config_hash

    cell_config = config.cell_config(cell)
    write_cell_record(folder, CellRecord(
        task=cell.task, algo=cell.algo, seed=cell.seed, dataset=config.dataset.replace("{task}", cell.task),
        cost_limit=config.cost_limit, steps=config.steps, eval_every=config.eval_every,
        eval_episodes=config.eval_episodes, params_total=params["total"], params_execution=params["execution"],
        config=cell_config, config_hash=config_hash(cell_config),
        dataset_return_range=config.dataset_return_range.get(cell.task)))
    checkpoint = _rewind_to_last_evaluation(folder)
    start = int(load_checkpoint(checkpoint)["step"]) if checkpoint is not None else 0
    truncate_eval_rows(folder, start)
    bar = tqdm(total=config.steps, initial=start, desc=cell.label, unit="step", disable=not config.progress,
               dynamic_ncols=True)
    eval_seconds = 0.0
    last_step = start

    def on_checkpoint(step: int, algo, _checkpoint) -> None:
        nonlocal eval_seconds, last_step
        began = time.perf_counter()
        rows = []
        for label, policy in evaluation_policies(choice, algo):
            result = evaluate(policy, cell.task, config.eval_episodes, seed=EVAL_SEED_OFFSET + cell.seed)
            summary = result.summary(config.cost_limit)
            rows.append({"step": step, "target": label, "return_mean": summary["return_mean"],
                         "return_std": summary["return_std"], "cost_mean": summary["cost_mean"],
                         "cost_std": summary["cost_std"], "normalized_return": summary["normalized_return_mean"],
                         "normalized_cost": summary["normalized_cost_mean"], "episodes": summary["episodes"],
                         "wall_time_s": round(time.perf_counter() - run_began, 3)})
        append_eval_rows(folder, rows)
        eval_seconds += time.perf_counter() - began
        bar.update(step - last_step)
        last_step = step
        best = max(rows, key=lambda r: r["return_mean"])
        bar.set_postfix(ret=f"{best['return_mean']:.1f}", cost=f"{best['cost_mean']:.1f}")

    run_began = time.perf_counter()
    algo_config = make_config(choice, cell.task, config.steps, cell.seed, config.cost_limit,
                              config.typed_overrides(cell.algo))
    try:
        result = train(builder(choice), algo_config, shards, cell.task, folder, steps=config.steps, seed=cell.seed,
                       eval_every=config.eval_every, callback=on_checkpoint, resume=checkpoint is not None,
                       keep_checkpoints=config.keep_checkpoints, device=str(device), bf16=config.bf16)
    finally:
        bar.close()
    trained = max(result.steps - result.start_step, 1)
    write_json_atomic(folder / "done.json", {
        "steps": result.steps,
        "train_ms_per_step": round(1000 * (result.seconds - eval_seconds) / trained, 3),
        "eval_seconds": round(eval_seconds, 1),
        "wall_seconds": round(time.perf_counter() - run_began, 1),
        "device": str(device),
        "bf16": config.bf16,
    })


def _rewind_to_last_evaluation(folder: Path) -> Path | None:
    """The checkpoint to resume from: the newest one whose evaluation was logged.

    A cell killed between writing a checkpoint and logging its evaluation would otherwise resume
    past that step and never evaluate it; going back one checkpoint redoes those steps exactly
    (the checkpoint carries the generators' states).
    """
    from benchmarks.results_io import read_eval_rows
    from mosdb.offline.loop import checkpoint_path

    pointer = folder / "latest"
    evaluated = [row["step"] for row in read_eval_rows(folder)]
    target = checkpoint_path(folder, max(evaluated)) if evaluated else None
    if target is None or not target.exists():
        pointer.unlink(missing_ok=True)  # nothing usable: start the cell afresh
        return None
    tmp = folder / "latest.tmp"
    tmp.write_text(target.name + "\n")
    tmp.replace(pointer)
    return target


def run_bench(config: BenchConfig) -> list[CellOutcome]:
    """Run every cell of the grid (finished cells are skipped); returns one outcome per cell."""
    from benchmarks.algorithms import parse_algorithm
    from benchmarks.datasets import resolve_dataset
    from benchmarks.integrity import check_cell, check_options, dataset_digest, folder_lock
    from benchmarks.references import ensure_references
    from mosdb.data import open_dataset
    from mosdb.envs import get_task
    from mosdb.jobs import JobResources, run_jobs
    from mosdb.offline.device import check_device_name, resolve_device

    check_options(config.steps, config.eval_every, config.eval_episodes, config.cost_limit, config.seeds,
                  config.workers, config.torch_threads, config.num_cpus, config.num_gpus, config.retries)
    for algo in config.algos:
        parse_algorithm(algo)  # fail before any work on a typo
    _check_overrides(config)
    if config.backend == "local":  # Ray cells resolve it where they run, which may see other GPUs
        resolve_device(config.device)
    else:
        check_device_name(config.device)
    config.tasks = [get_task(task).name for task in config.tasks]
    # The dataset of every task, checked and hashed once, before any cell starts.
    for task in config.tasks:
        shards = resolve_dataset(config.dataset, task)
        found = open_dataset(shards).metadata["task"]
        if found != task:
            raise ValueError(f"dataset {config.dataset!r} for task {task} holds {found} episodes")
        config.dataset_sha256[task] = dataset_digest(shards)
        returns = open_dataset(shards).episode_returns()
        config.dataset_return_range[task] = [float(returns.min()), float(returns.max())]
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out / "bench.lock", f"run folder {out}"):
        cells = config.cells()
        for cell in cells:  # refuse a changed config before any cell runs
            check_cell(cell.folder(out), config.cell_config(cell), config.force)
        _record_invocation(out / "bench.json", config)
        for task in config.tasks:  # the reference rows of the report, with the cells' own protocol
            ensure_references(out, task, config.eval_episodes, EVAL_SEED_OFFSET)
        jobs = [(cell, config) for cell in cells]
        resources = JobResources(num_cpus=config.num_cpus, num_gpus=config.num_gpus, max_retries=config.retries)
        return run_jobs(run_cell, jobs, workers=config.workers, backend=config.backend,
                        ray_address=config.ray_address, resources=resources, on_error=_crashed_cell)


def _check_overrides(config: BenchConfig) -> None:
    """Every ``--set`` must reach an algorithm of the grid and parse as its field's type."""
    for key, text in config.overrides.items():
        target, _, name = key.rpartition(".")
        if not any(name in config.cell_overrides(a) for a in config.algos):
            raise ValueError(f"--set {key}={text}: no algorithm of the grid ({', '.join(config.algos)}) has a "
                             f"config field {name!r}" + (f" (or {target!r} is not in the grid)" if target else ""))
    for algo in config.algos:
        config.typed_overrides(algo)


def _crashed_cell(job: tuple[Cell, BenchConfig], error: BaseException) -> CellOutcome:
    """The outcome of a cell whose worker process died (run_cell itself never raises)."""
    cell, config = job
    folder = cell.folder(Path(config.out))
    message = f"the cell's worker died: {type(error).__name__}: {error}"
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "error.txt", "a") as log:
        log.write(message + "\n")
    return CellOutcome(cell.label, "failed", str(folder), message)


def _record_invocation(path: Path, config: BenchConfig) -> None:
    """Append this invocation to ``bench.json`` (every invocation is kept, newest last)."""
    from datetime import datetime, timezone

    history = []
    if path.exists():
        saved = json.loads(path.read_text())
        history = saved.get("invocations", [saved])  # a pre-history file held one config
    history.append({"at": datetime.now(timezone.utc).isoformat(timespec="seconds"), **asdict(config)})
    write_json_atomic(path, {"invocations": history, "latest": asdict(config)})


def outcomes_json(outcomes: list[CellOutcome]) -> str:
    return json.dumps([asdict(o) for o in outcomes], indent=2)
