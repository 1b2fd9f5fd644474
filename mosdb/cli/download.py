"""``mosdb download`` and ``mosdb manifest``: fetch prebuilt datasets, and describe a folder to host them.

A thin layer over :mod:`mosdb.mirror` and :mod:`mosdb.manifest`, imported inside the commands so that
``mosdb --help`` does not pay for requests and h5py.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import click


def _size(num_bytes: int) -> str:
    """Bytes in a human unit, e.g. ``1.5 MiB``."""
    value = float(num_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def _plural(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _count(value: int | None) -> str:
    return "?" if value is None else str(value)


@click.command("download")
@click.argument("names", nargs=-1, metavar="NAME...")
@click.option(
    "--mirror",
    metavar="URL",
    default=None,
    help="Mirror root: http(s):// or file:// URL, or a folder. Default: $MOSDB_MIRROR, else the release mirror.",
)
@click.option(
    "--dir",
    "dest_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Download folder. Default: $MOSDB_HOME/datasets.",
)
@click.option(
    "--list", "list_only", is_flag=True, help="List the datasets the mirror offers, download nothing."
)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON result instead of text.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bars.")
def download(
    names: tuple[str, ...],
    mirror: str | None,
    dest_dir: Path | None,
    list_only: bool,
    as_json: bool,
    quiet: bool,
) -> None:
    """Download datasets NAME... (e.g. mosdb/2x4Ant/mappo-lag-25-v0) from a mirror.

    Each file is checked against the manifest's sha256 and only then renamed into place; interrupted
    transfers resume, and files already present and verified are not fetched again.
    """
    from mosdb import mirror as mirror_lib

    if not list_only and not names:
        raise click.UsageError("give at least one dataset NAME, or --list to see what the mirror has")
    try:
        if list_only:
            _print_listing(mirror_lib.fetch_manifest(mirror), as_json)
            return
        results = mirror_lib.download(
            names, mirror=mirror, dest_dir=dest_dir, progress=False if quiet else None
        )
    except mirror_lib.MirrorError as exc:
        from mosdb.builder.build import build_hint

        hints = [h for h in (build_hint(n) for n in names) if h]
        raise click.ClickException("\n".join([str(exc), *hints])) from exc
    if as_json:
        records = [
            {
                "name": r.name,
                "path": str(r.path),
                "files": [{"path": str(f.path), "fetched": f.fetched} for f in r.files],
            }
            for r in results
        ]
        click.echo(json.dumps(records, indent=2))
        return
    for r in results:
        fetched = sum(f.fetched for f in r.files)
        here = len(r.files) - fetched
        click.echo(
            f"{r.name}: {_plural(len(r.files), 'file')} ({fetched} fetched, {here} already here) in {r.path}"
        )


def _print_listing(manifest: Any, as_json: bool) -> None:
    """One line (or JSON record) per dataset on the mirror."""
    if as_json:
        records = [
            {"name": str(d.name), "size": d.size, "files": len(d.files), **dataclasses.asdict(d.summary)}
            for d in sorted(manifest.datasets, key=lambda d: str(d.name))
        ]
        click.echo(json.dumps(records, indent=2))
        return
    if not manifest.datasets:
        click.echo("the mirror lists no datasets")
    for d in sorted(manifest.datasets, key=lambda d: str(d.name)):
        s = d.summary
        click.echo(f"{d.name}  episodes={_count(s.episodes)} steps={_count(s.steps)} size={_size(d.size)}")


@click.command("manifest")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Where to write the manifest. Default: DIRECTORY/manifest.json (what mirrors serve).",
)
@click.option(
    "--flat",
    is_flag=True,
    help="Also give each file a flat url (path with '/' as '__') for hosts without folders (GitHub releases).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the manifest to stdout as well.")
def manifest(directory: Path, out: Path | None, flat: bool, as_json: bool) -> None:
    """Build the manifest of DIRECTORY, laid out as DIRECTORY/mosdb/<task>/<collector>-<cost>-v<N>/...

    Serve DIRECTORY with any static file server (or upload it) and it is a mirror for `mosdb download`.
    """
    from mosdb import manifest as manifest_lib

    try:
        built = manifest_lib.build_manifest(directory, flat=flat)
    except manifest_lib.ManifestError as exc:
        raise click.ClickException(str(exc)) from exc
    for rel in built.skipped:
        click.echo(f"skipped {rel}: not inside a dataset folder", err=True)
    datasets = built.manifest.datasets
    if not datasets:
        raise click.ClickException(
            f"no dataset folders under {directory}: expected {directory}/mosdb/<task>/<collector>-<cost>-v<N>/<files>"
        )
    target = out if out is not None else directory / manifest_lib.MANIFEST_NAME
    built.manifest.write(target)
    if as_json:
        click.echo(built.manifest.to_json(), nl=False)
        return
    files = sum(len(d.files) for d in datasets)
    total = sum(d.size for d in datasets)
    click.echo(
        f"wrote {target}: {_plural(len(datasets), 'dataset')}, {_plural(files, 'file')}, {_size(total)}"
    )
