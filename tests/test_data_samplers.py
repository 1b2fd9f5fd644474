"""Samplers against a slow per-sample reference on a tiny dataset of uneven episodes."""

from __future__ import annotations

import numpy as np
import pytest

from mosdb.data import CollectorInfo, SequenceSampler, ShardWriter, TransitionSampler, open_dataset
from mosdb.data.demo import synthetic_episode
from mosdb.envs import actor_observations, get_task

LENGTHS = (1, 3, 7, 12, 5)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    episodes = [synthetic_episode(spec, T, rng, terminated=bool(i % 2)) for i, T in enumerate(LENGTHS)]
    path = tmp_path_factory.mktemp("tiny") / "tiny.h5"
    with ShardWriter(path, spec, CollectorInfo("synthetic", 25.0, 0)) as w:
        for ep in episodes:
            w.add(ep)
    return open_dataset(path), episodes


def reference_window(episodes, start: int, K: int, per_agent: bool) -> dict[str, np.ndarray]:
    """One window, the slow way: locate the episode, then walk K steps."""
    offset = 0
    for ep in episodes:
        if start < offset + ep.length:
            break
        offset += ep.length
    t0 = start - offset
    rows = {k: [] for k in ("observations", "actions", "returns_to_go", "costs_to_go", "rewards", "costs",
                            "timesteps", "mask")}
    for k in range(K):
        t = t0 + k
        if t < ep.length:
            if per_agent:
                obs, act = actor_observations(ep.states[t], 2), np.stack([a[t] for a in ep.actions])
                r, c = ep.rewards[t], ep.costs[t]
                rtg, ctg = ep.rewards[t:].sum(axis=0), ep.costs[t:].sum(axis=0)
            else:
                obs, act = ep.states[t], np.concatenate([a[t] for a in ep.actions])
                r, c = ep.rewards[t, 0], ep.costs[t, 0]
                rtg, ctg = ep.rewards[t:, 0].sum(), ep.costs[t:, 0].sum()
            values = (obs, act, rtg, ctg, r, c, t, True)
        else:
            values = (None,) * 6 + (0, False)
        for key, value in zip(rows, values, strict=True):
            rows[key].append(value)
    out = {}
    for key, values in rows.items():
        filled = [v for v in values if v is not None]
        zero = np.zeros_like(np.asarray(filled[0]))
        out[key] = np.stack([zero if v is None else np.asarray(v) for v in values])
    return out


@pytest.mark.parametrize("per_agent,cache_bytes", [(False, None), (True, None), (True, 0)])
def test_sequence_windows_match_reference(tiny, per_agent, cache_bytes):
    ds, episodes = tiny
    view = ds.per_agent(cache_bytes=cache_bytes) if per_agent else ds.centralized()
    if per_agent:
        assert (view.cache is None) == (cache_bytes == 0)
    K, B = 6, 64
    sampler = SequenceSampler(view, seq_len=K, batch_size=B)
    rng = np.random.default_rng(1)
    starts = sampler.draw_starts(rng)
    batch = sampler.windows(starts)
    n_tail = (2,) if per_agent else ()
    assert batch["observations"].shape == (B, K, *n_tail, 10 if per_agent else 8)
    assert batch["returns_to_go"].shape == (B, K, *n_tail) and batch["mask"].dtype == bool
    for b, s in enumerate(starts):
        ref = reference_window(episodes, int(s), K, per_agent)
        for key, value in ref.items():
            np.testing.assert_allclose(batch[key][b], value, rtol=1e-5, atol=1e-5, err_msg=key)


def test_sample_is_seeded_and_covers_every_step(tiny):
    ds, _ = tiny
    sampler = SequenceSampler(ds.centralized(), seq_len=4, batch_size=2000)
    a, b = sampler.sample(np.random.default_rng(7)), sampler.sample(np.random.default_rng(7))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert np.unique(sampler.draw_starts(np.random.default_rng(0))).size == sum(LENGTHS)


def test_episode_weights(tiny):
    ds, _ = tiny
    view = ds.centralized()
    weights = np.zeros(len(LENGTHS))
    weights[3] = 1.0
    sampler = SequenceSampler(view, seq_len=3, batch_size=500, episode_weights=weights)
    starts = sampler.draw_starts(np.random.default_rng(0))
    first = sum(LENGTHS[:3])
    assert starts.min() >= first and starts.max() < first + LENGTHS[3]
    assert np.unique(starts).size == LENGTHS[3]  # uniform over the episode's steps
    with pytest.raises(ValueError, match="shape"):
        SequenceSampler(view, 3, 8, episode_weights=np.ones(2))
    with pytest.raises(ValueError, match="non-negative"):
        SequenceSampler(view, 3, 8, episode_weights=-np.ones(len(LENGTHS)))


def test_returns_to_go_start_at_the_episode_return(tiny):
    ds, _ = tiny
    view = ds.centralized()
    sampler = SequenceSampler(view, seq_len=1, batch_size=1)
    np.testing.assert_allclose(sampler.returns_to_go[view.episode_starts], ds.episode_returns(), rtol=1e-5)
    np.testing.assert_allclose(sampler.costs_to_go[view.episode_starts], ds.episode_cost_returns(), rtol=1e-5)
    last = view.episode_starts + view.episode_lengths - 1
    np.testing.assert_allclose(sampler.returns_to_go[last], view.rewards[last])


@pytest.mark.parametrize("per_agent", [False, True])
def test_transitions(tiny, per_agent):
    ds, episodes = tiny
    view = ds.per_agent() if per_agent else ds.centralized()
    sampler = TransitionSampler(view, batch_size=32)
    steps = np.arange(view.num_steps)
    batch = sampler.transitions(steps)
    states = np.concatenate([ep.states[:-1] for ep in episodes])
    nexts = np.concatenate([ep.states[1:] for ep in episodes])
    if per_agent:
        states, nexts = actor_observations(states, 2), actor_observations(nexts, 2)
    np.testing.assert_array_equal(batch["observations"], states)
    np.testing.assert_array_equal(batch["next_observations"], nexts)
    np.testing.assert_array_equal(batch["dones"], np.concatenate([ep.terminated for ep in episodes]))
    drawn = sampler.sample(np.random.default_rng(0))
    assert drawn["observations"].shape[0] == 32 and drawn["dones"].shape == (32,)
