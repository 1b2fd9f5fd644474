"""Known answers for the collectors' maths: GAE, the CPO dual cases, the multiplier, the networks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from collectors.buffer import Rollout, gae
from collectors.macpo import Macpo, MacpoConfig, conjugate_gradient, cpo_step
from collectors.mappo_lag import MappoLag, MappoLagConfig
from collectors.networks import Actor, BatchedActors

G, LAM = 0.9, 0.5


def test_gae_matches_hand_computation():
    # One env, 3 steps; the episode ends after step 1 (index 1), so step 1 does not bootstrap.
    r = np.array([1.0, 2.0, 3.0])
    v = np.array([0.5, 1.0, 1.5, 2.0])
    d = np.array([False, True, False])
    d0 = 1 + G * 1.0 - 0.5            # 1.4
    d1 = 2 + 0 - 1.0                  # 1.0 (terminal: no V(s_2))
    d2 = 3 + G * 2.0 - 1.5            # 3.3
    a2 = d2
    a1 = d1                           # the running sum is cut at the episode end
    a0 = d0 + G * LAM * a1            # 1.85
    adv, ret = gae(r, v, d, G, LAM)
    np.testing.assert_allclose(adv, [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(ret, [a0 + 0.5, a1 + 1.0, a2 + 1.5], rtol=1e-6)


def test_gae_vectorised_over_envs_and_agents():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(5, 3, 2)), rng.normal(size=(6, 3, 2))
    d = rng.random((5, 3)) < 0.3
    adv, _ = gae(r, v, d, G, LAM)
    for j in range(3):
        for i in range(2):
            single, _ = gae(r[:, j, i], v[:, j, i], d[:, j], G, LAM)
            np.testing.assert_allclose(adv[:, j, i], single, rtol=1e-5)


def _algo(cls, config, seed=0, cost_limit=25.0):
    config.hidden_size = 16  # small nets: these tests are about the maths, not the width
    torch.manual_seed(seed)
    return cls(config, obs_dim=6, state_dim=4, action_dims=(2, 1), cost_limit=cost_limit, seed=seed)


def _rollout(T=6, N=2, seed=0, dones_at=(2,)):
    rng = np.random.default_rng(seed)
    ro = Rollout.empty(T, N, 2, 6, 4, 2)
    ro.obs[:] = rng.normal(size=ro.obs.shape)
    ro.states[:] = rng.normal(size=ro.states.shape)
    ro.actions[:] = rng.normal(size=ro.actions.shape) * 0.3
    ro.rewards[:] = rng.normal(size=ro.rewards.shape)
    ro.costs[:] = (rng.random(ro.costs.shape[:2]) < 0.5)[..., None].repeat(2, axis=-1)
    ro.dones[list(dones_at)] = True
    return ro


def test_cost_gae_through_the_algorithm_matches_hand_computation():
    # Fresh critics output exactly 0 (zero-gain head) and the normaliser is empty, so V = 0 and
    # GAE returns are plain discounted sums cut at episode ends.
    algo = _algo(MappoLag, MappoLagConfig(gamma=G, gae_lambda=LAM))
    ro = _rollout()
    from collectors.networks import critic_inputs

    batch = algo.agent_batch(ro, 1, critic_inputs(ro.states))
    cost = ro.costs[:, 0, 1].astype(np.float64)
    expected, running = np.zeros(6), 0.0
    for t in range(5, -1, -1):
        running = cost[t] + (0.0 if ro.dones[t, 0] else G * LAM * running)
        expected[t] = running
    np.testing.assert_allclose(batch.cost_returns.numpy().reshape(6, 2)[:, 0], expected, rtol=1e-6)


# -- CPO dual: (q, r, s, c) chosen so each case's numbers can be worked by hand (delta = 0.01) --
DELTA = 0.01
GD, BD = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0])


def test_cpo_case4_no_cost_gradient_is_trpo():
    x, case, lam, nu = cpo_step(GD, BD, q=1.0, r=0.0, s=0.0, c=-0.1, target_kl=DELTA, b_norm_sq=0.0)
    assert case == 4 and nu == 0.0
    assert lam == pytest.approx(math.sqrt(1 / 0.02))
    torch.testing.assert_close(x, GD / (lam + 1e-8))


def test_cpo_case3_whole_trust_region_feasible():
    # B = 2 delta - c^2/s = 0.02 - 1 < 0 with c < 0.
    x, case, lam, nu = cpo_step(GD, BD, q=1.0, r=0.5, s=1.0, c=-1.0, target_kl=DELTA, b_norm_sq=1.0)
    assert case == 3 and nu == 0.0 and lam == pytest.approx(7.0710678)


def test_cpo_case2_feasible_constraint_binds():
    # A = 1 - 0.25 = 0.75, B = 0.02 - 0.0025 = 0.0175, r/c = 10: L_A = [0, 10], L_B = [10, inf).
    # lam_a = sqrt(A/B) = 6.5465, lam_b = 10; f_a = -0.5(A/lam_a + B lam_a) - r c / s = -0.13956 > f_b = -0.15.
    x, case, lam, nu = cpo_step(GD, BD, q=1.0, r=-0.5, s=1.0, c=-0.05, target_kl=DELTA, b_norm_sq=1.0)
    assert case == 2
    assert lam == pytest.approx(math.sqrt(0.75 / 0.0175), rel=1e-6)
    assert nu == pytest.approx(lam * -0.05 + 0.5, rel=1e-6)  # (lam c - r) / s = 0.1727
    torch.testing.assert_close(x, (GD + nu * BD) / (lam + 1e-8))


def test_cpo_case2_slack_constraint_gives_nu_zero():
    # r/c = -10: L_A = [0, -10] collapses to 0, so lam_b = sqrt(q / 2 delta) wins and nu = 0.
    _, case, lam, nu = cpo_step(GD, BD, q=1.0, r=0.5, s=1.0, c=-0.05, target_kl=DELTA, b_norm_sq=1.0)
    assert case == 2 and nu == 0.0 and lam == pytest.approx(math.sqrt(50))


def test_cpo_case1_infeasible_but_recoverable():
    # c >= 0 swaps the intervals: L_A = [r/c, inf) = [-10, inf), L_B = [0, -10] -> 0.
    # f_a(6.5465) = -0.11456 + 0.025 beats f_b(0); nu = (lam c - r) / s = 0.8273.
    x, case, lam, nu = cpo_step(GD, BD, q=1.0, r=-0.5, s=1.0, c=0.05, target_kl=DELTA, b_norm_sq=1.0)
    assert case == 1
    assert lam == pytest.approx(6.5465367, rel=1e-6)
    assert nu == pytest.approx(lam * 0.05 + 0.5, rel=1e-6)
    torch.testing.assert_close(x, (GD + nu * BD) / (lam + 1e-8))


def test_cpo_case0_infeasible_recovery_step():
    # c^2 / s = 1 > 2 delta: no point of the trust region is feasible -> pure cost step.
    x, case, lam, nu = cpo_step(GD, BD, q=1.0, r=0.3, s=1.0, c=1.0, target_kl=DELTA, b_norm_sq=1.0)
    assert case == 0 and lam == 0.0
    assert nu == pytest.approx(math.sqrt(0.02 / (1 + 1e-8)))
    torch.testing.assert_close(x, nu * BD)


def test_recovery_update_lowers_the_cost_surrogate():
    # Far over the limit (J_c = 900, d = 5): MACPO's actor step must be the recovery case and must
    # not raise the cost surrogate (the line search accepts only steps that lower it).
    algo = _algo(Macpo, MacpoConfig(num_minibatches=1, fraction_coef=1.0), cost_limit=5.0)
    algo.episode_cost = 900.0
    ro = _rollout(T=20, N=2)
    from collectors.networks import critic_inputs

    batch = algo.agent_batch(ro, 0, critic_inputs(ro.states))
    factor = torch.ones(batch.obs.shape[0])

    def cost_surrogate():
        with torch.no_grad():
            logp, _ = algo.actors[0].log_prob_entropy(batch.obs, batch.actions)
            return float((torch.exp(logp - batch.old_log_probs) * batch.cost_advantages).mean())

    before = cost_surrogate()
    idx = torch.arange(batch.obs.shape[0])
    _, case, accepted = algo.cpo_update(0, batch, idx, factor)
    assert case == 0 and accepted
    assert cost_surrogate() < before


def test_conjugate_gradient_solves_spd_system():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(5, 5))
    h = torch.tensor(m @ m.T + 5 * np.eye(5), dtype=torch.float64)
    b = torch.tensor(rng.normal(size=5), dtype=torch.float64)
    x = conjugate_gradient(lambda v: h @ v, b, iters=10)
    torch.testing.assert_close(h @ x, b, rtol=0, atol=1e-4)  # stops once |residual|^2 < 1e-10


@pytest.mark.parametrize("mode", ["dual-ascent", "safepo"])
def test_mappo_lag_multiplier_rises_when_cost_exceeds_limit(mode):
    config = MappoLagConfig(lagrangian=mode, num_epochs=1, num_minibatches=2, lambda_init=0.5,
                            lambda_lr=0.1 if mode == "dual-ascent" else 1e-5)  # 0.1: numbers below
    algo = _algo(MappoLag, config, cost_limit=25.0)
    algo.episode_cost = 30.0
    algo.update(_rollout())
    assert all(lam > 0.5 for lam in algo.lambdas)
    if mode == "dual-ascent":
        assert algo.lambdas[0] == pytest.approx(0.5 + 0.1 * 5 / 25)  # 20% over the limit: 20% of a step
        algo.episode_cost = 900.0
        algo.update(_rollout())
        assert algo.lambdas[0] == pytest.approx(0.52 + 0.1)  # far over: one full step, no more
    high = algo.lambdas[0]
    algo.episode_cost = 0.0  # under the limit: falls, and never below 0
    for _ in range(8):
        algo.update(_rollout())
    assert all(0.0 <= lam < high for lam in algo.lambdas)
    if mode == "dual-ascent":
        assert algo.lambdas == [0.0, 0.0]


def test_safepo_multiplier_barely_moves():
    # The reason for the dual-ascent default: 5 SafePO updates at J_c - d = 975 move lambda by ~5e-4.
    algo = _algo(MappoLag, MappoLagConfig.safepo(), cost_limit=25.0)
    algo.episode_cost = 1000.0
    algo.update(_rollout())
    assert 0.78 < algo.lambdas[0] < 0.78 + 1e-3


def test_batched_actors_match_torch_actors():
    torch.manual_seed(0)
    actors = [Actor(6, 2, 16, 2), Actor(6, 1, 16, 2)]
    for actor in actors:
        for p in actor.parameters():
            p.data += 0.1 * torch.randn_like(p)  # non-trivial LayerNorm affines
    fast = BatchedActors(actors, (2, 1))
    obs = np.random.default_rng(1).normal(size=(4, 2, 6)).astype(np.float32)
    mean = fast.mean(obs)
    with torch.no_grad():
        for i, actor in enumerate(actors):
            ref, std = actor(torch.from_numpy(obs[:, i]))
            np.testing.assert_allclose(mean[:, i, :ref.shape[1]], ref.numpy(), atol=1e-5)
            np.testing.assert_allclose(fast.std[0, i, :ref.shape[1]], std.numpy(), rtol=1e-6)
    assert np.all(mean[:, 1, 1] == 0)  # padded action dim
    fresh_std = Actor(6, 1, 16, 2).std().detach().numpy()
    assert fresh_std == pytest.approx(0.5 / (1 + math.exp(-1)))  # SafePO's initial std 0.366


def test_updates_are_deterministic_for_a_seed():
    def run():
        algo = _algo(Macpo, MacpoConfig(num_minibatches=2))
        algo.update(_rollout())
        return torch.cat([p.detach().reshape(-1) for p in algo.actors[0].parameters()])

    torch.testing.assert_close(run(), run(), rtol=0, atol=0)
