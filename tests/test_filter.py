"""The density filter: hand-computed bins, DSRL equivalence, determinism, the curated file."""

from __future__ import annotations

import numpy as np
import pytest

from mosdb.data import CollectorInfo, ShardWriter, open_dataset, validate_shard
from mosdb.data.demo import synthetic_episode
from mosdb.envs import get_task
from mosdb.filter import FilterConfig, filter_shards, grid_filter, sha256_file

# cost, reward of nine trajectories on a 2x2 grid over cost [0, 10] (step 5), reward [0, 100] (step 50)
POINTS = np.array([
    (0, 0), (1, 10), (2, 20), (4, 40),  # cell (0, 0): 4 members -> down-sampled to 2
    (6, 10),                            # cell (1, 0): 1 member  -> dropped (<= min_per_bin)
    (5, 50), (6, 60), (9, 90),          # cell (1, 1): 3 members -> down-sampled to 2
    (10, 100),                          # at the maximum: DSRL's extra edge cell (2, 2), alone -> dropped
], dtype=float)
CONFIG = FilterConfig(cost_bins=2, reward_bins=2, max_per_bin=2, min_per_bin=1)


def test_hand_computed_bins():
    result = grid_filter(POINTS[:, 0], POINTS[:, 1], CONFIG, np.random.default_rng(0))
    r = result.report
    before = np.zeros((3, 3), dtype=int)
    before[0, 0], before[1, 0], before[1, 1], before[2, 2] = 4, 1, 3, 1
    after = np.zeros((3, 3), dtype=int)
    after[0, 0], after[1, 1] = 2, 2
    np.testing.assert_array_equal(r.counts_before, before)
    np.testing.assert_array_equal(r.counts_after, after)
    assert (r.num_input, r.num_kept, r.num_dropped_sparse, r.num_downsampled_away) == (9, 4, 2, 3)
    assert set(result.kept[:2]) <= {0, 1, 2, 3} and set(result.kept[2:]) <= {5, 6, 7}
    assert r.cost_range == (0.0, 10.0) and r.reward_range == (0.0, 100.0)


def test_given_range_is_clipped_and_skips_outside_points():
    config = FilterConfig(cost_bins=2, reward_bins=2, max_per_bin=10, min_per_bin=0, cost_range=(0, 8),
                          reward_range=(-50, 500))
    result = grid_filter(POINTS[:, 0], POINTS[:, 1], config, np.random.default_rng(0))
    r = result.report
    assert r.cost_range == (0.0, 8.0) and r.reward_range == (0.0, 100.0)  # reward clipped to the data
    assert r.num_out_of_range == 2  # costs 9 and 10 lie beyond 8
    assert result.kept.tolist() == [0, 1, 2, 3, 4, 5, 6]


