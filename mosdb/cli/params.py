"""``mosdb params``: total and execution parameter counts of an algorithm on a task."""

from __future__ import annotations

import json

import click

from mosdb.offline.params import algorithm_names


@click.command()
@click.option("--algo", required=True, type=click.Choice(algorithm_names()), help="Algorithm name.")
@click.option("--task", required=True, help="Task short name or full id, e.g. 2x1Swimmer.")
@click.option("--variant", default=None, help="MOSDT ablation: no-psd, partial-ps, no-ps, no-se, no-cbe, kd, "
              "detach, no-asd, no-fsd [default: the full method].")
@click.option("--obs", "obs_mode", type=click.Choice(["state-id", "local"]), default=None,
              help="MOSDT observation mode [default: state-id].")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON object {algo, task, total, execution}.")
def params(algo: str, task: str, variant: str | None, obs_mode: str | None, as_json: bool) -> None:
    """Count an algorithm's parameters on a task: total (trained) and execution (needed to act)."""
    from mosdb.envs import UnknownTaskError, get_task
    from mosdb.offline.params import count_params

    options = {key: value for key, value in (("variant", variant), ("obs_mode", obs_mode)) if value is not None}
    if options and algo != "mosdt":
        raise click.UsageError("--variant and --obs apply to --algo mosdt only")
    try:
        name = get_task(task).name
        counts = count_params(algo, name, **options)
    except (UnknownTaskError, RuntimeError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps({"algo": algo, "task": name, **options, **counts}))
    else:
        click.echo(f"{algo} on {name}: total {counts['total']:,}, execution {counts['execution']:,}")
