"""``mosdb build``: named datasets from their recipes (collect, curate, card, manifest)."""

from __future__ import annotations

import json
import shlex
import sys

import click


@click.command()
@click.argument("targets", nargs=-1)
@click.option("--preset", type=click.Choice(["lite", "paper", "smoke"]), default=None,
              help="Budget of the recipes: lite (buildable on 2 CPU cores), paper (a cluster) or smoke (seconds; checks the pipeline). "
                   "[default: the name's own, else lite]")
@click.option("--all", "all_tasks", is_flag=True, help="Every task the preset has a recipe for.")
@click.option("--workers", type=int, default=1, show_default=True, help="Local parallel runs (process pool).")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Run the collections locally or on a Ray cluster (pip install 'mosdb[ray]').")
@click.option("--ray-address", default=None, help="Ray cluster address (default: RAY_ADDRESS or a local Ray).")
@click.option("--dry-run", is_flag=True, help="Print the runs and their estimated CPU time; run nothing.")
@click.option("--card-dir", type=click.Path(file_okay=False), default=None,
              help="Also copy each card, its figures and the runs' progress logs to CARD_DIR/<task>/.")
@click.option("--json", "as_json", is_flag=True, help="Print the plan (with --dry-run) or the cards as JSON.")
def build(targets, preset, all_tasks, workers, backend, ray_address, dry_run, card_dir, as_json) -> None:
    """Build datasets by name (mosdb/2x4Ant/mappo-lag-25-lite-v0) or task (2x4Ant).

    Runs the recipe's collections (resuming; finished runs are reused), filters the raw shards, and
    writes the dataset under $MOSDB_HOME/datasets/<name>/ with its card and the mirror manifest.
    """
    from mosdb.builder.recipe import RecipeError, recipe_tasks, resolve

    if workers < 1:
        raise click.BadParameter(f"must be >= 1, got {workers}", param_hint="--workers")
    if all_tasks:
        targets = tuple(targets) + tuple(recipe_tasks(preset or "lite"))
    if not targets:
        raise click.UsageError("name at least one dataset or task (or --all); e.g. mosdb build 2x1Swimmer")
    try:
        recipes = list({str(r.name): r for r in (resolve(t, preset) for t in targets)}.values())
    except RecipeError as exc:
        raise click.ClickException(str(exc)) from None
    from mosdb.builder import build as builder

    if dry_run:
        plans = [builder.estimate(r) for r in recipes]
        if as_json:
            click.echo(json.dumps(plans, indent=2))
            return
        total = 0.0
        for plan in plans:
            rate = plan["measured_rate"]
            basis = f"{rate:.0f} steps/CPU-s measured" if rate else "no measured rate; assuming 1000 steps/CPU-s"
            click.echo(f"{plan['name']}  ({basis})")
            for run in plan["runs"]:
                fork = f"  fork of {run['fork']}" if run["fork"] else ""
                click.echo(f"  {run['id']:16s} {run['algo']:9s} d={run['cost_limit']:<5g} {run['steps']:>10,d} steps"
                           f"  ~{run['cpu_s'] / 60:6.1f} CPU-min{fork}")
            total += plan["cpu_s"]
        click.echo(f"total ~{total / 3600:.2f} CPU-hours (~{total / 3600 / workers:.2f} h wall on {workers} worker(s))")
        return
    command = "mosdb build " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["build"] \
        else "mosdb build " + " ".join(str(r.name) for r in recipes)
    try:
        builder.collect(recipes, workers=workers, backend=backend, ray_address=ray_address, echo=click.echo)
        cards = [builder.curate(r, command, echo=click.echo) for r in recipes]
        manifest = builder.write_manifest()
        if card_dir is not None:
            for r in recipes:
                builder.export_card(r, card_dir)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps([{k: c[k] for k in ("name", "quality", "shards")} for c in cards], indent=2))
    click.echo(f"manifest: {manifest}")