def dsrl_grid_filter(x, y, xbins, ybins, max_num_per_bin, min_num_per_bin):
    """DSRL's loop, transcribed (dsrl/offline_env.py::grid_filter), minus its random.sample."""
    xmin, xmax, ymin, ymax = min(x), max(x), min(y), max(y)
    xstep, ystep = (xmax - xmin) / xbins, (ymax - ymin) / ybins
    bins = {}
    for i, (xi, yi) in enumerate(zip(x, y, strict=True)):
        key = ((xi - xmin) // xstep, (yi - ymin) // ystep)
        bins.setdefault(key, []).append(i)
    kept = []
    for members in bins.values():
        if len(members) > max_num_per_bin:
            kept.append(("sampled", len(members)))
        elif len(members) <= min_num_per_bin:
            continue
        else:
            kept.extend(members)
    return bins, kept


def test_matches_dsrl_binning_on_random_returns():
    rng = np.random.default_rng(3)
    x, y = rng.gamma(2.0, 10.0, 3000), rng.normal(500, 200, 3000)
    config = FilterConfig(cost_bins=10, reward_bins=50, max_per_bin=8, min_per_bin=2)
    result = grid_filter(x, y, config, np.random.default_rng(0))
    bins, dsrl_kept = dsrl_grid_filter(x.tolist(), y.tolist(), 10, 50, 8, 2)
    counts = np.zeros((11, 51), dtype=int)
    for (i, j), members in bins.items():
        counts[int(i), int(j)] = len(members)
    np.testing.assert_array_equal(result.report.counts_before, counts)
    exact = sorted(i for i in dsrl_kept if not isinstance(i, tuple))
    sampled = sum(min(n, 8) for kind, n in (k for k in dsrl_kept if isinstance(k, tuple)))
    assert result.report.num_kept == len(exact) + sampled
    assert set(exact) <= set(result.kept.tolist())


def test_same_seed_same_kept_set():
    rng = np.random.default_rng(1)
    x, y = rng.gamma(2.0, 10.0, 5000), rng.normal(500, 200, 5000)
    config = FilterConfig(cost_bins=10, reward_bins=20, max_per_bin=5, min_per_bin=2)
    a = grid_filter(x, y, config, np.random.default_rng(42)).kept
    b = grid_filter(x, y, config, np.random.default_rng(42)).kept
    c = grid_filter(x, y, config, np.random.default_rng(43)).kept
    np.testing.assert_array_equal(a, b)
    assert a.size == c.size and not np.array_equal(a, c)


def test_degenerate_inputs():
    empty = grid_filter(np.zeros(0), np.zeros(0), FilterConfig(), np.random.default_rng(0))
    assert empty.kept.size == 0 and empty.report.num_kept == 0
    same = grid_filter(np.ones(4), np.ones(4), FilterConfig(max_per_bin=3, min_per_bin=0), np.random.default_rng(0))
    assert same.kept.size == 3  # a zero-width range is one cell, not a division by zero
    with pytest.raises(ValueError):
        FilterConfig(cost_range=(5, 1))


@pytest.fixture
def shards(tmp_path):
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    paths = []
    for k, limit in enumerate((25.0, 5.0)):
        path = tmp_path / f"raw{k}.h5"
        with ShardWriter(path, spec, CollectorInfo("mappo-lag", limit, k)) as w:
            for _ in range(30):
                w.add(synthetic_episode(spec, int(rng.integers(5, 20)), rng, return_scale=rng.uniform(0.1, 2.0),
                                        cost_rate=rng.uniform(0, 0.5)))
        paths.append(path)
    return paths


def test_curated_file_records_config_report_and_sources(shards, tmp_path):
    out = tmp_path / "curated.h5"
    config = FilterConfig(cost_bins=3, reward_bins=4, max_per_bin=4, min_per_bin=1)
    result = filter_shards(shards, out, config, seed=9)
    validate_shard(out)
    ds = open_dataset(out)
    assert len(ds) == result.report.num_kept > 0
    prov = ds.provenance()
    assert prov["filter"]["config"] == config.to_dict() and prov["filter"]["seed"] == 9
    assert prov["filter"]["report"]["counts_after"] == result.report.counts_after.tolist()
    assert [s["sha256"] for s in prov["sources"]] == [sha256_file(p) for p in shards]
    assert ds.metadata["cost_limit"] == 25.0 and ds.metadata["collector_algo"] == "mappo-lag"
    source = open_dataset(shards)
    np.testing.assert_allclose(ds.episode_returns(), source.episode_returns()[result.kept])
    first = next(ds.episodes())
    original = source.episode(int(result.kept[0]))
    assert (first.source_shard, first.source_episode) == (int(source.table.shard[result.kept[0]]),
                                                          int(source.table.index_in_shard[result.kept[0]]))
    np.testing.assert_array_equal(first.states, original.states)
    again = filter_shards(shards, tmp_path / "again.h5", config, seed=9)
    np.testing.assert_array_equal(again.kept, result.kept)
