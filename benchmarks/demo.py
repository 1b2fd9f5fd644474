"""``make demo``: the whole pipeline on a small 2x1Swimmer budget, from nothing to a report.

1. collect: MAPPO-Lagrangian at cost limits 25 and 5 (a few iterations each), every episode recorded;
2. filter: DSRL's density filter over the pooled episodes;
3. bench: MOSDT, CDT and BC-All train briefly on the curated shard and are evaluated;
4. report: tables and curves, plus the dataset's return-cost scatter.

Everything goes under ``$MOSDB_HOME/demo`` (default ``~/.mosdb/demo``); a rerun reuses what is
finished. About 5-10 minutes on 2 CPU cores. The budget is a demo's, far below the paper's.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

from mosdb.paths import mosdb_home


@dataclass
class DemoConfig:
    """The demo's budget (small on purpose)."""

    task: str = "2x1Swimmer"
    """The task of the demo."""
    cost_limits: tuple[float, ...] = (25.0, 5.0)
    """Collection runs, one per cost limit."""
    collect_steps: int = 30_000
    """Environment steps per collection run."""
    algos: tuple[str, ...] = ("mosdt", "cdt", "bc-all")
    """Offline algorithms benchmarked."""
    bench_steps: int = 500
    """Update steps per algorithm (paper: 100,000)."""
    eval_every: int = 250
    """Steps between evaluations."""
    eval_episodes: int = 2
    """Episodes per evaluation (paper: 10)."""
    seed: int = 0
    """Seed of collection, filter and training."""


def _banner(text: str) -> None:
    print(f"\n=== {text} ===", flush=True)


def run_demo(config: DemoConfig, root: Path) -> Path:
    """Run the demo under ``root``; returns the report folder."""
    from benchmarks.report import write_report
    from benchmarks.runner import BenchConfig, run_bench
    from collectors.sweep import expand, run_jobs
    from mosdb.data import open_dataset
    from mosdb.data.summary import dataset_info, plot_returns
    from mosdb.filter import filter_shards

    began = time.perf_counter()
    _banner(f"1/4 collect: MAPPO-L on {config.task} at cost limits {', '.join(f'{c:g}' for c in config.cost_limits)}")
    jobs = expand([config.task], ["mappo-lag"], list(config.cost_limits), [config.seed], root / "collect",
                  resume=True, total_steps=config.collect_steps)
    run_jobs(jobs, workers=1, progress=True)
    shards = sorted((root / "collect").rglob("shards/*.h5"))

    _banner("2/4 filter: DSRL density filter over the pooled episodes")
    curated = root / f"{config.task}-demo.h5"
    if not curated.exists():
        result = filter_shards(shards, curated, seed=config.seed, cost_limit=max(config.cost_limits))
        print(f"kept {len(result.kept)} of {len(open_dataset(shards))} episodes -> {curated}")
    info = dataset_info(open_dataset(curated))
    print(f"curated: {info['episodes']} episodes, {info['steps']} steps")
    plot_returns(open_dataset(curated), root / "dataset_scatter.png", cost_limit=max(config.cost_limits))

    _banner(f"3/4 bench: {', '.join(config.algos)} for {config.bench_steps} steps each")
    bench = BenchConfig(algos=list(config.algos), tasks=[config.task], dataset=str(curated), seeds=[config.seed],
                        steps=config.bench_steps, eval_every=config.eval_every, eval_episodes=config.eval_episodes,
                        cost_limit=max(config.cost_limits), out=str(root / "bench"))
    for outcome in run_bench(bench):
        print(f"{outcome.status:>9}  {outcome.label}  {outcome.message}")

    _banner("4/4 report")
    written = write_report(root / "bench")
    report = written[0].parent
    print((report / "table1_best.md").read_text())
    print(f"report: {report}\ndataset scatter: {root / 'dataset_scatter.png'}")
    print(f"demo finished in {time.perf_counter() - began:.0f} s")
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=None, help="Output folder [default: $MOSDB_HOME/demo].")
    args = parser.parse_args(argv)
    run_demo(DemoConfig(), args.root or mosdb_home() / "demo")


if __name__ == "__main__":
    main()
