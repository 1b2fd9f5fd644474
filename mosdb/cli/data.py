"""``mosdb filter / info / verify / plot / export``: thin click commands over ``mosdb.data`` and ``mosdb.filter``.

Library modules (h5py, numpy, matplotlib) are imported inside the commands so ``mosdb --help``
stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

_FILE = click.Path(dir_okay=False, path_type=Path)
MAX_BINS = 10_000
"""Per axis: the filter's grid is cost x reward bins of counters, so 1e9 bins would ask for terabytes."""


def _finite_limit(ctx, param, value):
    """A cost limit: None or a finite number >= 0."""
    import math

    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be a finite number >= 0, got {value}")
    return value


def _finite_range(ctx, param, value):
    import math

    if value is not None and not (all(math.isfinite(v) for v in value) and value[0] < value[1]):
        raise click.BadParameter(f"must be two finite numbers MIN < MAX, got {value}")
    return value


def _open(paths):
    """Open shards as one dataset, turning a bad file (its root attributes checked first) into a
    one-line CLI error; a problem found later, in an episode, reaches the CLI's error boundary."""
    from mosdb.data import ShardError, open_dataset
    from mosdb.data.validate import root_problems

    for path in paths:
        problems = root_problems(path)
        if problems:
            raise click.ClickException(f"{path}: {'; '.join(problems[:3])} (mosdb verify {path} lists all)")
    try:
        return open_dataset(list(paths))
    except ShardError as exc:
        raise click.ClickException(str(exc)) from None


def _fmt(stats: dict) -> str:
    if stats["mean"] is None:
        return "-"
    return f"mean {stats['mean']:.6g} ± {stats['std']:.4g}  [min {stats['min']:.6g}, max {stats['max']:.6g}]"


