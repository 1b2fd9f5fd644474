"""Entry point of the ``mosdb`` command. Each subcommand lives in its own module of this package."""

from __future__ import annotations

import click

from mosdb import __version__


def _expected(error: BaseException) -> bool:
    """Failures of the input or the machine (a corrupt shard, a bad manifest, a missing or unwritable
    file, a full disk), not bugs: they get one line, a bug keeps its traceback."""
    from mosdb.api import DatasetNotFoundError
    from mosdb.data.schema import ShardError
    from mosdb.manifest import ManifestError

    return isinstance(error, (ShardError, ManifestError, DatasetNotFoundError, OSError))


class _ErrorBoundary(click.Group):
    """The one error boundary of the CLI: an expected failure becomes ``Error: <what>`` on stderr, exit 1."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.ClickException, click.Abort, KeyboardInterrupt):
            raise
        except Exception as error:
            if _expected(error):
                text = str(error) or type(error).__name__
                if isinstance(error, OSError) and error.filename and str(error.filename) not in text:
                    text = f"{error.filename}: {text}"
                raise click.ClickException(text) from None
            raise

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list with each command's whole first sentence (click cuts it at ~45 characters)."""
        rows = [(name, self.get_command(ctx, name).get_short_help_str(limit=200)) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=_ErrorBoundary, context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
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
