"""``mosdb bench`` and ``mosdb report``: the benchmark grid and the tables made from its raw logs."""

from __future__ import annotations

import math
from pathlib import Path

import click

from mosdb.cli.lists import comma_list, split_commas


@click.command()
@click.option("--algo", "algos", required=True,
              help="Algorithm(s), comma-separated: bc-all, bc-safe, bcq-lag, bear-lag, cpq, coptidice, cdt, mosdt, "
                   "and MOSDT's variants mosdt:no-psd, mosdt:partial-ps, mosdt:no-ps, mosdt:no-se, mosdt:no-cbe, "
                   "mosdt:kd, mosdt:detach, mosdt:no-asd, mosdt:no-fsd, mosdt:srsd, mosdt:no-psfp, mosdt:no-pst, "
                   "mosdt:no-pse, mosdt:local.")
@click.option("--task", "tasks", required=True, help="Task(s), comma-separated.")
@click.option("--dataset", required=True,
              help="Shard file, folder of shards, or dataset name; {task} is replaced by each task.")
@click.option("--seeds", "--seed", "seeds", default="0,1,2", help="Training seeds, comma-separated.")
@click.option("--steps", "--update-steps", "steps", type=int, default=100_000,
              help="Update (gradient) steps per cell; collect's --steps counts environment steps.")
@click.option("--eval-every", type=int, default=2500, help="Steps between evaluations.")
@click.option("--eval-episodes", type=int, default=10, help="Episodes per evaluation.")
@click.option("--cost-limit", default="25", show_default=True,
              help="Cost threshold(s), comma-separated as in collect; several run one benchmark per limit, "
                   "each in OUT/limit-<d>/.")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Run folder [default: $MOSDB_HOME/bench].")
@click.option("--workers", type=int, default=1, help="Cells run at once (local process pool).")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", help="Where cells run.")
@click.option("--ray-address", default=None, help="Ray cluster address.")
@click.option("--torch-threads", type=int, default=1, help="torch threads per cell.")
@click.option("--num-cpus", type=float, default=None, help="CPUs each cell asks of Ray [default: --torch-threads].")
@click.option("--num-gpus", type=float, default=0.0, show_default=True,
              help="GPUs each cell asks of Ray; a fraction (0.25) lets several cells share one GPU.")
@click.option("--device", default="auto", show_default=True,
              help="Where cells train and act: auto (CUDA when visible), cpu, cuda or cuda:N.")
@click.option("--bf16", is_flag=True, help="Train under bfloat16 autocast (losses within 2% of fp32 in tests).")
@click.option("--set", "overrides", multiple=True, metavar="[ALGO.]FIELD=VALUE",
              help="Override an algorithm-config field, e.g. --set batch_size=512 (every algorithm with that "
                   "field) or --set cdt.embedding_dim=64 (repeatable; part of each cell's identity).")
@click.option("--retries", type=int, default=1, show_default=True,
              help="Reruns of a failed cell (from its last checkpoint) before it is recorded as failed.")
@click.option("--force", is_flag=True,
              help="Start over every cell whose saved config differs (a rerun with other options is refused otherwise).")
@click.option("--dry-run", is_flag=True,
              help="Print the grid, what each cell still has to do and the CPU-hours it needs (from measured "
                   "step times); run nothing.")
