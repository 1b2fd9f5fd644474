"""MOSDT training: PSD gradients, per-agent independence, every variant, the shared loop on real data."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdb.offline import config_from_dict, load_algorithm
from mosdt.algorithm import MOSDTAlgorithm, train
from mosdt.config import VARIANTS, MOSDTConfig
from mosdt.losses import distillation_loss, supervised_loss
from mosdt.model import MOSDT

TINY = {"embed_dim": 32, "num_heads": 4, "seq_len": 4, "batch_size": 6, "warmup_steps": 5}


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: one thread is several times faster than two on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def humanoid(tmp_path_factory):
    """A small real shard of the one task whose agents differ in action dims (9 and 8)."""
    path = build_demo_shard(tmp_path_factory.mktemp("mosdt") / "h.h5", "9l8Humanoid", episodes=5, seed=0,
                            max_steps=12)
    return open_dataset(path)


def random_batch(model: MOSDT, B: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    n, K, A = model.num_agents, model.cfg.seq_len, model.action_mask.shape[1]
    obs_dim = model.students[0].obs_embed.in_features
    return {"returns": torch.randn(B, n, K, generator=g), "costs": (torch.rand(B, n, K, generator=g) > 0.5).float(),
            "observations": torch.randn(B, n, K, obs_dim, generator=g),
            "actions": (torch.rand(B, n, K, A, generator=g) * 2 - 1) * model.action_mask[None, :, None],
            "timesteps": torch.arange(K).repeat(B, 1), "mask": torch.ones(B, K, dtype=torch.bool)}


def tiny_model(variant: str, task: str = "2x3HalfCheetah") -> MOSDT:
    torch.manual_seed(0)
    cfg = MOSDTConfig(task=task, variant=variant, episode_len=20, **TINY).resolved()
    return MOSDT(cfg, 7, get_task(task).action_dims)


@pytest.mark.parametrize("variant", ["mosdt", "kd"])
def test_psd_gradients_reach_only_the_students(variant):
    model = tiny_model(variant)
    batch = random_batch(model)
    features, student = model.student_forward(batch)
    teacher = model.teacher_forward(batch, features)
    distillation_loss(student, teacher, model.action_mask, batch["mask"], 0.5, 0.5).backward()
    assert all(p.grad is None or not p.grad.any() for p in model.teacher.parameters())
    assert any(p.grad is not None and p.grad.any() for p in model.students.parameters())


@pytest.mark.parametrize("variant,reaches", [("mosdt", True), ("detach", False)])
def test_teacher_loss_reaches_the_students_unless_detached(variant, reaches):
    model = tiny_model(variant)
    batch = random_batch(model)
    features, _ = model.student_forward(batch)
    teacher = model.teacher_forward(batch, features)
    supervised_loss(teacher, batch["actions"], model.action_mask, batch["mask"], torch.zeros(2))[0].backward()
    blocks = model.students[0].blocks.parameters()
    assert any(p.grad is not None and p.grad.any() for p in blocks) == reaches
    assert all(p.grad is not None for p in model.teacher.parameters())


@pytest.mark.parametrize("variant", ["mosdt", "partial-ps", "no-ps"])
def test_student_outputs_come_from_each_agents_own_inputs(variant):
    model = tiny_model(variant, "3x1Hopper").eval()
    batch = random_batch(model)
    moved = {k: v.clone() for k, v in batch.items()}
    for key in ("observations", "actions", "returns", "costs"):
        moved[key][:, 1] += 1.0
    with torch.no_grad():
        a, b = model.student_forward(batch)[1], model.student_forward(moved)[1]
    assert torch.equal(a.mean[:, [0, 2]], b.mean[:, [0, 2]]) and not torch.allclose(a.mean[:, 1], b.mean[:, 1])


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_trains_a_few_steps(variant, humanoid):
    algo = MOSDTAlgorithm(MOSDTConfig(variant=variant, update_steps=4, **TINY), humanoid.spec, humanoid)
    rng = np.random.default_rng(0)
    before = [p.detach().clone() for p in algo.model.students.parameters()]
    for _ in range(4):
        losses = algo.update(algo.sample(rng))
        assert all(np.isfinite(v) for v in losses.values()), losses
    assert ("teacher_loss" in losses) == (variant not in ("no-psd", "kd"))  # kd: its teacher phase is over
    assert ("distill_loss" in losses) == (variant != "no-psd")
    assert any(not torch.equal(p, q) for p, q in zip(before, algo.model.students.parameters(), strict=True))


def test_local_observations_train_and_act(humanoid):
    algo = MOSDTAlgorithm(MOSDTConfig(obs_mode="local", update_steps=2, **TINY), humanoid.spec, humanoid)
    algo.update(algo.sample(np.random.default_rng(0)))
    policy = algo.policy()
    assert policy.view == "local"
    policy.reset(2)
    actions = policy.act(np.zeros((2, 2, algo.model.students[0].obs_embed.in_features), np.float32))
    assert actions.shape == (2, 2, 9) and not actions[:, 1, 8].any()  # agent 1 has 8 action dims


def test_a_few_hundred_steps_lower_the_loss_and_the_run_reloads(tmp_path, humanoid):
    config = MOSDTConfig(task="9l8Humanoid", update_steps=200, learning_rate=1e-3, **TINY)
    run = train(config, humanoid.paths, tmp_path, checkpoint_every=200)
    rows = list(csv.DictReader(open(tmp_path / "train_log.csv")))
    assert len(rows) == 200
    for key in ("loss", "student_loss", "teacher_loss"):
        values = np.array([float(r[key]) for r in rows])
        assert values[-30:].mean() < values[:30].mean() - 0.5, key
    saved = config_from_dict(MOSDTConfig, json.loads((tmp_path / "config.json").read_text()))
    algo = load_algorithm(MOSDTAlgorithm, tmp_path)
    assert saved == algo.config and algo.num_updates == 200 and algo.max_return == pytest.approx(
        float(humanoid.episode_returns().max()))
    obs = np.random.default_rng(0).normal(size=(1, 2, algo.model.students[0].obs_embed.in_features))
    first, again = algo.policy(), algo.policy()
    first.reset(1), again.reset(1)
    np.testing.assert_array_equal(first.act(obs), again.act(obs))
    assert run.steps == 200


def test_losses_match_torch_distributions_on_the_valid_action_dims():
    from torch.distributions import Normal, kl_divergence

    from mosdt.losses import entropy, gaussian_kl, log_prob
    from mosdt.model import PolicyOut

    g = torch.Generator().manual_seed(0)
    p, q = (PolicyOut(torch.zeros(2, 2, 3, 4), torch.randn(2, 2, 3, 4, generator=g),
                      0.3 * torch.randn(2, 2, 3, 4, generator=g)) for _ in range(2))
    mask = torch.tensor([[True, True, True, False], [True] * 4])  # agent 0 has 3 action dims
    a = torch.randn(2, 2, 3, 4, generator=g)
    P, Q = Normal(p.mean, p.log_std.exp()), Normal(q.mean, q.log_std.exp())
    valid = mask[None, :, None]
    torch.testing.assert_close(gaussian_kl(p, q, mask), (kl_divergence(P, Q) * valid).sum(-1))
    torch.testing.assert_close(log_prob(p, a, mask), (P.log_prob(a) * valid).sum(-1))
    torch.testing.assert_close(entropy(p, mask), (P.entropy() * valid).sum(-1))


def test_relation_loss_by_hand():
    from mosdt.losses import relation_loss
    from mosdt.model import PolicyOut

    def out(features):
        f = torch.tensor(features, dtype=torch.float32)[None, :, None, :]  # (B=1, n, K=1, D)
        z = torch.zeros(1, f.shape[1], 1, 1)
        return PolicyOut(f, z, z)

    mask = torch.ones(1, 1, dtype=torch.bool)
    # Students: agents orthogonal (relation 0 off the diagonal); teacher: parallel (relation 1).
    student, teacher = out([[1.0, 0.0], [0.0, 2.0]]), out([[1.0, 1.0], [2.0, 2.0]])
    assert relation_loss(student, teacher, mask).item() == pytest.approx(0.5)  # two off-diagonal 1s of 4
    assert relation_loss(teacher, teacher, mask).item() == pytest.approx(0.0, abs=1e-7)


def test_srsd_adds_the_relation_term(humanoid):
    algo = MOSDTAlgorithm(MOSDTConfig(variant="srsd", update_steps=4, **TINY), humanoid.spec, humanoid)
    losses = algo.update(algo.sample(np.random.default_rng(0)))
    assert "relation_loss" in losses and losses["relation_loss"] >= 0
