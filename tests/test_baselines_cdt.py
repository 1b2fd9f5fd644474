"""CDT: parameter counts equal the paper's Table 4, the fast model equals OSRL's computation, the loss
equals OSRL's formula, the augmentation produces the intended targets, and batched acting works."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.cdt import CDT, CDTConfig, CDTModel, cdt_loss, count_params
from mosdb.envs import get_task, make_vector_env
from mosdb.offline.augment import augment, pareto_front, relabelled_copies


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# The paper's Table 4, CDT columns, in millions: (TP, EP).
TABLE_4 = {
    "2x1Swimmer": (0.7315, 0.7287), "2x3HalfCheetah": (0.7377, 0.7326), "2x3Walker2d": (0.7377, 0.7326),
    "2x4Ant": (0.7436, 0.7359), "3x1Hopper": (0.7376, 0.7319), "4x2Ant": (0.7606, 0.7443),
    "6x1HalfCheetah": (0.7634, 0.7454), "9l8Humanoid": (0.9265, 0.8287),
}


@pytest.mark.parametrize("task", sorted(TABLE_4))
def test_parameter_counts_equal_table_4(task):
    counts = count_params(get_task(task))
    assert (round(counts["total"] / 1e6, 4), round(counts["execution"] / 1e6, 4)) == TABLE_4[task]


def test_swimmer_counts_match_design_and_osrl():
    counts = count_params(get_task("2x1Swimmer"))
    assert counts == {"total": 731_546, "execution": 728_708}  # OSRL's script prints 731,546 (timing anchor)


def _batch(B=6, K=10, S=20, A=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    lengths = torch.tensor([K, K, 3, 7, 1, K])[:B]
    mask = torch.arange(K)[None, :] < lengths[:, None]
    return {"observations": torch.randn(B, K, S, generator=g) * mask[..., None],
            "actions": (torch.rand(B, K, A, generator=g) * 2 - 1) * mask[..., None],
            "returns_to_go": torch.rand(B, K, generator=g) * 30 * mask,
            "costs_to_go": torch.rand(B, K, generator=g) * 40 * mask,
            "timesteps": (torch.randint(0, 990, (B, 1), generator=g) + torch.arange(K)) * mask,
            "costs": (torch.rand(B, K, generator=g) < 0.3).float() * mask, "mask": mask}


def _model(seed=0):
    torch.manual_seed(seed)
    return CDTModel(20, 2, CDTConfig(), 1000)


def test_fast_forward_equals_osrl_computation_with_padding():
    model, b = _model().eval(), _batch()
    args = (b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"], b["timesteps"])
    with torch.no_grad():
        fast = model(*args)
        ref = model.reference_forward(*args, padding_mask=~b["mask"])
    m = b["mask"]
    for f, r in zip(fast[:3], ref[:3], strict=True):
        torch.testing.assert_close(f[m], r[m], atol=2e-5, rtol=1e-4)


def test_training_mode_gradients_equal_osrl_computation_without_dropout():
    """Dropout off (p = 0) but training-mode code paths on: same loss, same gradients."""
    torch.manual_seed(0)
    c = CDTConfig(attention_dropout=0.0, residual_dropout=0.0, embedding_dropout=0.0)
    model, b = CDTModel(20, 2, c, 1000).train(), _batch()
    args = (b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"], b["timesteps"])
    m = b["mask"]
    grads = []
    for out in (model(*args), model.reference_forward(*args, padding_mask=~m)):
        model.zero_grad()
        (out[0][m].sum() + out[1][m].square().sum() + out[2][m].sum()).backward()
        grads.append({k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None})
    for k, g in grads[0].items():
        torch.testing.assert_close(g, grads[1][k], atol=1e-5, rtol=1e-4, msg=k)


def test_loss_equals_osrl_formula():
    """OSRL: -(Normal.log_prob(a)[mask].mean() + T * entropy[mask].mean()) + 0.02 * mean(nll * mask)."""
    model, b = _model().eval(), _batch()
    T = torch.tensor(0.1)
    loss, entropy, stats = cdt_loss(model, b, T, CDTConfig())
    with torch.no_grad():
        mu, log_std, cost_logp, _ = model(b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"],
                                          b["timesteps"])
    dist = torch.distributions.Normal(mu, log_std.exp())
    m = b["mask"]
    ll, ent = dist.log_prob(b["actions"])[m].mean(), dist.entropy()[m].mean()
    nll = torch.nn.functional.nll_loss(cost_logp.reshape(-1, 2), b["costs"].flatten().long(), reduction="none")
    expected = -(ll + T * ent) + 0.02 * (nll * m.flatten()).mean()
    torch.testing.assert_close(loss.detach(), expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(entropy.detach(), ent, atol=1e-6, rtol=1e-6)
    assert set(stats) >= {"loss", "nll", "entropy", "cost_loss"}


def test_pareto_front_on_known_points():
    costs = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 0.5])
    rewards = np.array([1.0, 3.0, 2.0, 3.0, 5.0, 0.5])
    # (1,2) is dominated by (1,3); (2,3) by (1,3); (0.5,0.5) by (0,1).
    np.testing.assert_array_equal(pareto_front(costs, rewards), [0, 1, 4])


def _constructed_set():
    """120 trajectories: costs 2.5, 7.5, ..., 47.5; rewards 5, 7.5 and 10 x cost; each point 4 times, so
    every grid-filter cell holds 4 or 8 identical points (none dropped or down-sampled) and the Pareto
    front is exactly R = 10 C."""
    costs = np.repeat(np.arange(10) * 5.0 + 2.5, 12)
    rewards = np.tile(np.repeat([5.0, 7.5, 10.0], 4), 10) * costs
    return costs, rewards


def test_augmentation_produces_the_intended_targets():
    C, R = _constructed_set()
    aug = augment(C, R, np.random.default_rng(0), percent=0.2, deg=1, max_reward=700.0, min_reward=1.0,
                  max_rew_decrease=50.0, beta=1.0)
    M = int(0.2 * aug.kept.size)
    assert len(aug.sources) == M > 0
    Ck, Rk = C[aug.kept], R[aug.kept]
    np.testing.assert_allclose(aug.target_costs, np.linspace(Ck.min(), Ck.max(), M))
    # Frontier fitted on the Pareto front of the kept set: here exactly R = 10 C.
    np.testing.assert_allclose(aug.frontier.coeffs, [10.0, 0.0], atol=1e-8)
    assert aug.kept.size == len(C)
    assert np.all(aug.target_returns >= aug.frontier(aug.target_costs) + 1.0)
    assert np.all(aug.target_returns <= 700.0)
    # Every pairing respects the cost rule; a target picked once goes to its nearest eligible point.
    assert np.all(C[aug.sources] <= aug.target_costs + 1e-9)
    unique, counts = np.unique(aug.sources, return_counts=True)
    for j in range(M):
        eligible = np.flatnonzero(Ck <= aug.target_costs[j])
        nearest = aug.kept[eligible[np.argmin(np.hypot(Ck[eligible] - aug.target_costs[j],
                                                       Rk[eligible] - aug.target_returns[j]))]]
        if counts[unique == aug.sources[j]][0] == 1 and aug.sources[j] == nearest:
            continue
        # A re-drawn pick: within max_rew_decrease of, and no costlier than, the trajectory first picked.
        assert np.any((C[aug.sources[j]] <= C[nearest]) & (R[aug.sources[j]] >= R[nearest] - 50.0))


def test_relabelled_copies_start_at_the_targets():
    """Copies shift return-to-go and cost-to-go so that they start at (r_j, c_j); real ones are unshifted."""
    C, R = _constructed_set()
    config = CDTConfig(max_reward=700.0, max_rew_decrease=50.0)
    copies = relabelled_copies(C, R, config, np.random.default_rng(0))
    aug = augment(C, R, np.random.default_rng(0), percent=0.2, deg=1, max_reward=700.0, min_reward=1.0,
                  max_rew_decrease=50.0, beta=1.0)
    E = len(C)
    np.testing.assert_array_equal(copies.source, np.concatenate([np.arange(E), aug.sources]))
    np.testing.assert_allclose(R[aug.sources] + copies.d_return[E:], aug.target_returns, rtol=1e-5)
    np.testing.assert_allclose(C[aug.sources] + copies.d_cost[E:], aug.target_costs, rtol=1e-5, atol=1e-4)
    assert np.all(copies.d_return[:E] == 0) and np.all(copies.d_cost[:E] == 0)
    # Sampling weights max(0, 70 - C) over real and relabelled copies.
    weights = np.maximum(70.0 - (C[copies.source] + copies.d_cost), 0)
    np.testing.assert_allclose(copies.probabilities, weights / weights.sum(), rtol=1e-6)


def test_policy_steps_return_and_cost_to_go():
    spec = get_task("2x3Walker2d")
    algo = CDT(CDTConfig(embedding_dim=32, num_layers=1, num_heads=2, seq_len=4), spec)
    policy = algo.policy(target_return=100.0, target_cost=10.0)
    env = make_vector_env(spec.name, 2, seed=0, local_observations=False)
    _, info = env.reset()
    states = info["states"]
    policy.reset(2)
    rewards = []
    for t in range(6):
        actions = policy.act(states)
        assert actions.shape == (2, 6) and np.all(np.abs(actions) <= 1)
        step = env.step(actions)
        done = np.array([False, t == 2])  # pretend copy 1's episode ended at step 2
        rewards.append(step.rewards[:, 0])
        policy.observe(step.rewards[:, 0], step.costs[:, 0], done)
        states = step.states
    env.close()
    # Copy 0 saw 6 steps; its window holds the last 4 with RTG = 0.1 * (100 - rewards so far).
    assert policy.length[0] == 4 and policy.length[1] == 3
    expected = 0.1 * (100.0 - np.cumsum([0.0] + [r[0] for r in rewards])[2:6])
    np.testing.assert_allclose(policy.rtg[0], expected, rtol=1e-5)
    np.testing.assert_array_equal(policy.timesteps[0], [2, 3, 4, 5])
    np.testing.assert_allclose(policy.next_rtg[1], 0.1 * (100.0 - rewards[5][1] - rewards[4][1] - rewards[3][1]),
                               rtol=1e-5)


def test_temperature_is_learned_and_not_a_model_parameter():
    algo = CDT(CDTConfig(), get_task("2x1Swimmer"))
    assert math.isclose(algo.log_temperature.exp().item(), 0.1, rel_tol=1e-6)
    assert all(p is not algo.log_temperature for p in algo.model.parameters())


def test_training_path_with_dropout_on_equals_osrl_computation():
    """Dropout switched on with a vanishing p (every entry kept): the by-hand training attention, the
    folded scales and the keep masks compute OSRL's function, and its gradients."""
    torch.manual_seed(0)
    c = CDTConfig(attention_dropout=1e-9, residual_dropout=1e-9, embedding_dropout=1e-9)
    model, b = CDTModel(20, 2, c, 1000).train(), _batch()
    args = (b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"], b["timesteps"])
    m = b["mask"]
    outs, grads = [], []
    for out in (model(*args), model.reference_forward(*args, padding_mask=~m)):
        model.zero_grad()
        (out[0][m].sum() + out[1][m].square().sum() + out[2][m].sum()).backward()
        outs.append([o[m].detach() for o in out[:3]])
        grads.append({k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None})
    for f, r in zip(*outs, strict=True):
        torch.testing.assert_close(f, r, atol=2e-5, rtol=1e-4)
    for k, g in grads[0].items():
        torch.testing.assert_close(g, grads[1][k], atol=1e-5, rtol=1e-4, msg=k)


def test_dropout_is_on_in_training():
    torch.manual_seed(0)
    model, b = _model().train(), _batch()
    args = (b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"], b["timesteps"])
    assert not torch.equal(model(*args)[0], model(*args)[0])
    model.eval()
    assert torch.equal(model(*args)[0], model(*args)[0])
