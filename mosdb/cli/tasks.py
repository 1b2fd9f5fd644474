"""``mosdb tasks``: the task registry as a table or JSON."""

from __future__ import annotations

import json

import click

from mosdb.envs.registry import TASKS


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON record per task (a JSON list).")
@click.option("--all", "include_repaired", is_flag=True,
              help="Also list the repaired MOS Goal versions (Multi-Point1-v1 ...), which are not the paper's.")
def tasks(as_json: bool, include_repaired: bool) -> None:
    """List the paper's 18 tasks and whether each can be built here."""
    records = [spec.record() for spec in TASKS if spec.in_paper or include_repaired]
    if as_json:
        click.echo(json.dumps(records, indent=2))
        return
    header = f"{'name':<18}{'suite':<10}{'agents':>6}  {'obs dims':<18}{'action dims':<16}{'threshold':>10}  available"
    click.echo(header)
    click.echo("-" * len(header))
    for r in records:
        obs = ",".join(map(str, r["obs_dims"]))
        act = ",".join(map(str, r["action_dims"]))
        threshold = "-" if r["velocity_threshold"] is None else f"{r['velocity_threshold']:g}"
        mark = "yes" if r["available"] else "no: " + r["suite"]
        click.echo(f"{r['name']:<18}{r['suite']:<10}{r['num_agents']:>6}  {obs:<18}{act:<16}{threshold:>10}  {mark}")