@click.command("filter")
@click.argument("shards", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", required=True, type=_FILE, help="Curated shard to write.")
@click.option("--cost-bins", default=10, type=click.IntRange(1, MAX_BINS), help="Bins on the cost-return axis.")
@click.option("--reward-bins", default=50, type=click.IntRange(1, MAX_BINS), help="Bins on the reward-return axis.")
@click.option("--max-per-bin", default=5, type=click.IntRange(min=1), help="Down-sample fuller cells to this many.")
@click.option("--min-per-bin", default=2, type=click.IntRange(min=0),
              help="Drop cells with at most this many trajectories (outliers).")
@click.option("--cost-range", nargs=2, type=float, default=None, metavar="MIN MAX", callback=_finite_range,
              help="Cost-return range of the grid (default: the data's).")
@click.option("--reward-range", nargs=2, type=float, default=None, metavar="MIN MAX", callback=_finite_range,
              help="Reward-return range of the grid (default: the data's).")
@click.option("--seed", default=0, type=int, help="Seed of the down-sampling.")
@click.option("--cost-limit", default=None, type=float, callback=_finite_limit,
              help="Cost limit recorded in the curated file (default: the sources' common or largest).")
@click.option("--force", is_flag=True, help="Replace --out if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the filter report as JSON.")
def filter_command(shards, out, cost_bins, reward_bins, max_per_bin, min_per_bin, cost_range, reward_range,
                   seed, cost_limit, force, as_json) -> None:
    """Density-filter SHARDS (DSRL's grid filter) into one curated shard."""
    from mosdb.data import ShardError
    from mosdb.filter import FilterConfig, filter_shards

    if out.exists() and not force:
        raise click.ClickException(f"{out} exists; pass --force to replace it")
    try:
        config = FilterConfig(cost_bins=cost_bins, reward_bins=reward_bins, max_per_bin=max_per_bin,
                              min_per_bin=min_per_bin, cost_range=cost_range or None,
                              reward_range=reward_range or None)
        result = filter_shards(list(shards), out, config, seed=seed, cost_limit=cost_limit)
    except (ShardError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    r = result.report
    if as_json:
        click.echo(json.dumps({"out": str(out), **r.to_dict()}, indent=2))
        return
    click.echo(f"kept {r.num_kept} of {r.num_input} unique episodes -> {out}")
    click.echo(f"  dropped {r.num_duplicates} exact duplicate episodes, {r.num_dropped_sparse} in sparse cells (<= {min_per_bin}), "
               f"{r.num_downsampled_away} from crowded cells (> {max_per_bin}), {r.num_out_of_range} out of range")
    click.echo(f"  grid {cost_bins}x{reward_bins} over cost [{r.cost_range[0]:g}, {r.cost_range[1]:g}], "
               f"reward [{r.reward_range[0]:g}, {r.reward_range[1]:g}]; "
               f"cells occupied {int((r.counts_before > 0).sum())} -> {int((r.counts_after > 0).sum())}")


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--quality", is_flag=True,
              help="Add the quality figures: duplicates, shares around the limit, best safe return against the "
                   "paper's, and the zero-action and uniform-random reference policies (10 episodes, seed 0).")
@click.option("--cost-limit", type=float, default=None, callback=_finite_limit,
              help="Limit the quality figures use. [default: the shard's cost_limit]")
def info(files, as_json, quality, cost_limit) -> None:
    """Counts, return/cost statistics and metadata of a shard (several FILES: read as one dataset)."""
    from mosdb.data.summary import dataset_info

    ds = _open(files)
    record = dataset_info(ds)
    if quality:
        from mosdb.builder.quality import format_quality
        from mosdb.builder.quality import quality as quality_record
        from mosdb.offline.reference import evaluate_references

        limit = float(record["cost_limit"]) if cost_limit is None else cost_limit
        try:
            record["quality"] = quality_record(ds, limit, evaluate_references(record["task"]))
        except ValueError as exc:
            raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(record, indent=2))
        return
    click.echo(f"{', '.join(record['paths'])}")
    click.echo(f"  task        {record['task']} ({record['env_id']}), {record['num_agents']} agents")
    click.echo(f"  format      {record['format_name']} v{record['format_version']}")
    click.echo(f"  episodes    {record['episodes']}   steps {record['steps']}")
    click.echo(f"  return      {_fmt(record['return'])}")
    click.echo(f"  cost        {_fmt(record['cost'])}")
    click.echo(f"  length      {_fmt(record['length'])}")
    safe = record["safe_fraction"]
    limits = record.get("source_cost_limits", [record["cost_limit"]])
    several = f" (the largest of {', '.join(f'{c:g}' for c in limits)})" if len(limits) > 1 else ""
    click.echo(f"  cost limit  {record['cost_limit']:g}{several}   safe episodes "
               f"{'-' if safe is None else f'{100 * safe:.1f}%'}")
    seeds = record["collector_seed"]
    seed_text = f"seed {seeds}" if not isinstance(seeds, list) else f"seeds {', '.join(map(str, seeds))}"
    click.echo(f"  collector   {record['collector_algo']} ({seed_text})")
    prov = record.get("provenance")
    if prov:
        f = prov["filter"]
        files = [s["file"] for s in prov["sources"]]
        # A shard's folder names its run (<run>/seed<k>/shards/x.h5): list runs, not every file (--json has them).
        runs = list(dict.fromkeys(f_.split("/shards/")[0] if "/shards/" in f_ else f_ for f_ in files))
        shown = ", ".join(runs[:8]) + (f", ... ({len(runs) - 8} more)" if len(runs) > 8 else "")
        click.echo(f"  filtered    kept {f['num_kept']} of {f['num_input']} (seed {f['seed']}) from "
                   f"{len(files)} shard(s) of {len(runs)} source(s): {shown}")
    if "quality" in record:
        click.echo("  quality")
        for line in format_quality(record["quality"]):
            click.echo(f"    {line}")


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON record per file (a list).")
def verify(files, as_json) -> None:
    """Check each shard against the format contract; exits 1 if any fails.

    The files are read in a child process, so one that crashes the HDF5 library is reported as corrupt.
    """
    from mosdb.data.isolated import shard_problems_isolated

    records = [{"path": str(path), "ok": not problems, "problems": problems}
               for path, problems in zip(files, shard_problems_isolated(files), strict=True)]
    if as_json:
        click.echo(json.dumps(records, indent=2))
    else:
        for r in records:
            click.echo(f"{'OK  ' if r['ok'] else 'FAIL'} {r['path']}")
            for problem in r["problems"]:
                click.echo(f"     {problem}")
    if not all(r["ok"] for r in records):
        raise SystemExit(1)


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", type=_FILE, default=None, help="PNG to write (default: the first FILE with .png).")
@click.option("--cost-limit", type=float, default=None, callback=_finite_limit,
              help="Cost limit to draw (default: the file's).")
