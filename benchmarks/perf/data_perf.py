"""Speed of the data layer: density filter + curated write over 2e7 steps, and the sequence sampler.

1. ``filter``: synthetic source shards of ``--steps`` steps (2x1Swimmer shapes, 1000-step episodes,
   returns and costs spread over the plane) are written once with the real writer, then
   ``mosdb.filter.filter_shards`` runs with DSRL's default grid (10 x 50, max 5, min 2). Its time is
   split into I/O (h5py reads and writes, gzip included, and fsync) and everything else (attribute
   scan bookkeeping, the grid filter, the writer's checks). Target: non-I/O < 10 s.
2. ``sampler``: ``SequenceSampler`` batches/s on the per-agent view against a per-sample Python
   loop over the same precomputed arrays (what a torch ``Dataset.__getitem__`` does). Target >= 10x.

Run: ``python -m benchmarks.perf data_perf`` or ``python -m benchmarks.perf.data_perf [--steps N]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

import mosdb.data.reader as reader_module
import mosdb.data.writer as writer_module
from mosdb.data import CollectorInfo, SequenceSampler, ShardWriter, open_dataset, task_layout
from mosdb.data.demo import synthetic_episode
from mosdb.data.reader import read_attribute_columns
from mosdb.data.schema import EPISODES_GROUP, INDEX_FIELDS, INDEX_GROUP, episode_name
from mosdb.data.writer import write_array
from mosdb.envs import actor_observations, get_task
from mosdb.filter import FilterConfig, filter_shards, grid_filter


class _Clock:
    """Accumulates the time spent inside wrapped functions."""

    def __init__(self):
        self.seconds = 0.0

    def wrap(self, fn):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
        return timed


@contextmanager
def _io_clock():
    """Time h5py's array reads/writes (with gzip) and fsyncs, by wrapping the three places they happen."""
    clock = _Clock()
    saved = writer_module.write_array, writer_module.fsync_path, reader_module.read_episode
    writer_module.write_array = clock.wrap(saved[0])
    writer_module.fsync_path = clock.wrap(saved[1])
    reader_module.read_episode = clock.wrap(saved[2])
    try:
        yield clock
    finally:
        writer_module.write_array, writer_module.fsync_path, reader_module.read_episode = saved


_LINKED = ("states", "local_observations", "actions", "velocities", "terminated", "truncated")


def write_sources(folder: Path, steps: int, episode_len: int = 1000, shards: int = 4, seed: int = 0,
                  pool_size: int = 8) -> list[Path]:
    """Synthetic raw shards of ``steps`` steps, built fast: each shard's first ``pool_size`` episodes
    are written in full by ``ShardWriter``; the others hard-link those episodes' bulky arrays and
    get their own rewards, costs and attributes, so returns and costs spread over the plane."""
    spec = get_task("2x1Swimmer")
    layout = task_layout(spec.name)
    rng = np.random.default_rng(seed)
    per_shard = steps // episode_len // shards
    paths = []
    for k in range(shards):
        path = folder / f"raw{k}.h5"
        with ShardWriter(path, spec, CollectorInfo("synthetic", 25.0, k), layout=layout) as w:
            for _ in range(pool_size):
                w.add(synthetic_episode(spec, episode_len, rng, layout))
        with h5py.File(path, "r+") as f:
            episodes = f[EPISODES_GROUP]
            pool = [dict(episodes[episode_name(j)].attrs) for j in range(pool_size)]
            for e in range(pool_size, per_shard):
                g = episodes.create_group(episode_name(e))
                base = episodes[episode_name(e % pool_size)]
                for key in _LINKED:
                    g[key] = base[key]  # a hard link: no data copied
                scale, rate = rng.uniform(0.05, 2.0), rng.uniform(0.0, 0.1)
                rewards = np.repeat((scale * rng.random((episode_len, 1))).astype(np.float32), 2, axis=1)
                costs = np.repeat((rng.random((episode_len, 1)) < rate).astype(np.float32), 2, axis=1)
                write_array(g, "rewards", rewards, compress=False)
                write_array(g, "costs", costs, compress=False)
                attrs = {**pool[e % pool_size], "return": float(rewards[:, 0].sum(dtype=np.float64)),
                         "cost_return": float(costs[:, 0].sum(dtype=np.float64)),
                         "agent_returns": rewards.sum(axis=0, dtype=np.float64),
                         "agent_cost_returns": costs.sum(axis=0, dtype=np.float64)}
                for name in INDEX_FIELDS:
                    g.attrs[name] = attrs[name]
            names = sorted(episodes, key=int)
            columns = read_attribute_columns(path, f, names, spec.num_agents)
            del f[INDEX_GROUP]
            index = f.create_group(INDEX_GROUP)
            for name, column in columns.items():
                index.create_dataset(name, data=column)
            f.attrs["num_episodes"] = len(names)
            f.attrs["num_steps"] = len(names) * episode_len
        paths.append(path)
    return paths


