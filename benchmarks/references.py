"""Reference policies in every benchmark: zero action and uniform random, with the grid's own protocol.

``mosdb bench`` evaluates both once per (task, episodes, seed) into ``<run>/references/<task>/<policy>.json``
(reused when present), so the report, a pure function of the run folder, can put them beside every
trained policy.
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.results_io import write_json_atomic
from mosdb.offline.reference import REFERENCE_POLICIES

FOLDER = "references"


def reference_path(run_dir: Path, task: str, policy: str) -> Path:
    return Path(run_dir) / FOLDER / task / f"{policy}.json"


def ensure_references(run_dir: Path, task: str, episodes: int, seed: int) -> dict[str, dict]:
    """Evaluate (or reuse) both reference policies on ``task``; returns their records by policy."""
    from mosdb.offline.evaluation import evaluate
    from mosdb.offline.reference import reference_policy

    out = {}
    for name in REFERENCE_POLICIES:
        path = reference_path(run_dir, task, name)
        if path.exists():
            record = json.loads(path.read_text())
            if record["episodes"] == episodes and record["seed"] == seed:
                out[name] = record
                continue
        summary = evaluate(reference_policy(name, task, seed), task, episodes, seed=seed).summary()
        record = {"task": task, "policy": name, "episodes": episodes, "seed": seed,
                  **{k: summary[k] for k in ("return_mean", "return_std", "cost_mean", "cost_std")}}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, record)
        out[name] = record
    return out


def read_references(run_dir: Path) -> dict[str, dict[str, dict]]:
    """{task: {policy: record}} of every reference evaluation stored in a run folder."""
    found: dict[str, dict[str, dict]] = {}
    for path in sorted((Path(run_dir) / FOLDER).glob("*/*.json")):
        record = json.loads(path.read_text())
        found.setdefault(record["task"], {})[record["policy"]] = record
    return found