@click.option("--color-by", type=click.Choice(["safety", "source"]), default="safety", show_default=True,
              help="safety: under or over the limit; source: the run each episode came from (collector x limit).")
@click.option("--force", is_flag=True, help="Replace OUT if it exists (never one of the input FILES).")
def plot(files, out, cost_limit, color_by, force) -> None:
    """Return-cost scatter of every episode, with the cost limit drawn (PNG)."""
    from mosdb.data.summary import plot_returns

    out = out or files[0].with_suffix(".png")
    _check_out(out, files, force)
    click.echo(str(plot_returns(_open(files), out, cost_limit, color_by)))


def _check_out(out: Path, inputs, force: bool) -> None:
    """Refuse to overwrite an input, or an existing file without --force."""
    if any(out.resolve() == Path(p).resolve() for p in inputs):
        raise click.ClickException(f"--out {out} is one of the input files; choose another name")
    if out.exists() and not force:
        raise click.ClickException(f"{out} exists; pass --force to replace it")


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["dsrl", "minari"]), default="dsrl", show_default=True,
              help="dsrl: DSRL's seven flat keys on the centralized view (one file); minari: a Minari dataset "
                   "(needs pip install 'mosdb[minari]'), team cost in infos['cost'].")
@click.option("--obs", type=click.Choice(["joint", "state"]), default="joint", show_default=True,
              help="joint: every agent's actor observation concatenated (what MOSDB's centralized baselines "
                   "train on, so OSRL sees their inputs); state: the raw global state.")
@click.option("--out", required=True, type=click.Path(path_type=Path),
              help="dsrl: the file to write; minari: the datasets root (read it with MINARI_DATASETS_PATH=OUT).")
@click.option("--id", "dataset_id", default=None,
              help="minari: the dataset id [default: mosdb/<task>/<collector>-<cost limit>-v0 from the shards].")
@click.option("--force", is_flag=True, help="dsrl: replace OUT if it exists (never one of the input FILES).")
def export(files, fmt, obs, out, dataset_id, force) -> None:
    """Export shards in another library's format (DSRL's flat file, or a Minari dataset)."""
    ds = _open(files)
    if fmt == "minari":
        from mosdb.data.minari_export import export_minari
        from mosdb.names import DatasetName, InvalidNameError

        if dataset_id is None:
            meta = ds.metadata
            try:
                dataset_id = str(DatasetName(task=ds.spec.name, collector=str(meta.get("collector", "mixed")),
                                             cost_limit=float(meta.get("cost_limit", 0.0))))
            except InvalidNameError as error:
                raise click.ClickException(f"no dataset id from the shards ({error}); pass --id") from None
        if out.exists() and not out.is_dir():
            raise click.ClickException(f"--out {out} is a file; Minari needs a folder (its datasets root)")
        try:
            path = export_minari(ds, dataset_id, out, obs)
        except (RuntimeError, FileExistsError, ValueError) as error:
            raise click.ClickException(str(error)) from None
        click.echo(f"wrote {path} ({ds.num_steps} steps, {len(ds)} episodes, Minari id {dataset_id}; "
                   f"read with MINARI_DATASETS_PATH={out})")
        return
    from mosdb.data.summary import export_dsrl

    if out.is_dir():
        raise click.ClickException(f"--out {out} is a folder; DSRL's format is one file")
    _check_out(out, files, force)
    path = export_dsrl(ds, out, obs)
    click.echo(f"wrote {path} ({ds.num_steps} steps, {len(ds)} episodes, format {fmt})")


COMMANDS = (filter_command, info, verify, plot, export)