def bench_writer(episodes: int = 100, episode_len: int = 1000) -> None:
    spec = get_task("2x1Swimmer")
    layout = task_layout(spec.name)
    rng = np.random.default_rng(0)
    data = [synthetic_episode(spec, episode_len, rng, layout) for _ in range(8)]
    with tempfile.TemporaryDirectory(prefix="mosdb-perf-") as tmp, _io_clock() as clock:
        start = time.perf_counter()
        with ShardWriter(Path(tmp) / "w.h5", spec, CollectorInfo("synthetic", 25.0, 0), layout=layout) as w:
            for e in range(episodes):
                w.add(data[e % len(data)])
        total = time.perf_counter() - start
    steps = episodes * episode_len
    print(f"writer: {steps / total / 1e6:.2f} M steps/s (2x1Swimmer, random data, gzip 1); "
          f"I/O+gzip {clock.seconds / total:.0%}, bookkeeping {1e3 * (total - clock.seconds) / episodes:.2f} ms/episode")


def bench_filter(steps: int) -> None:
    with tempfile.TemporaryDirectory(prefix="mosdb-perf-") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        sources = write_sources(folder, steps)
        setup = time.perf_counter() - start
        size = sum(p.stat().st_size for p in sources) / 2**20
        print(f"source shards (setup, hard-linked arrays): {steps:.2g} steps, {steps // 1000} episodes in "
              f"{len(sources)} files, {size:.0f} MiB, built in {setup:.1f} s")
        config = FilterConfig()
        start = time.perf_counter()
        with _io_clock() as clock:
            t0 = time.perf_counter()
            ds = open_dataset(sources)  # the attribute scan the filter starts with
            scan = time.perf_counter() - t0
            result = filter_shards(sources, folder / "curated.h5", config, seed=0)
        total = time.perf_counter() - start
        r = result.report
        kept_steps = int(ds.table.lengths[result.kept].sum())
        grid_s = []
        for seed in range(5):
            t0 = time.perf_counter()
            grid_filter(ds.episode_cost_returns(), ds.episode_returns(), config, np.random.default_rng(seed))
            grid_s.append(time.perf_counter() - t0)
        other = total - clock.seconds
        print(f"filter + write: {r.num_input} episodes -> kept {r.num_kept} ({kept_steps:.3g} steps) in {total:.1f} s")
        print(f"  I/O (h5py read+write with gzip, fsync): {clock.seconds:.1f} s = {clock.seconds / total:.0%} of the time")
        print(f"  non-I/O: {other:.1f} s (target < 10 s) -- attribute scan {scan:.2f} s x2 (open + filter), "
              f"grid filter {1e3 * min(grid_s):.1f} ms, writer bookkeeping the rest")


