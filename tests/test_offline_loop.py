"""The shared training loop: run folder contents, checkpoints, resume, NaN guard, callbacks, pruning."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass

import numpy as np
import pytest
import torch

from mosdb.data import TransitionSampler, build_demo_shard
from mosdb.offline import (
    NaNLossError,
    config_from_dict,
    latest_checkpoint,
    load_algorithm,
    load_checkpoint,
    train,
)

TASK = "2x1Swimmer"


@dataclass
class RegressionConfig:
    seed: int = 0
    update_steps: int = 20
    batch_size: int = 16
    lr: float = 1e-2
    nan_at: int = 0
    """Report a NaN loss at this update (0: never)."""
    betas: tuple = (0.9, 0.999)


class Regression:
    """A minimal Algorithm: linear least squares from state to joint action."""

    name = "regression"
    config_class = RegressionConfig

    def __init__(self, config, spec, dataset=None):
        self.config, self.spec = config, spec
        self.net = torch.nn.Linear(spec.state_dim, sum(spec.action_dims))
        self.optim = torch.optim.Adam(self.net.parameters(), lr=config.lr, betas=config.betas)
        self.updates = 0
        if dataset is not None:
            self.sampler = TransitionSampler(dataset.centralized(), config.batch_size)

    def sample(self, rng):
        b = self.sampler.sample(rng)
        return torch.from_numpy(b["observations"]), torch.from_numpy(b["actions"])

    def update(self, batch):
        obs, act = batch
        loss = ((self.net(obs) - act) ** 2).mean()
        self.optim.zero_grad()
        loss.backward()
        self.optim.step()
        self.updates += 1
        return {"loss": float("nan") if self.updates == self.config.nan_at else loss.item(), "noise": torch.rand(())}

    def policy(self):
        raise NotImplementedError

    def state_dict(self):
        return {"net": self.net.state_dict(), "optim": self.optim.state_dict(), "updates": self.updates}

    def load_state_dict(self, state):
        self.net.load_state_dict(state["net"])
        self.optim.load_state_dict(state["optim"])
        self.updates = state["updates"]


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("data") / "swimmer.h5", task=TASK, episodes=4, seed=0)


def _log(path):
    with open(path / "train_log.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_run_folder(shard, tmp_path):
    result = train(Regression, RegressionConfig(), shard, TASK, tmp_path, checkpoint_every=8)
    assert result.steps == 20 and result.start_step == 0 and result.checkpoint == tmp_path / "checkpoint_20.pt"
    assert sorted(p.name for p in tmp_path.glob("checkpoint_*.pt")) == [
        "checkpoint_16.pt", "checkpoint_20.pt", "checkpoint_8.pt"]
    assert latest_checkpoint(tmp_path) == tmp_path / "checkpoint_20.pt"
    # The resolved config reloads to an equal object (tuples included).
    reloaded = config_from_dict(RegressionConfig, json.loads((tmp_path / "config.json").read_text()))
    assert reloaded == RegressionConfig()
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["algorithm"] == "regression" and run["task"] == TASK and run["steps"] == 20
    rows = _log(tmp_path)
    assert [int(r["step"]) for r in rows] == list(range(1, 21))
    assert set(rows[0]) == {"step", "seconds", "loss", "noise"}
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
    state = torch.load(tmp_path / "checkpoint_8.pt", weights_only=True)
    assert state["step"] == 8 and state["algorithm"]["updates"] == 8
    algo = load_algorithm(Regression, tmp_path)
    assert algo.updates == 20


def test_resume_equals_an_uninterrupted_run(shard, tmp_path):
    straight, parts = tmp_path / "straight", tmp_path / "parts"
    train(Regression, RegressionConfig(), shard, TASK, straight)
    train(Regression, RegressionConfig(), shard, TASK, parts, steps=12, checkpoint_every=5)
    # A crash after step 12's checkpoint would leave log rows past the last checkpoint (10): resume drops them.
    (parts / "latest").write_text("checkpoint_10.pt\n")
    result = train(Regression, RegressionConfig(), shard, TASK, parts, resume=True, checkpoint_every=5)
    assert result.start_step == 10 and result.steps == 20
    a = load_checkpoint(straight / "checkpoint_20.pt")["algorithm"]["net"]
    b = load_checkpoint(parts / "checkpoint_20.pt")["algorithm"]["net"]
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    rows_a, rows_b = _log(straight), _log(parts)
    assert [r["step"] for r in rows_b] == [r["step"] for r in rows_a]
    assert [r["loss"] for r in rows_b] == [r["loss"] for r in rows_a]
    assert [r["noise"] for r in rows_b] == [r["noise"] for r in rows_a]  # torch RNG restored too


def test_resume_refuses_a_different_config(shard, tmp_path):
    train(Regression, RegressionConfig(), shard, TASK, tmp_path, steps=4)
    with pytest.raises(ValueError, match=r"config differs .*\['lr'\]"):
        train(Regression, RegressionConfig(lr=0.5), shard, TASK, tmp_path, resume=True)


def test_resume_accepts_a_knob_added_later_at_its_default(shard, tmp_path):
    import json

    train(Regression, RegressionConfig(), shard, TASK, tmp_path, steps=4, checkpoint_every=2)
    saved = json.loads((tmp_path / "config.json").read_text())
    del saved["lr"]  # as if the run was made before the field existed
    (tmp_path / "config.json").write_text(json.dumps(saved))
    train(Regression, RegressionConfig(), shard, TASK, tmp_path, steps=6, checkpoint_every=2, resume=True)
    with pytest.raises(ValueError, match=r"config differs .*\['lr'\]"):  # not at its default: refused
        train(Regression, RegressionConfig(lr=0.5), shard, TASK, tmp_path, steps=8, resume=True)


def test_nan_loss_stops_with_the_checkpoint_kept(shard, tmp_path):
    with pytest.raises(NaNLossError, match="non-finite loss at step 13") as info:
        train(Regression, RegressionConfig(nan_at=13), shard, TASK, tmp_path, checkpoint_every=5)
    assert info.value.step == 13 and info.value.checkpoint == tmp_path / "checkpoint_10.pt"
    assert "checkpoint_10.pt" in str(info.value)
    assert sorted(p.name for p in tmp_path.glob("checkpoint_*.pt")) == ["checkpoint_10.pt", "checkpoint_5.pt"]
    assert latest_checkpoint(tmp_path) == tmp_path / "checkpoint_10.pt"
    assert _log(tmp_path)[-1]["loss"] == "nan"  # the failing row is logged
    with pytest.raises(NaNLossError, match="no checkpoint had been written yet"):
        train(Regression, RegressionConfig(nan_at=2), shard, TASK, tmp_path / "early", checkpoint_every=5)


def test_callback_runs_at_checkpoints_and_logs_metrics(shard, tmp_path):
    calls = []

    def callback(step, algo, checkpoint):
        assert checkpoint.exists() and load_checkpoint(checkpoint)["step"] == step
        calls.append(step)
        return {"score": float(algo.updates)}

    train(Regression, RegressionConfig(update_steps=17), shard, TASK, tmp_path, eval_every=5, callback=callback,
          keep_checkpoints=2)
    assert calls == [5, 10, 15, 17]
    assert sorted(p.name for p in tmp_path.glob("checkpoint_*.pt")) == ["checkpoint_15.pt", "checkpoint_17.pt"]
    with open(tmp_path / "eval_log.csv", newline="") as fh:
        assert [(int(r["step"]), float(r["score"])) for r in csv.DictReader(fh)] == [
            (5, 5.0), (10, 10.0), (15, 15.0), (17, 17.0)]


def test_dataset_of_another_task_is_refused(shard, tmp_path):
    with pytest.raises(ValueError, match="for task '2x1Swimmer', not '2x3HalfCheetah'"):
        train(Regression, RegressionConfig(), shard, "2x3HalfCheetah", tmp_path)


def test_checkpoint_needs_no_pickle(shard, tmp_path):
    train(Regression, RegressionConfig(update_steps=3), shard, TASK, tmp_path)
    state = load_checkpoint(tmp_path / "checkpoint_3.pt")
    assert state["format"] == "mosdb-offline-checkpoint"
    assert np.random.default_rng().bit_generator.state.keys() == state["numpy_rng"].keys()
    written = json.loads((tmp_path / "config.json").read_text())
    assert asdict(RegressionConfig(update_steps=3)) == written | {"betas": (0.9, 0.999)}
