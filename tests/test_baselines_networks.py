"""Shared networks: PID Lagrangian against a hand computation, ensembles, VAE, MMD, dropout."""

from __future__ import annotations

import math

import pytest
import torch

from baselines.bear_lag import mmd
from baselines.networks import (
    VAE,
    EnsembleDoubleQCritic,
    EnsembleMLP,
    EnsembleQCritic,
    PIDLagrangian,
    SquashedGaussianActor,
    dropout,
    soft_update,
)


def test_pid_controller_against_hand_computation():
    pid = PIDLagrangian(kp=0.1, ki=0.003, kd=0.001, threshold=2.0)
    # step 1: e = mean(3, 5) - 2 = 2; I = max(0, 0 + 2) = 2; D = max(0, 2 - 0) = 2
    assert pid.control(torch.tensor([3.0, 5.0])) == pytest.approx(0.1 * 2 + 0.003 * 2 + 0.001 * 2)
    # step 2: e = 3 - 2 = 1; I = 3; D = max(0, 1 - 2) = 0
    assert pid.control(torch.tensor([3.0])) == pytest.approx(0.1 * 1 + 0.003 * 3)
    # step 3: e = 0 - 2 = -2; I = max(0, 3 - 2) = 1; D = 0; P term uses max(0, e) = 0
    assert pid.control(torch.tensor([0.0, 0.0])) == pytest.approx(0.003 * 1)
    # step 4: e = -2; I = max(0, 1 - 2) = 0 -> multiplier 0 (never negative)
    assert pid.control(torch.tensor([0.0])) == 0.0
    state = pid.state_dict()
    again = PIDLagrangian(0.1, 0.003, 0.001, 2.0)
    again.load_state_dict(state)
    assert again.control(torch.tensor([4.0])) == pid.control(torch.tensor([4.0]))


def test_ensemble_members_are_independent_mlps():
    torch.manual_seed(0)
    net = EnsembleMLP(5, [8, 8], 1, members=3)
    assert sum(p.numel() for p in net.parameters()) == 3 * ((5 * 8 + 8) + (8 * 8 + 8) + (8 + 1))
    x = torch.randn(4, 5)
    out = net(x)
    assert out.shape == (3, 4, 1)
    w, b = net.weights, net.biases
    member1 = torch.relu(torch.relu(x @ w[0][1] + b[0][1]) @ w[1][1] + b[1][1]) @ w[2][1] + b[2][1]
    torch.testing.assert_close(out[1], member1)
    assert all(p.abs().max() <= 1 / math.sqrt(p.shape[1]) for p in w)  # nn.Linear's init bound


def test_critic_shapes_and_minimum():
    obs, act = torch.randn(7, 4), torch.randn(7, 2)
    q = EnsembleQCritic(4, 2, [16], num_q=2)
    qmin, qs = q.predict(obs, act)
    assert qs.shape == (2, 7) and torch.equal(qmin, qs.min(0).values)
    v = EnsembleQCritic(4, 0, [16], num_q=2)
    assert v(obs).shape == (2, 7)
    dq = EnsembleDoubleQCritic(4, 2, [16], num_q=2)
    m1, m2, q1, q2 = dq.predict(obs, act)
    assert q1.shape == q2.shape == (2, 7) and torch.equal(m1, q1.min(0).values) and torch.equal(m2, q2.min(0).values)


def test_vae_and_actor_shapes():
    vae = VAE(4, 3, 16, 6)
    recon, mean, std = vae(torch.randn(5, 4), torch.rand(5, 3))
    assert recon.shape == (5, 3) and mean.shape == std.shape == (5, 6) and recon.abs().max() <= 1
    z = vae.decode(torch.randn(2, 10, 4))
    assert z.shape == (2, 10, 3)
    g = torch.Generator().manual_seed(0)
    a1 = vae.decode(torch.zeros(3, 4), generator=g)
    a2 = vae.decode(torch.zeros(3, 4), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(a1, a2)
    actor = SquashedGaussianActor(4, 3, [16, 16])
    a, logp = actor(torch.randn(5, 4))
    assert a.shape == (5, 3) and logp.shape == (5,) and a.abs().max() < 1


def test_mmd_is_small_for_equal_sets_and_larger_apart():
    x = torch.randn(4, 10, 2)
    assert mmd(x, x, sigma=1.0).max() < 1e-2
    assert (mmd(x, x + 3.0, sigma=1.0) > 0.5).all()


def test_dropout_keeps_the_expected_fraction_and_scales():
    torch.manual_seed(0)
    x = torch.ones(200_000)
    y = dropout(x, 0.1, training=True)
    kept = (y > 0).float().mean().item()
    assert abs(kept - 0.9) < 0.005
    assert torch.allclose(y[y > 0], torch.tensor(1 / 0.9))
    assert dropout(x, 0.1, training=False) is x


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16, torch.float16])
@pytest.mark.parametrize("p", [0.1, 0.5])
def test_keep_mask_keeps_one_minus_p_in_every_dtype(dtype, p):
    from mosdb.offline.transformer import keep_mask

    torch.manual_seed(0)
    mask = keep_mask(torch.empty(400_001, dtype=dtype), p)  # odd size: the last draw word is partly used
    assert mask.dtype == dtype and set(mask.unique().tolist()) == {0.0, 1.0}
    # 400k Bernoulli(1 - p) draws: the kept fraction is within 5 standard deviations of 1 - p
    assert abs(mask.float().mean().item() - (1 - p)) < 5 * (p * (1 - p) / 400_001) ** 0.5
    halves = mask[: 200_000].float().mean() - mask[200_000 : 400_000].float().mean()
    assert abs(halves.item()) < 0.01  # no position-dependent pattern from reusing words


def test_soft_update():
    a, b = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    expected = 0.25 * b.weight.detach() + 0.75 * a.weight.detach()
    soft_update(a, b, 0.25)
    torch.testing.assert_close(a.weight.detach(), expected)
