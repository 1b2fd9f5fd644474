"""The collect loop: train one algorithm on one task and stream every episode into shards.

A run folder holds::

    config.json                 RunConfig + algorithm config (reloads to equal objects)
    progress.csv                one row per iteration
    checkpoint.pt               latest full training state (atomically replaced at each snapshot)
    snapshots/policy_<v>.pt     actors after v updates, every ``snapshot_every`` iterations (kept)
    shards/it<a>-<b>.h5         episodes of iterations a..b (+ evaluation of snapshot b)

Iteration i rolls out the policy after i-1 updates. Its finished training episodes carry
``iteration=i`` and ``snapshot_id`` = the newest kept snapshot at or before version i-1 (the episode's
policy is that snapshot trained further, exactly it when ``snapshot_every`` is 1). Every snapshot is
also evaluated with mean actions on ``eval_episodes`` fresh episodes (``deterministic=True``,
``snapshot_id`` exact), so each snapshot and reset seed regenerates its evaluation episodes.

A shard closes at every snapshot, then the checkpoint is written. ``resume`` reloads the checkpoint,
drops shard files it does not list (a ``.tmp`` being written at the crash, or a shard closed just
before the checkpoint), and restarts each env: an env whose episode had not started replays its
seed, so tasks whose episodes end with the iterations (HalfCheetah, Swimmer at 1000-step rollouts)
continue bit-identically; an episode in flight at the snapshot is dropped.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from collectors.buffer import Rollout
from collectors.macpo import Macpo, MacpoConfig
from collectors.mappo_lag import MappoLag, MappoLagConfig
from collectors.networks import Actor, BatchedActors
from collectors.recorder import EpisodeRecorder
from mosdb.data import CollectorInfo, ShardWriter
from mosdb.envs import get_task
from mosdb.envs.registry import TaskSpec
from mosdb.envs.vector import VectorVelocityEnv
from mosdb.locks import folder_lock
from mosdb.seeding import derive_seed, set_seed

ALGORITHMS = {"mappo-lag": (MappoLag, MappoLagConfig), "macpo": (Macpo, MacpoConfig)}
_OWN_FILE = re.compile(r"(it\d{6}-\d{6}\.h5|policy_\d{6}\.pt)(\.tmp)?")
LOCK_FILE = "run.lock"
EVAL_SEED_OFFSET = 10_000  # SafePO's eval envs use seed + 10000


@dataclass
class RunConfig:
    """One collection run (the ``mosdb collect`` options)."""

    task: str
    """Task short name or full id."""
    algo: str
    """``mappo-lag`` or ``macpo``."""
    cost_limit: float = 25.0
    """Episode cost limit d."""
    seed: int = 0
    """The user's seed. The run draws its networks, action noise, update order and training reset
    seeds from :attr:`run_seed`, derived from (seed, algo, cost_limit), so runs at other limits or with
    the other algorithm never replay each other's episodes; evaluation resets use ``seed + 10000``
    for every run, so all runs of one seed are evaluated from the same start states."""
    total_steps: int = 200_000
    """Env steps to train for (rounded up to whole iterations of num_envs x rollout_length). The
    default is the small collection: 20 iterations, a few minutes on 2 cores."""
    num_envs: int = 10
    """Rollout envs stepped in-process (SafePO n_rollout_threads)."""
    rollout_length: int = 1000
    """Steps per env per iteration (SafePO episode_length)."""
    snapshot_every: int = 10
    """Iterations between kept policy snapshots; one shard per snapshot period."""
    eval_episodes: int = 4
    """Deterministic evaluation episodes per snapshot (0: none)."""
    torch_threads: int = 1
    """torch.set_num_threads for this process (1: deterministic and polite on a shared box)."""
    episode_len: int | None = None
    """Override the task's episode length (tiny tests only; None keeps the task's 1000)."""
    fork_from: str | None = None
    """A finished run folder (relative paths are taken from this run's folder) whose final training
    state this run starts from: its networks, optimisers, normalisers and multiplier, under this run's
    cost limit and seeds. Iterations continue the parent's numbering; ``total_steps`` counts this
    run's own steps."""
    fork_iteration: int = 0
    """Iterations the parent had trained when forked (set from the parent's checkpoint)."""

    @property
    def run_seed(self) -> int:
        return derive_seed(self.seed, self.algo, format_cost(self.cost_limit))

    @property
    def iterations(self) -> int:
        """This run's own iterations."""
        return max(1, math.ceil(self.total_steps / (self.num_envs * self.rollout_length)))

    @property
    def last_iteration(self) -> int:
        return self.fork_iteration + self.iterations

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        return cls(**data)


def format_cost(cost_limit: float) -> str:
    """``25`` for 25.0 (the dataset-name spelling), ``2.5`` otherwise."""
    return str(int(cost_limit)) if float(cost_limit).is_integer() else repr(float(cost_limit))


def make_algorithm(run: RunConfig, algo_config, spec: TaskSpec):
    cls, _ = ALGORITHMS[run.algo]
    return cls(algo_config, spec.obs_dims[0], spec.state_dim, spec.action_dims, run.cost_limit, run.run_seed)


def save_config(path: Path, run: RunConfig, algo_config) -> None:
    path.write_text(json.dumps({"run": asdict(run), "algo": algo_config.to_dict()}, indent=2, sort_keys=True))


def load_config(path: Path):
    """(RunConfig, algorithm config) from a run's ``config.json``."""
    data = json.loads(Path(path).read_text())
    run = RunConfig.from_dict(data["run"])
    return run, ALGORITHMS[run.algo][1].from_dict(data["algo"])


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_fork_point(run_dir: str | os.PathLike, run: RunConfig) -> dict:
    """The parent's final checkpoint a fork starts from; refuses an unfinished or mismatched parent."""
    parent = Path(run_dir) / run.fork_from
    ckpt_path = parent / "checkpoint.pt"
    if not ckpt_path.exists():
        raise FileNotFoundError(f"fork parent {parent} has no checkpoint.pt; run it first")
    parent_run, _ = load_config(parent / "config.json")
    ckpt = torch.load(ckpt_path, weights_only=True)
    if ckpt["iteration"] != parent_run.last_iteration:
        raise RuntimeError(f"fork parent {parent} is unfinished ({ckpt['iteration']} of "
                           f"{parent_run.last_iteration} iterations); finish it first")
    if ckpt["iteration"] != run.fork_iteration:
        raise RuntimeError(f"fork parent {parent} ended at iteration {ckpt['iteration']}, "
                           f"but this run expects fork_iteration={run.fork_iteration}")
    if run.fork_iteration % run.snapshot_every:
        raise ValueError(f"fork_iteration ({run.fork_iteration}) must be a multiple of snapshot_every "
                         f"({run.snapshot_every}), so that every episode names a kept snapshot")
    if (parent_run.task, parent_run.algo) != (run.task, run.algo):
        raise ValueError(f"a fork must keep its parent's task and algorithm ({parent_run.task} {parent_run.algo})")
    return ckpt


def load_snapshot(path: str | os.PathLike) -> tuple[BatchedActors, dict]:
    """A kept policy snapshot as batched actors (numpy in, numpy out), plus its metadata (task, algo, version, config)."""
    snap = torch.load(path, weights_only=True)
    cfg = snap["config"]
    actors = [Actor(snap["obs_dim"], d, cfg["hidden_size"], cfg["layer_n"], cfg["std_x_coef"], cfg["std_y_coef"])
              for d in snap["action_dims"]]
    for actor, state in zip(actors, snap["actors"], strict=True):
        actor.load_state_dict(state)
    meta = {k: v for k, v in snap.items() if k != "actors"}
    return BatchedActors(actors, tuple(snap["action_dims"])), meta


class Collector:
    """Runs one :class:`RunConfig` into ``run_dir`` (see the module doc for the layout)."""

    def __init__(self, run: RunConfig, algo_config, run_dir: str | os.PathLike):
        self.run, self.algo_config = run, algo_config
        self.dir = Path(run_dir)
        spec = get_task(run.task)
        self.spec = spec if run.episode_len is None else dataclasses.replace(spec, episode_len=run.episode_len)
        env_actions = "raw" if algo_config.raw_env_actions else "clipped"
        self.info = CollectorInfo(algo=run.algo, cost_limit=float(run.cost_limit), seed=int(run.seed),
                                  extra={"run": asdict(run), "run_seed": run.run_seed, "env_actions": env_actions,
                                         "algo_config": algo_config.to_dict()})
        self.shards_dir, self.snap_dir = self.dir / "shards", self.dir / "snapshots"

    # -- files -------------------------------------------------------------------------------------
    def _shard_path(self, first: int, last: int) -> Path:
        return self.shards_dir / f"it{first:06d}-{last:06d}.h5"

    def _save_snapshot(self, algo, version: int) -> None:
        _atomic_save({"task": self.spec.name, "algo": self.run.algo, "version": version,
                      "obs_dim": self.spec.obs_dims[0], "action_dims": list(self.spec.action_dims),
                      "config": self.algo_config.to_dict(),
                      "actors": [a.state_dict() for a in algo.actors]},
                     self.snap_dir / f"policy_{version:06d}.pt")

    def _prepare_dir(self, resume: bool) -> dict | None:
        """Create the folders; on resume return the checkpoint and drop files it does not list."""
        ckpt_path = self.dir / "checkpoint.pt"
        if resume and ckpt_path.exists():
            ckpt = torch.load(ckpt_path, weights_only=True)
            keep = set(ckpt["shards"])
            for path in self._own_files(self.shards_dir):
                if path.name not in keep:
                    path.unlink()  # a crash's .tmp, or a shard closed after the checkpoint was written
            self._truncate_progress(ckpt["iteration"])
            return ckpt
        if resume:
            # Crashed before its first checkpoint: nothing reusable, start over in place.
            for sub in (self.shards_dir, self.snap_dir):
                for path in self._own_files(sub):
                    path.unlink()
            (self.dir / "progress.csv").unlink(missing_ok=True)
        elif self.dir.exists() and any(p.name != LOCK_FILE for p in self.dir.iterdir()):
            raise FileExistsError(f"{self.dir} is not empty; pass resume=True (--resume) to continue it")
        self.shards_dir.mkdir(parents=True, exist_ok=True)
        self.snap_dir.mkdir(parents=True, exist_ok=True)
        save_config(self.dir / "config.json", self.run, self.algo_config)
        return None

    @staticmethod
    def _own_files(folder: Path) -> list[Path]:
        """The files this runner writes in ``folder`` (shards, snapshots, their .tmp); others are left alone."""
        if not folder.exists():
            return []
        return [p for p in folder.iterdir() if p.is_file() and _OWN_FILE.fullmatch(p.name)]

    def _truncate_progress(self, iteration: int) -> None:
        path = self.dir / "progress.csv"
        if not path.exists():
            return
        with path.open() as f:
            rows = list(csv.DictReader(f))
        keep = [r for r in rows if int(r["iteration"]) <= iteration]
        with path.open("w", newline="") as f:
            if keep:
                writer = csv.DictWriter(f, fieldnames=list(keep[0]))
                writer.writeheader()
                writer.writerows(keep)

    def _log(self, row: dict) -> None:
        path = self.dir / "progress.csv"
        new = not path.exists() or path.stat().st_size == 0
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    # -- episodes ----------------------------------------------------------------------------------
    def evaluate(self, actors: BatchedActors, env: VectorVelocityEnv, seed_state: dict, version: int) -> list:
        """One deterministic episode per eval env, from the next seeds of their streams."""
        obs, info = env.reset_from(seed_state, np.zeros(env.num_envs, dtype=bool))
        recorder = EpisodeRecorder(self.spec.action_dims, deterministic=True)
        recorder.begin(info)
        episodes = []
        while recorder.active.any():
            joint, executed = self._env_actions(env, actors.act(obs, None))
            step = env.step(executed)
            for ep in recorder.record(joint, step, iteration=version, snapshot_id=version):
                episodes.append(ep)
            recorder.active &= ~step.done
            obs = step.observations
        return episodes

    def run_loop(self, resume: bool = False, progress: bool = True, on_iteration=None) -> Path:
        """Train and record until ``total_steps``; returns the run folder.

        ``on_iteration(iteration)`` is called after each iteration's bookkeeping (tests use it to
        simulate a crash).
        """
        run, spec = self.run, self.spec
        torch.set_num_threads(run.torch_threads)
        ckpt = self._prepare_dir(resume)
        if ckpt is not None and ckpt["iteration"] >= run.last_iteration:
            return self.dir
        rng = set_seed(run.run_seed)
        algo = make_algorithm(run, self.algo_config, spec)
        env = VectorVelocityEnv(spec, run.num_envs, seed=run.run_seed)
        eval_env = VectorVelocityEnv(spec, run.eval_episodes, seed=run.seed + EVAL_SEED_OFFSET) \
            if run.eval_episodes > 0 else None
        recorder = EpisodeRecorder(spec.action_dims)
        if ckpt is None:
            start, shards = run.fork_iteration, []
            if run.fork_from is not None:
                algo.load_state_dict(load_fork_point(self.dir, run)["algo"])
                algo.generator.manual_seed(run.run_seed)  # siblings must not share minibatch orders
            obs, info = env.reset()
            eval_state = eval_env.seed_state() if eval_env is not None else None
            self._save_snapshot(algo, start)
        else:
            start, shards = ckpt["iteration"], list(ckpt["shards"])
            algo.load_state_dict(ckpt["algo"])
            rng.bit_generator.state = ckpt["rng"]
            obs, info = env.reset_from(ckpt["env"], np.asarray(ckpt["env_fresh"]))
            eval_state = ckpt["eval_env"]
        recorder.begin(info)
        K, T, N = run.snapshot_every, run.rollout_length, run.num_envs
        rollout = Rollout.empty(T, N, spec.num_agents, spec.obs_dims[0], spec.state_dim, env.max_action_dim)
        rollout.obs[0], rollout.states[0] = obs, info["states"]
        writer = None

        def open_writer(first: int, last: int) -> ShardWriter:
            w = ShardWriter(self._shard_path(first, last), spec, self.info)
            w.open()
            return w

        actors = algo.batched_actors()
        if start == 0 and eval_env is not None:  # a fork's start policy was evaluated by its parent
            writer = open_writer(1, min(K, run.last_iteration))
            for ep in self.evaluate(actors, eval_env, eval_state, 0):
                writer.add(ep)
            eval_state = eval_env.seed_state()

        bar = _progress_bar(run, start, progress)
        try:
            for it in range(start + 1, run.last_iteration + 1):
                tic = time.perf_counter()
                if writer is None:
                    writer = open_writer(it, min(it - 1 - (it - 1) % K + K, run.last_iteration))
                snapshot_id = (it - 1) // K * K
                finished = self.rollout_iteration(actors, env, recorder, rollout, rng, it, snapshot_id, writer, bar)
                collect_s = time.perf_counter() - tic
                stats = algo.update(rollout)
                # SafePO's lag: the costs of this iteration's episodes drive the next update.
                algo.observe_episode_costs([float(ep.costs.mean(axis=1).sum()) for ep in finished])
                rollout.carry_over()
                actors = algo.batched_actors()
                row = {"iteration": it, "steps": it * T * N, "episodes": len(finished),
                       "ep_return": _mean([float(ep.rewards[:, 0].sum()) for ep in finished]),
                       "ep_cost": _mean([float(ep.costs[:, 0].sum()) for ep in finished]),
                       "eval_return": float("nan"), "eval_cost": float("nan"),
                       "collect_s": round(collect_s, 3), "update_s": round(time.perf_counter() - tic - collect_s, 3),
                       **{k: round(v, 6) for k, v in sorted(stats.items())}}
                if it % K == 0 or it == run.last_iteration:
                    self._save_snapshot(algo, it)
                    if eval_env is not None:
                        evals = self.evaluate(actors, eval_env, eval_state, it)
                        eval_state = eval_env.seed_state()
                        for ep in evals:
                            writer.add(ep)
                        row["eval_return"] = _mean([float(ep.rewards[:, 0].sum()) for ep in evals])
                        row["eval_cost"] = _mean([float(ep.costs[:, 0].sum()) for ep in evals])
                    shards.append(writer.close().name)
                    writer = None
                    _atomic_save({"iteration": it, "shards": shards,
                                  "algo": algo.state_dict(), "rng": rng.bit_generator.state,
                                  "env": env.seed_state(), "env_fresh": (recorder.open_lengths() == 0).tolist(),
                                  "eval_env": eval_state}, self.dir / "checkpoint.pt")
                self._log(row)
                if bar is not None:
                    bar.set_postfix(_postfix(row), refresh=False)
                if on_iteration is not None:
                    on_iteration(it)
        finally:
            # A crash leaves the open shard as its .tmp file (what a killed process leaves too).
            if bar is not None:
                bar.close()
            env.close()
            if eval_env is not None:
                eval_env.close()
        return self.dir

    def _env_actions(self, env: VectorVelocityEnv, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bounded joint action to record, joint action sent to the env) for padded per-agent actions."""
        joint = env.joint_actions(np.clip(actions, env.action_low, env.action_high))
        if not self.algo_config.raw_env_actions:
            return joint, joint
        return joint, env.joint_actions(actions)

    def rollout_iteration(self, actors, env, recorder, rollout, rng, it, snapshot_id, writer, bar=None) -> list:
        """Fill ``rollout`` with one iteration of sampled steps, recording finished episodes into ``writer``."""
        obs, finished = rollout.obs[0], []
        for t in range(rollout.steps):
            actions = actors.act(obs, rng)
            joint, executed = self._env_actions(env, actions)
            step = env.step(executed)
            rollout.actions[t] = actions  # the raw sample: its log-prob is what PPO/CPO reweight
            rollout.rewards[t], rollout.costs[t], rollout.dones[t] = step.rewards, step.costs, step.done
            rollout.obs[t + 1], rollout.states[t + 1] = step.observations, step.states
            obs = step.observations
            for ep in recorder.record(joint, step, iteration=it, snapshot_id=snapshot_id):
                writer.add(ep)
                finished.append(ep)
            if bar is not None and (t + 1) % 50 == 0:
                bar.update(50 * env.num_envs)
        if bar is not None:
            bar.update((rollout.steps % 50) * env.num_envs)
        return finished


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def _postfix(row: dict) -> dict:
    out = {"ret": f"{row['ep_return']:.1f}", "cost": f"{row['ep_cost']:.1f}"}
    if "lambda" in row:
        out["lambda"] = f"{row['lambda']:.3f}"
    if "case" in row:
        out["case"] = int(row["case"])
    return out


def _progress_bar(run: RunConfig, start: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    per = run.num_envs * run.rollout_length
    return tqdm(total=run.last_iteration * per, initial=start * per, unit="step", unit_scale=True, dynamic_ncols=True,
                desc=f"{run.task} {run.algo} d={format_cost(run.cost_limit)} s{run.seed}")


def collect(run: RunConfig, algo_config=None, run_dir: str | os.PathLike | None = None, resume: bool = False,
            progress: bool = True, on_iteration=None) -> Path:
    """Train ``run.algo`` on ``run.task`` and record every episode; returns the run folder.

    ``algo_config`` defaults to the algorithm's MOSDB defaults; on resume the saved config wins.
    """
    if run.algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {run.algo!r}; expected one of {sorted(ALGORITHMS)}")
    run_dir = Path(run_dir)
    if resume and (run_dir / "config.json").exists():
        saved_run, saved_config = load_config(run_dir / "config.json")
        # A larger total_steps extends the run (finished or not); anything else stays as saved.
        extended = dataclasses.replace(saved_run, total_steps=max(saved_run.total_steps, run.total_steps))
        if dataclasses.replace(run, total_steps=extended.total_steps) != extended or (
                algo_config is not None and saved_config != algo_config):
            warnings.warn(f"{run_dir}: resuming with the run's saved config.json; the options given now "
                          "differ and are ignored (only a larger --steps is taken, to extend the run)",
                          stacklevel=2)
        if extended != saved_run:
            save_config(run_dir / "config.json", extended, saved_config)
        run, algo_config = extended, saved_config
    if algo_config is None:
        algo_config = ALGORITHMS[run.algo][1]()
    with folder_lock(run_dir / LOCK_FILE, f"collection run {run_dir}", "wait for it to finish"):
        return Collector(run, algo_config, run_dir).run_loop(resume=resume, progress=progress,
                                                             on_iteration=on_iteration)
