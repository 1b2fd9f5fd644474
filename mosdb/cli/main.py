"""Entry point of the ``mosdb`` command. Each subcommand lives in its own module of this package."""

from __future__ import annotations

import click

from mosdb import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.version_option(__version__, prog_name="mosdb")
def cli() -> None:
    """MOSDB: datasets and benchmarks for multi-agent offline safe RL."""


def _register() -> None:
    # Subcommands are imported here, not at the top, so each module stays independent of the others.
    from mosdb.cli.bench import bench, report
    from mosdb.cli.build import build
    from mosdb.cli.collect import collect
    from mosdb.cli.data import COMMANDS as DATA_COMMANDS
    from mosdb.cli.download import download, manifest
    from mosdb.cli.params import params
    from mosdb.cli.tasks import tasks

    for command in (tasks, download, manifest, build, bench, report, collect, params):
        cli.add_command(command)
    for command in DATA_COMMANDS:
        cli.add_command(command)


_register()


if __name__ == "__main__":
    cli()
