"""``mosdb collect``: train MAPPO-L / MACPO on tasks and record every episode into shards.

A thin layer over :mod:`collectors.sweep`; torch and the collectors are imported only when the
command runs, so ``mosdb --help`` stays fast.
"""

from __future__ import annotations

import json
import math

import click

from mosdb.cli.lists import comma_list


def _overrides(pairs: tuple[str, ...]) -> dict[str, str]:
    from mosdb.overrides import parse_pairs

    try:
        return parse_pairs(pairs)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--set") from None


@click.command()
@click.option("--task", required=True, help="Task short name or id; a comma-separated list sweeps.")
@click.option("--algo", default="mappo-lag", show_default=True,
              help="mappo-lag or macpo; a comma-separated list sweeps.")
@click.option("--cost-limit", default="25", show_default=True, help="Episode cost limit(s), e.g. 25,15,5.")
@click.option("--steps", "--env-steps", "steps", type=click.IntRange(min=1), default=200_000, show_default=True,
              help="Environment steps per run (bench's --steps counts update steps); the default is a small "
                   "collection, a few minutes on 2 cores.")
@click.option("--seed", "--seeds", "seed", default="0", show_default=True, help="Seed(s), e.g. 0,1,2.")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output folder (runs go to OUT/<task>/<algo>-<limit>/seed<seed>). [default: $MOSDB_HOME/collect]")
@click.option("--resume", is_flag=True, help="Continue each run from its last snapshot (finished runs are kept).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Local parallel runs (process pool).")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Run the jobs locally or on a Ray cluster (needs pip install 'mosdb[ray]').")
@click.option("--ray-address", default=None, help="Ray cluster address (default: RAY_ADDRESS or a local Ray).")
@click.option("--num-envs", type=click.IntRange(min=1), default=10, show_default=True, help="Rollout envs per run.")
@click.option("--rollout-length", type=click.IntRange(min=1), default=1000, show_default=True, help="Steps per env per iteration.")
@click.option("--snapshot-every", type=click.IntRange(min=1), default=10, show_default=True,
              help="Iterations between kept snapshots (one shard each).")
@click.option("--eval-episodes", type=click.IntRange(min=0), default=4, show_default=True,
              help="Deterministic evaluation episodes per snapshot.")
@click.option("--faithful", is_flag=True, help="SafePO's exact update schedule, multiplier rule, KL formula (MACPO) and raw env actions.")
@click.option("--set", "overrides", multiple=True, metavar="FIELD=VALUE",
              help="Set an algorithm-config field, e.g. --set num_minibatches=4 (repeatable).")
@click.option("--torch-threads", type=click.IntRange(min=1), default=1, show_default=True, help="torch threads per run.")
@click.option("--episode-len", type=int, default=None, hidden=True, help="Override the episode length (tests).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON record per run.")
def collect(task, algo, cost_limit, steps, seed, out, resume, workers, backend, ray_address, num_envs,
            rollout_length, snapshot_every, eval_episodes, faithful, overrides, torch_threads, episode_len,
            quiet, as_json) -> None:
    """Train MAPPO-Lagrangian or MACPO and stream every episode into shards."""
    from collectors.sweep import expand, run_jobs
    from mosdb.envs import get_task
    from mosdb.envs.registry import UnknownTaskError
    from mosdb.paths import mosdb_home

    try:
        tasks = [get_task(t).name for t in comma_list(task)]
    except UnknownTaskError as exc:
        raise click.BadParameter(str(exc), param_hint="--task") from None
    limits = comma_list(cost_limit, float)
    if not all(math.isfinite(c) and c >= 0 for c in limits):
        raise click.BadParameter(f"cost limits must be finite numbers >= 0, got {cost_limit!r}", param_hint="--cost-limit")
    seeds = comma_list(seed, int)
    if any(s < 0 for s in seeds):
        raise click.BadParameter(f"seeds must be integers >= 0, got {seed!r}", param_hint="--seed")
    try:
        jobs = expand(tasks, comma_list(algo), limits, seeds,
                      out if out is not None else mosdb_home() / "collect", faithful=faithful,
                      overrides=_overrides(overrides), resume=resume, total_steps=steps, num_envs=num_envs,
                      rollout_length=rollout_length, snapshot_every=snapshot_every,
                      eval_episodes=eval_episodes, torch_threads=torch_threads, episode_len=episode_len)
        results = run_jobs(jobs, workers=workers, backend=backend, progress=not quiet and not as_json,
                           ray_address=ray_address)
    except (ValueError, RuntimeError, FileExistsError) as exc:
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(results, indent=2))
        return
    for r in results:
        click.echo(f"{r['task']} {r['algo']} d={r['cost_limit']:g} seed {r['seed']}: {r['shards']} shards, "
                   f"{r['episodes']} episodes, {r['steps']} steps -> {r['run_dir']}")
