"""Export a dataset to Minari (``pip install 'mosdb[minari]'``): one Minari dataset per MOSDB dataset.

Each episode becomes a Minari episode on the centralized view: observations (T + 1, D) in the joint
view MOSDB's baselines use (``obs="state"``: the raw global state) with the final next state last,
joint actions (T, A), team rewards, ``terminations`` / ``truncations``, and the team cost per step in
``infos["cost"]`` (T + 1 values, 0 at the reset, as an env's reset info). The env spec is
:mod:`mosdb.osrl`'s ``MOSDB/<task>-v0``, so ``MinariDataset.recover_environment()`` rebuilds the task.
Minari ids follow MOSDB's names (``mosdb/2x4Ant/mappo-lag-25-lite-v0``: namespace ``mosdb/2x4Ant``).

The dataset is written under a temporary root inside ``root`` and moved into place when complete;
an existing dataset of that id is refused. Read it back with ``MINARI_DATASETS_PATH=root``.
"""

from __future__ import annotations

import os
import shutil
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

MINARI_MISSING = "Minari export needs the minari extra: pip install 'mosdb[minari]'"


@contextmanager
def _datasets_root(root: Path):
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def episode_buffers(ds, obs: str = "joint") -> list:
    """The dataset's episodes as Minari ``EpisodeBuffer`` objects (centralized view)."""
    from minari.data_collector import EpisodeBuffer

    from mosdb.data.summary import DSRL_OBS
    from mosdb.envs.observation import joint_observation

    if obs not in DSRL_OBS:
        raise ValueError(f"obs must be one of {DSRL_OBS}, got {obs!r}")
    view = ds.centralized()
    buffers = []
    for k in range(view.num_episodes):
        start, end = int(view.episode_starts[k]), int(view.episode_starts[k]) + int(view.episode_lengths[k])
        states = np.concatenate([view.observations[start:end], view.next_observations[end - 1:end]])
        if obs == "joint":
            states = joint_observation(states, ds.num_agents)
        length = end - start
        terminated = np.zeros(length, dtype=bool)
        truncated = np.zeros(length, dtype=bool)
        terminated[-1], truncated[-1] = bool(view.terminals[end - 1]), bool(view.timeouts[end - 1])
        costs = np.concatenate([[0.0], view.costs[start:end]]).astype(np.float64)
        buffers.append(EpisodeBuffer(id=k, observations=np.asarray(states, dtype=np.float32),
                                     actions=np.asarray(view.actions[start:end], dtype=np.float32),
                                     rewards=view.rewards[start:end].astype(np.float64).tolist(),
                                     terminations=terminated.tolist(), truncations=truncated.tolist(),
                                     infos={"cost": costs}))
    return buffers


def export_minari(ds, dataset_id: str, root: str | os.PathLike, obs: str = "joint") -> Path:
    """Write ``ds`` as Minari dataset ``dataset_id`` under ``root``; returns its folder."""
    try:
        import minari
    except ImportError as exc:
        raise RuntimeError(MINARI_MISSING) from exc
    import mosdb.osrl

    root = Path(root)
    final = root / dataset_id
    if final.exists():
        raise FileExistsError(f"{final} exists: a Minari dataset {dataset_id} is already there")
    partial = root / f".partial-{os.getpid()}"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        gym_id = mosdb.osrl.env_id(ds.spec.name)
        with _datasets_root(partial), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="`author_email` is set to None")  # no mailbox to give
            minari.create_dataset_from_buffers(
                dataset_id=dataset_id, buffer=episode_buffers(ds, obs), env=gym_id, eval_env=gym_id,
                algorithm_name=str(ds.metadata.get("collector", "")), author="MOSDB",
                code_permalink="https://github.com/mosdb/mosdb",
                description=f"MOSDB dataset {dataset_id} ({ds.spec.name}, centralized {obs} view; team cost "
                            "per step in infos['cost'])",
                requirements=["mosdb"])
        # Namespace metadata files first (kept if already there), then the dataset folder in one rename.
        for meta in partial.rglob("namespace_metadata.json"):
            target = root / meta.relative_to(partial)
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(meta, target)
        final.parent.mkdir(parents=True, exist_ok=True)
        (partial / dataset_id).rename(final)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return final