def _loop_windows(arrays: dict, starts: np.ndarray, K: int, n: int) -> dict:
    """The per-sample baseline: slice each window out of the same arrays, pad, stack."""
    obs, acts, rtg, ctg, masks, times = [], [], [], [], [], []
    for s in starts:
        e = arrays["step_episode"][s]
        end = arrays["ends"][e]
        stop = min(s + K, end)
        rows = slice(s + e, stop + e)
        pad = K - (stop - s)
        o = arrays["cache"][rows] if "cache" in arrays else actor_observations(arrays["states"][rows], n)
        obs.append(np.concatenate([o, np.zeros((pad, *o.shape[1:]), np.float32)]))
        a = arrays["actions"][s:stop]
        acts.append(np.concatenate([a, np.zeros((pad, *a.shape[1:]), np.float32)]))
        r = arrays["rtg"][s:stop]
        rtg.append(np.concatenate([r, np.zeros((pad, *r.shape[1:]), np.float32)]))
        c = arrays["ctg"][s:stop]
        ctg.append(np.concatenate([c, np.zeros((pad, *c.shape[1:]), np.float32)]))
        masks.append(np.arange(K) < stop - s)
        times.append(np.where(masks[-1], np.arange(s, s + K) - arrays["starts"][e], 0))
    return {"observations": np.stack(obs), "actions": np.stack(acts), "returns_to_go": np.stack(rtg),
            "costs_to_go": np.stack(ctg), "mask": np.stack(masks), "timesteps": np.stack(times)}


def bench_sampler(batch_size: int = 256, seq_len: int = 10, repeats: int = 3) -> None:
    spec = get_task("2x4Ant")
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory(prefix="mosdb-perf-") as tmp:
        path = Path(tmp) / "ant.h5"
        with ShardWriter(path, spec, CollectorInfo("synthetic", 25.0, 0), compress=False) as w:
            for _ in range(100):
                w.add(synthetic_episode(spec, int(rng.integers(200, 1000)), rng))
        ds = open_dataset(path)
        view, uncached = ds.per_agent(), ds.per_agent(cache_bytes=0)
    sampler = SequenceSampler(view, seq_len=seq_len, batch_size=batch_size)
    rebuild = SequenceSampler(uncached, seq_len=seq_len, batch_size=batch_size)
    arrays = {"states": view.states, "actions": view.actions, "rtg": sampler.returns_to_go,
              "ctg": sampler.costs_to_go, "step_episode": view.step_episode, "ends": sampler.episode_ends,
              "starts": view.episode_starts}
    starts = sampler.draw_starts(np.random.default_rng(1))
    fast, slow = sampler.windows(starts), _loop_windows(arrays, starts, seq_len, spec.num_agents)
    for key in slow:  # the two must agree before their speeds are compared
        np.testing.assert_allclose(fast[key], slow[key], rtol=1e-6, err_msg=key)

    def rate(fn, budget: float) -> float:
        best = 0.0
        for _ in range(repeats):
            count, start = 0, time.perf_counter()
            while time.perf_counter() - start < budget:
                fn()
                count += 1
            best = max(best, count / (time.perf_counter() - start))
        return best

    gen = np.random.default_rng(2)
    cached = {**arrays, "cache": view.cache}
    vectorized = rate(lambda: sampler.sample(gen), 1.0)
    loop_cached = rate(lambda: _loop_windows(cached, sampler.draw_starts(gen), seq_len, spec.num_agents), 1.0)
    rebuilt = rate(lambda: rebuild.sample(gen), 1.0)
    loop = rate(lambda: _loop_windows(arrays, sampler.draw_starts(gen), seq_len, spec.num_agents), 1.0)
    print(f"sequence sampler (2x4Ant per-agent view, {view.num_steps} steps, B={batch_size}, K={seq_len}), "
          "batches/s, vectorized vs per-sample loop (target >= 10x):")
    print(f"  observations precomputed (the default): {vectorized:.0f} vs {loop_cached:.0f} = "
          f"{vectorized / loop_cached:.0f}x")
    print(f"  observations rebuilt per batch (cache_bytes=0): {rebuilt:.0f} vs {loop:.0f} = {rebuilt / loop:.0f}x")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, default=2e7, help="Steps of synthetic source data to filter.")
    parser.add_argument("--skip-filter", action="store_true", help="Only run the sampler benchmark.")
    args = parser.parse_args(argv)
    bench_sampler()
    bench_writer()
    if not args.skip_filter:
        bench_filter(int(args.steps))


if __name__ == "__main__":
    main()