@click.option("--report/--no-report", "make_report", default=True, help="Write the report when the grid ends.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@click.option("--json", "as_json", is_flag=True, help="Print the cell outcomes as JSON.")
def bench(algos, tasks, dataset, seeds, steps, eval_every, eval_episodes, cost_limit, out, workers, backend,
          ray_address, torch_threads, num_cpus, num_gpus, device, bf16, overrides, retries, force, dry_run,
          make_report, quiet, as_json) -> None:
    """Train and evaluate every (task, algorithm, seed) cell; rerunning resumes unfinished cells."""
    from benchmarks.runner import BenchConfig
    from mosdb.overrides import parse_pairs
    from mosdb.paths import mosdb_home

    try:
        override_map = parse_pairs(overrides)
    except ValueError as error:
        raise click.BadParameter(str(error), param_hint="--set") from None
    try:
        seed_list = [int(s) for s in split_commas(seeds)]
    except ValueError:
        raise click.BadParameter(f"seeds must be integers, got {seeds!r}", param_hint="--seeds") from None
    limits = comma_list(cost_limit, float, "--cost-limit")
    if len(set(limits)) != len(limits):
        raise click.BadParameter(f"a cost limit is given twice in {cost_limit!r}", param_hint="--cost-limit")
    bad = [limit for limit in limits if not (math.isfinite(limit) and limit > 0)]
    if bad:
        raise click.BadParameter(f"cost limits must be positive numbers, got {bad[0]:g}", param_hint="--cost-limit")
    base = Path(out or mosdb_home() / "bench")
    outcomes = []
    for limit in limits:
        config = BenchConfig(algos=split_commas(algos), tasks=split_commas(tasks), dataset=dataset, seeds=seed_list, steps=steps,
                             eval_every=eval_every, eval_episodes=eval_episodes, cost_limit=limit,
                             out=str(base if len(limits) == 1 else base / f"limit-{limit:g}"), workers=workers,
                             backend=backend, ray_address=ray_address, torch_threads=torch_threads,
                             num_cpus=float(torch_threads if num_cpus is None else num_cpus), num_gpus=num_gpus,
                             device=device, bf16=bf16, overrides=override_map, retries=retries,
                             progress=not quiet and not as_json, force=force)
        if len(limits) > 1 and not as_json:
            click.echo(f"== cost limit {limit:g}: {config.out}")
        if dry_run:
            _dry_run(config, as_json)
        else:
            outcomes += _run(config, make_report, as_json)
    if as_json and not dry_run:
        from benchmarks.runner import outcomes_json

        click.echo(outcomes_json(outcomes))
    failed = [o for o in outcomes if o.status == "failed"]
    if failed:
        raise click.ClickException(f"{len(failed)} of {len(outcomes)} cells failed; see error.txt in each")


def _run(config, make_report: bool, as_json: bool) -> list:
    """One grid (one cost limit): its cells' outcomes, echoed unless ``as_json``, then its report."""
    from benchmarks.runner import run_bench
    from mosdb.envs.registry import UnknownTaskError

    try:
        outcomes = run_bench(config)
    except (ValueError, UnknownTaskError, RuntimeError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from None
    if not as_json:
        for outcome in outcomes:
            click.echo(f"{outcome.status:>9}  {outcome.label}  {outcome.message}")
    if make_report and any(o.status != "failed" for o in outcomes):
        from benchmarks.report import write_report

        try:
            written = write_report(Path(config.out))
        except (ValueError, FileNotFoundError) as error:
            raise click.ClickException(f"the cells ran, but the report failed: {error}") from None
        if not as_json:
            click.echo(f"report: {written[0].parent}")
    return outcomes


def _dry_run(config, as_json: bool) -> None:
    import json

    from benchmarks.estimate import format_plan, plan
    from benchmarks.integrity import check_options
    from mosdb.envs import get_task
    from mosdb.envs.registry import UnknownTaskError

    try:
        check_options(config.steps, config.eval_every, config.eval_episodes, config.cost_limit, config.seeds,
                      config.workers, config.torch_threads, config.num_cpus, config.num_gpus, config.retries)
        config.tasks = [get_task(task).name for task in config.tasks]
        result = plan(config)
    except (ValueError, UnknownTaskError) as error:
        raise click.ClickException(str(error)) from None
    click.echo(json.dumps(result, indent=2) if as_json else format_plan(result, config.num_gpus))


@click.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--format", "formats", default="md,csv,tex", help="Comma-separated: md, csv, tex.")
@click.option("--out", type=click.Path(path_type=Path), default=None, help="Output folder [default: RUN_DIR/report].")
@click.option("--no-plots", is_flag=True, help="Skip the training-curve PNGs.")
def report(run_dir: Path, formats: str, out: Path | None, no_plots: bool) -> None:
    """Regenerate tables (markdown, CSV, LaTeX) and curve plots from RUN_DIR's raw logs."""
    from benchmarks.report import write_report

    try:
        written = write_report(run_dir, out, tuple(split_commas(formats)), plots=not no_plots)
    except (ValueError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from None
    click.echo(f"wrote {len(written)} files to {written[0].parent}")
