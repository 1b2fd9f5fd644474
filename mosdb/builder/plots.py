"""The dataset card's figures: return-cost scatters coloured by source run, and the cost histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # no display on servers; must precede pyplot
    import matplotlib.pyplot as plt

    return plt


def scatter_by_run(costs: np.ndarray, returns: np.ndarray, runs: list[str], cost_limit: float, title: str,
                   out: Path) -> Path:
    """Episode return against episode cost, one colour per source run (collector x limit), PNG."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    labels = sorted(set(runs), key=lambda r: (len(r), r))
    cmap = plt.get_cmap("tab10" if len(labels) <= 10 else "tab20")
    runs_arr = np.asarray(runs)
    for k, label in enumerate(labels):
        mask = runs_arr == label
        ax.scatter(costs[mask], returns[mask], s=7, alpha=0.65, color=cmap(k % cmap.N),
                   label=f"{label} ({int(mask.sum())})")
    ax.axvline(cost_limit, color="black", linestyle="--", linewidth=1, label=f"cost limit {cost_limit:g}")
    ax.set_xlabel("episode cost (sum of per-step costs)")
    ax.set_ylabel("episode return (team reward)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=6, markerscale=2)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    plt.close(fig)
    return out


def cost_histogram(raw_costs: np.ndarray, curated_costs: np.ndarray, cost_limit: float, title: str,
                   out: Path) -> Path:
    """Histogram of episode costs, raw and curated, with the limit marked, PNG."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    top = max(float(raw_costs.max()) if raw_costs.size else 1.0, cost_limit * 4, 1.0)
    bins = np.linspace(0.0, top, 41)
    ax.hist(raw_costs, bins=bins, alpha=0.5, color="tab:gray", label=f"raw ({raw_costs.size})")
    ax.hist(curated_costs, bins=bins, alpha=0.7, color="tab:blue", label=f"curated ({curated_costs.size})")
    for k, style in ((1, "--"), (2, ":"), (4, "-.")):
        ax.axvline(k * cost_limit, color="black", linestyle=style, linewidth=1,
                   label=f"{k}x limit ({k * cost_limit:g})" if k > 1 else f"cost limit {cost_limit:g}")
    ax.set_xlabel("episode cost")
    ax.set_ylabel("episodes")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    plt.close(fig)
    return out
