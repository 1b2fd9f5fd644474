"""The density filter: DSRL's grid filter over (cost return, reward return), made deterministic.

DSRL (``dsrl/offline_env.py::grid_filter``) grids the plane of trajectories' cost returns (x) and
reward returns (y), down-samples crowded cells and drops sparse ones as outliers. This keeps its
binning exactly (including the extra edge bin a point at the maximum falls into) and replaces its
global ``random.sample`` with a passed-in generator: the result is a pure function of
(returns, config, generator) and comes with a report of the counts per bin before and after.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

_HASH_CHUNK = 1 << 20


@dataclass(frozen=True)
class FilterConfig:
    """Knobs of the grid filter (defaults: DSRL ``pre_process_data``'s)."""

    cost_bins: int = 10
    """Bins along the cost-return axis (DSRL ``cbins``)."""
    reward_bins: int = 50
    """Bins along the reward-return axis (DSRL ``rbins``)."""
    max_per_bin: int = 5
    """Cells holding more trajectories are down-sampled to this many (DSRL ``max_npb``)."""
    min_per_bin: int = 2
    """Cells holding at most this many (and not down-sampled) are dropped (DSRL ``min_npb``)."""
    cost_range: tuple[float, float] | None = None
    """(min, max) cost-return range, clipped to the data's; None: the data's own range."""
    reward_range: tuple[float, float] | None = None
    """(min, max) reward-return range, clipped to the data's; None: the data's own range."""

    def __post_init__(self) -> None:
        if self.cost_bins < 1 or self.reward_bins < 1:
            raise ValueError("cost_bins and reward_bins must be >= 1")
        if self.max_per_bin < 1 or self.min_per_bin < 0:
            raise ValueError("max_per_bin must be >= 1 and min_per_bin >= 0")
        for name in ("cost_range", "reward_range"):
            value = getattr(self, name)
            if value is not None:
                if len(value) != 2 or not value[0] <= value[1]:
                    raise ValueError(f"{name} must be (min, max) with min <= max, got {value}")
                object.__setattr__(self, name, (float(value[0]), float(value[1])))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for name in ("cost_range", "reward_range"):
            out[name] = None if out[name] is None else list(out[name])
        return out


@dataclass
class FilterReport:
    """What the filter did. Grids have shape (cost_bins + 1, reward_bins + 1): the last row/column
    is DSRL's extra bin for points exactly at the maximum."""

    config: FilterConfig
    cost_range: tuple[float, float]
    reward_range: tuple[float, float]
    counts_before: np.ndarray
    """(cost_bins + 1, reward_bins + 1) int64 trajectories per cell before filtering."""
    counts_after: np.ndarray
    """Same shape, after."""
    num_input: int
    num_out_of_range: int
    """Trajectories outside the given ranges (skipped, as DSRL does)."""
    num_dropped_sparse: int
    """Trajectories in cells with at most ``min_per_bin`` members."""
    num_downsampled_away: int
    """Trajectories removed from crowded cells."""
    num_kept: int
    num_duplicates: int = 0
    """Exact duplicate episodes (same content hash as an earlier one) removed before gridding; not
    counted in ``num_input``."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; the grids as nested lists (cost bin first)."""
        return {"config": self.config.to_dict(), "cost_range": list(self.cost_range),
                "reward_range": list(self.reward_range), "counts_before": self.counts_before.tolist(),
                "counts_after": self.counts_after.tolist(), "num_input": self.num_input,
                "num_out_of_range": self.num_out_of_range, "num_dropped_sparse": self.num_dropped_sparse,
                "num_downsampled_away": self.num_downsampled_away, "num_kept": self.num_kept,
                "num_duplicates": self.num_duplicates}


@dataclass
class FilterResult:
    kept: np.ndarray
    """(K,) int64 indices of the kept trajectories, ascending."""
    report: FilterReport


def _axis(values: np.ndarray, bins: int, given: tuple[float, float] | None) -> tuple[np.ndarray, float, float, np.ndarray]:
    lo, hi = float(values.min()), float(values.max())
    if given is not None:  # DSRL: xmin = max(min(x), xmin), xmax = min(max(x), xmax)
        lo, hi = max(lo, given[0]), min(hi, given[1])
    inside = (values >= lo) & (values <= hi)
    step = (hi - lo) / bins
    # floor_divide on floats is Python's ``//``, so edge cases bin exactly as DSRL's code does;
    # a zero-width range (DSRL would divide by zero) puts everything in bin 0.
    index = np.floor_divide(values - lo, step) if step > 0 else np.zeros_like(values)
    index = np.clip(np.where(inside, index, 0), 0, bins).astype(np.int64)
    return index, lo, hi, inside


def grid_filter(cost_returns: np.ndarray, reward_returns: np.ndarray, config: FilterConfig,
                rng: np.random.Generator) -> FilterResult:
    """DSRL's grid density filter over trajectories' (cost return, reward return).

    Args:
        cost_returns, reward_returns: (E,) per-trajectory returns.
        config: the grid and the per-cell limits.
        rng: the only source of randomness (which members a crowded cell keeps).

    Returns:
        The kept indices (ascending) and a :class:`FilterReport`.
    """
    x = np.asarray(cost_returns, dtype=np.float64)
    y = np.asarray(reward_returns, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"cost and reward returns must be equal-length vectors, got {x.shape} and {y.shape}")
    shape = (config.cost_bins + 1, config.reward_bins + 1)
    if x.size == 0:
        empty = np.zeros(shape, dtype=np.int64)
        report = FilterReport(config, (0.0, 0.0), (0.0, 0.0), empty, empty.copy(), 0, 0, 0, 0, 0)
        return FilterResult(np.zeros(0, dtype=np.int64), report)
    xi, xlo, xhi, x_in = _axis(x, config.cost_bins, config.cost_range)
    yi, ylo, yhi, y_in = _axis(y, config.reward_bins, config.reward_range)
    inside = x_in & y_in
    cell = xi * shape[1] + yi
    before = np.bincount(cell[inside], minlength=shape[0] * shape[1])
    # A random priority per trajectory, then rank within its cell: the first max_per_bin by
    # priority are a uniform sample without replacement, drawn for all cells at once.
    priority = rng.random(x.size)
    candidates = np.flatnonzero(inside)
    order = candidates[np.lexsort((priority[candidates], cell[candidates]))]
    sorted_cells = cell[order]
    first = np.searchsorted(sorted_cells, sorted_cells, side="left")
    rank = np.arange(order.size) - first
    count = before[sorted_cells]
    crowded = count > config.max_per_bin
    # DSRL: ``if len > max: sample; elif len <= min: drop`` -- a crowded cell is never dropped.
    sparse = ~crowded & (count <= config.min_per_bin)
    keep = ~sparse & (~crowded | (rank < config.max_per_bin))
    kept = np.sort(order[keep])
    after = np.bincount(cell[kept], minlength=shape[0] * shape[1])
    report = FilterReport(
        config=config, cost_range=(xlo, xhi), reward_range=(ylo, yhi),
        counts_before=before.reshape(shape), counts_after=after.reshape(shape), num_input=int(x.size),
        num_out_of_range=int((~inside).sum()), num_dropped_sparse=int(sparse.sum()),
        num_downsampled_away=int((crowded & (rank >= config.max_per_bin)).sum()), num_kept=int(kept.size))
    return FilterResult(kept.astype(np.int64), report)


def sha256_file(path: str | os.PathLike) -> str:
    """Lowercase hex sha256 of a file's content."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(_HASH_CHUNK), b""):
            digest.update(block)
    return digest.hexdigest()


def _common(values: list[Any]) -> Any:
    """The value all entries share, or None."""
    unique = set(values)
    return values[0] if len(unique) == 1 else None


def filter_shards(paths: list[str | os.PathLike], out: str | os.PathLike, config: FilterConfig | None = None,
                  seed: int = 0, cost_limit: float | None = None) -> FilterResult:
    """Filter the episodes of ``paths`` (one task) and write the kept ones to the curated shard ``out``.

    The curated shard records, under ``/provenance``: ``filter`` (config, seed, report) and
    ``sources`` (file name, sha256, counts and collector of every input shard); each episode keeps
    ``source_shard``/``source_episode``. Every input must pass :func:`mosdb.data.validate_shard` (NaN,
    flags, cost bounds, action bounds, return attributes, ``/index``): a bad input raises
    :class:`ShardError` naming the file and the problem, and nothing is written. Exact duplicate episodes (equal :meth:`Episode.content_hash`)
    keep their first copy only (``report.num_duplicates`` counts the rest). Its ``cost_limit`` is ``cost_limit``, or the sources' common
    value, or, where they differ (the paper pools 25, 15 and 5), their largest; its
    ``collector_algo`` joins the sources' algorithms with ``+``.
    """
    from mosdb.data import CollectorInfo, ShardError, ShardLayout, ShardWriter, open_dataset, validate_shard

    config = config or FilterConfig()
    paths = [Path(p) for p in paths]
    out = Path(out)
    if any(out.resolve() == p.resolve() for p in paths):
        raise ShardError(out, "the output would overwrite one of the input shards")
    for path in paths:  # a curated shard must pass verify: refuse invalid inputs instead of copying them
        validate_shard(path)
    ds = open_dataset(paths)
    # Exact copies first (runs that replayed each other): a cell's sparse rule cannot drop an outlier
    # that comes in three copies, and copies would skew the density.
    unique = np.flatnonzero(~ds.duplicate_mask())
    result = grid_filter(ds.episode_cost_returns()[unique], ds.episode_returns()[unique], config,
                         np.random.default_rng(seed))
    result.kept = unique[result.kept]
    result.report.num_duplicates = len(ds) - unique.size
    metas = ds.shard_metadata
    # Paths relative to the inputs' common folder: unique (runs reuse shard names) and machine-independent.
    root = Path(os.path.commonpath([p.resolve().parent for p in paths]))
    sources = [{"file": p.resolve().relative_to(root).as_posix(), "sha256": sha256_file(p), "num_episodes": m["num_episodes"],
                "num_steps": m["num_steps"], "collector_algo": m["collector_algo"], "cost_limit": m["cost_limit"],
                "seed": m["seed"]} for p, m in zip(paths, metas, strict=True)]
    limits = [float(m["cost_limit"]) for m in metas]
    if cost_limit is None:
        cost_limit = _common(limits)
        cost_limit = max(limits) if cost_limit is None else cost_limit
    algo = "+".join(sorted({str(m["collector_algo"]) for m in metas}))
    seed_common = _common([int(m["seed"]) for m in metas])
    info = CollectorInfo(algo=algo, cost_limit=float(cost_limit), seed=-1 if seed_common is None else seed_common,
                         extra={"curated": True, "source_cost_limits": sorted(set(limits))})
    meta = ds.metadata
    layout = ShardLayout(local_obs_dims=tuple(int(d) for d in meta["local_obs_dims"]),
                         action_low=np.asarray(meta["action_low"], dtype=np.float32),
                         action_high=np.asarray(meta["action_high"], dtype=np.float32))
    provenance = {"filter": {"config": config.to_dict(), "seed": seed, "report": result.report.to_dict()},
                  "sources": sources}
    with ShardWriter(out, ds.spec, info, layout=layout, provenance=provenance) as writer:
        for index, episode in zip(result.kept, ds.episodes(result.kept), strict=True):
            episode.source_shard = int(ds.table.shard[index])
            episode.source_episode = int(ds.table.index_in_shard[index])
            writer.add(episode)
    return result
