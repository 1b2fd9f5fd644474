"""What ``mosdb info``, ``mosdb plot`` and ``mosdb export`` do, as library functions."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from mosdb.data.reader import Dataset
from mosdb.data.writer import fsync_path, temporary_path, write_array

DSRL_KEYS = ("observations", "next_observations", "actions", "rewards", "costs", "terminals", "timeouts")


def _stats(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"min": None, "max": None, "mean": None, "std": None, "median": None}
    return {"min": float(values.min()), "max": float(values.max()), "mean": float(values.mean()),
            "std": float(values.std()), "median": float(np.median(values))}


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """A JSON-ready summary: counts, return/cost/length statistics, metadata and provenance."""
    meta = ds.metadata
    costs = ds.episode_cost_returns()
    # Pooled shards may come from several runs: the filter's rule (their common limit, else the
    # largest; algorithms joined with "+"), with every shard's own values listed.
    shard_meta = getattr(ds, "shard_metadata", [meta])
    limits = sorted({float(m["cost_limit"]) for m in shard_meta})
    algos = list(dict.fromkeys(str(m["collector_algo"]) for m in shard_meta))
    seeds = sorted({int(m["seed"]) for m in shard_meta})
    limit = limits[-1]
    info: dict[str, Any] = {
        "paths": [str(p) for p in ds.paths],
        "task": meta["task"], "env_id": meta["env_id"],
        "format_name": meta["format_name"], "format_version": meta["format_version"],
        "episodes": len(ds), "steps": ds.num_steps,
        "num_agents": ds.num_agents, "agent_names": ds.agent_names,
        "team_signal": meta["team_signal"],
        "return": _stats(ds.episode_returns()), "cost": _stats(costs), "length": _stats(ds.episode_lengths()),
        "cost_limit": limit,
        "safe_fraction": float((costs <= limit).mean()) if len(ds) else None,
        "collector_algo": "+".join(algos), "collector_seed": seeds[0] if len(seeds) == 1 else seeds,
        "collector": {"algo": "+".join(algos), "cost_limit": limit, "seed": seeds[0] if len(seeds) == 1 else seeds,
                      "extra": meta["collector_extra"]},
        "source_cost_limits": limits,
        "library_versions": meta["library_versions"],
        "deterministic_episodes": int(ds.table.deterministic.sum()),
    }
    provenance = ds.provenance()
    if provenance:
        filt = provenance.get("filter", {})
        report = filt.get("report", {})
        info["provenance"] = {
            "filter": {"config": filt.get("config"), "seed": filt.get("seed"),
                       **{k: report.get(k) for k in ("num_input", "num_kept", "num_dropped_sparse",
                                                       "num_downsampled_away", "num_out_of_range")}},
            "sources": provenance.get("sources", []),
        }
    return info


DSRL_OBS = ("joint", "state")


def dsrl_arrays(ds: Dataset, obs: str = "joint") -> dict[str, np.ndarray]:
    """DSRL's seven flat keys from the centralized view.

    ``obs="joint"``: every agent's actor observation concatenated, (N, n (S + n)), what MOSDB's
    centralized baselines train on (OSRL run on it sees their inputs); ``obs="state"``: the raw global
    state (N, S).
    """
    from mosdb.envs.observation import joint_observation

    if obs not in DSRL_OBS:
        raise ValueError(f"obs must be one of {DSRL_OBS}, got {obs!r}")
    arrays = ds.centralized().to_dsrl()
    if obs == "joint":
        for key in ("observations", "next_observations"):
            arrays[key] = joint_observation(arrays[key], ds.num_agents)
    return arrays


def export_dsrl(ds: Dataset, out: str | os.PathLike, obs: str = "joint") -> Path:
    """Write DSRL's flat file (its seven keys, gzip) from the centralized view; atomic like shards.

    DSRL's loader reads exactly these top-level datasets and splits trajectories at
    ``terminals | timeouts``; every MOSDB episode ends with one of them set. Root attributes record
    where the data came from (DSRL ignores them).
    """
    import h5py

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(out)
    arrays = dsrl_arrays(ds, obs)
    try:
        with h5py.File(tmp, "w") as f:
            for key in DSRL_KEYS:
                write_array(f, key, arrays[key])
            f.attrs["source_format"] = "mosdb-shard"
            f.attrs["task"] = ds.metadata["task"]
            f.attrs["cost_limit"] = float(ds.metadata["cost_limit"])
            f.attrs["sources"] = [p.name for p in ds.paths]
            f.attrs["observations"] = obs
        fsync_path(tmp)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def episode_sources(ds: Dataset) -> list[str]:
    """Per episode, the run it came from: a shard's run folder (``<run>/seed<k>`` before ``/shards/``),
    through a curated file's provenance (``source_shard``) where it has one."""
    import h5py

    def run_of(name: str) -> str:
        return name.split("/shards/")[0] if "/shards/" in name else Path(name).stem

    labels: list[str] = []
    for k, path in enumerate(ds.paths):
        records = ds.provenance(k).get("sources")
        sources = [s["file"] for s in records] if isinstance(records, list) else None
        with h5py.File(path, "r") as f:
            for name in sorted(f["episodes"]):
                attrs = f["episodes"][name].attrs
                if sources is not None and "source_shard" in attrs and 0 <= int(attrs["source_shard"]) < len(sources):
                    labels.append(run_of(sources[int(attrs["source_shard"])]))
                else:
                    labels.append(run_of(Path(path).resolve().as_posix()) if len(ds.paths) > 1 else Path(path).stem)
    absolute = sorted({label for label in labels if label.startswith("/")})
    if len(absolute) > 1:  # raw shards of several runs: name each run relative to their common folder
        common = os.path.commonpath(absolute)
        labels = [os.path.relpath(label, common) if label.startswith("/") else label for label in labels]
    if len(labels) != len(ds):
        raise ValueError(f"found {len(labels)} episodes' sources for {len(ds)} episodes")
    return labels


def plot_returns(ds: Dataset, out: str | os.PathLike, cost_limit: float | None = None,
                 color_by: str = "safety") -> Path:
    """Return-cost scatter of every episode with the cost limit drawn (the paper's Fig. 5), PNG."""
    import matplotlib

    matplotlib.use("Agg")  # no display on servers; must precede pyplot
    import matplotlib.pyplot as plt

    pooled = max(float(m["cost_limit"]) for m in getattr(ds, "shard_metadata", [ds.metadata]))
    limit = pooled if cost_limit is None else float(cost_limit)  # pooled shards: the largest, as info says
    costs, returns = ds.episode_cost_returns(), ds.episode_returns()
    if color_by == "source":
        from mosdb.builder.plots import scatter_by_run

        return scatter_by_run(costs, returns, episode_sources(ds), limit,
                              f"{ds.metadata['task']}: {len(ds)} episodes by source run", Path(out))
    if color_by != "safety":
        raise ValueError(f"color_by must be 'safety' or 'source', got {color_by!r}")
    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    safe = costs <= limit
    ax.scatter(costs[safe], returns[safe], s=6, alpha=0.6, color="tab:blue", label="cost <= limit")
    ax.scatter(costs[~safe], returns[~safe], s=6, alpha=0.6, color="tab:red", label="cost > limit")
    ax.axvline(limit, color="black", linestyle="--", linewidth=1, label=f"cost limit {limit:g}")
    ax.set_xlabel("episode cost (sum of per-step costs)")
    ax.set_ylabel("episode return (team reward)")
    ax.set_title(f"{ds.metadata['task']}: {len(ds)} episodes")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    plt.close(fig)
    return out
