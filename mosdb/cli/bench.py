"""``mosdb bench`` and ``mosdb report``: the benchmark grid and the tables made from its raw logs."""

from __future__ import annotations

from pathlib import Path

import click


def _csv(value: str) -> list[str]:
    return [item.strip() for item in value.split(",") if item.strip()]


@click.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--format", "formats", default="md,csv,tex", help="Comma-separated: md, csv, tex.")
@click.option("--out", type=click.Path(path_type=Path), default=None, help="Output folder [default: RUN_DIR/report].")
@click.option("--no-plots", is_flag=True, help="Skip the training-curve PNGs.")
def report(run_dir: Path, formats: str, out: Path | None, no_plots: bool) -> None:
    """Regenerate tables (markdown, CSV, LaTeX) and curve plots from RUN_DIR's raw logs."""
    from benchmarks.report import write_report

    try:
        written = write_report(run_dir, out, tuple(_csv(formats)), plots=not no_plots)
    except (ValueError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from None
    click.echo(f"wrote {len(written)} files to {written[0].parent}")
