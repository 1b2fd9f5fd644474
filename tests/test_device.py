"""Device plumbing, checked on the CPU: every algorithm moves all its tensors, batches follow, bf16
stays close to fp32, and an unusable device is refused before any work."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from baselines.registry import ALGORITHMS, get_algorithm, make_config
from mosdb.cli.main import cli
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdb.offline import train
from mosdb.offline.device import resolve_device, to_device
from mosdt.algorithm import MOSDTAlgorithm
from mosdt.config import MOSDTConfig
from tests.test_baselines_algorithms import TINY

TASK = "2x1Swimmer"


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("data") / "swimmer.h5", task=TASK, episodes=6, seed=0,
                            max_steps=40)


def _tensors(algo) -> list[torch.Tensor]:
    found = []
    for value in vars(algo).values():
        if isinstance(value, torch.nn.Module):
            found += list(value.parameters()) + list(value.buffers())
        elif isinstance(value, torch.Tensor):
            found.append(value)
    return found


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="expected one of auto, cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="torch sees no CUDA device"):
            resolve_device("cuda")


def _mosdt_config():
    return MOSDTConfig(task=TASK, embed_dim=16, num_heads=2, seq_len=4, batch_size=4)


@pytest.mark.parametrize("name", [*ALGORITHMS, "mosdt"])
def test_to_moves_every_tensor_and_the_optimizers_keep_them(shard, name):
    """``meta`` stands in for a GPU: any tensor left behind would still be on the CPU."""
    spec, dataset = get_task(TASK), open_dataset(shard)
    if name == "mosdt":
        algo = MOSDTAlgorithm(_mosdt_config(), spec, dataset)
    else:
        algo = get_algorithm(name)(make_config(name, TINY[name]), spec, dataset)
    algo.to("meta")
    assert algo.device == torch.device("meta")
    left = [t.shape for t in _tensors(algo) if t.device.type != "meta"]
    assert not left, f"{name}: tensors left on the CPU: {left}"
    # The optimizers step the moved parameters, all of them.
    optimized = {id(p) for o in algo.optimizers.values() for g in o.param_groups for p in g["params"]}
    assert optimized <= {id(t) for t in _tensors(algo)}


def test_to_device_moves_nested_batches():
    batch = {"a": torch.zeros(2), "b": [torch.ones(1), 3], "c": "text"}
    moved = to_device(batch, torch.device("meta"))
    assert moved["a"].device.type == "meta" and moved["b"][0].device.type == "meta"
    assert moved["b"][1] == 3 and moved["c"] == "text"


def _losses(run_dir) -> np.ndarray:
    lines = (run_dir / "train_log.csv").read_text().splitlines()
    column = lines[0].split(",").index("actor_loss")
    return np.array([float(line.split(",")[column]) for line in lines[1:]])


def test_explicit_cpu_equals_the_default_and_is_recorded(shard, tmp_path):
    config = make_config("bc-all", TINY["bc-all"])
    train(get_algorithm("bc-all"), config, shard, TASK, tmp_path / "default", steps=30, seed=0)
    train(get_algorithm("bc-all"), config, shard, TASK, tmp_path / "cpu", steps=30, seed=0, device="cpu")
    np.testing.assert_array_equal(_losses(tmp_path / "default"), _losses(tmp_path / "cpu"))
    run = json.loads((tmp_path / "cpu" / "run.json").read_text())
    assert run["device"] == "cpu" and run["bf16"] is False


def test_bf16_training_stays_within_two_percent_of_fp32(shard, tmp_path):
    torch.set_num_threads(1)
    config = make_config("bc-all", TINY["bc-all"])
    train(get_algorithm("bc-all"), config, shard, TASK, tmp_path / "fp32", steps=300, seed=0)
    train(get_algorithm("bc-all"), config, shard, TASK, tmp_path / "bf16", steps=300, seed=0, bf16=True)
    fp32, bf16 = _losses(tmp_path / "fp32"), _losses(tmp_path / "bf16")
    assert not np.array_equal(fp32, bf16)  # autocast did run in bfloat16
    assert bf16[-50:].mean() < bf16[:50].mean()  # and it learns
    assert abs(bf16[-50:].mean() - fp32[-50:].mean()) <= 0.02 * abs(fp32[-50:].mean())


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_bench_refuses_cuda_without_a_gpu_before_any_work(shard, tmp_path):
    result = CliRunner().invoke(cli, ["bench", "--algo", "bc-all", "--task", TASK, "--dataset", str(shard),
                                      "--steps", "10", "--eval-every", "10", "--out", str(tmp_path / "run"),
                                      "--device", "cuda", "--quiet"])
    assert result.exit_code != 0 and "torch sees no CUDA device" in result.output
    assert not (tmp_path / "run").exists()


def test_gpu_perf_script_runs_on_the_cpu(tmp_path):
    from benchmarks.perf import gpu_perf

    rows = gpu_perf.main(["--device", "cpu", "--tasks", TASK, "--batches", "8", "--steps", "1", "--warmup", "0",
                          "--episodes", "1", "--bf16", "--json", str(tmp_path / "perf.json")])
    assert [(r["algo"], r["precision"]) for r in rows] == [("cdt", "fp32"), ("cdt", "bf16"), ("mosdt", "fp32"),
                                                            ("mosdt", "bf16")]
    assert all(r["ms_per_step"] > 0 and r["device"] == "cpu" for r in rows)
    assert json.loads((tmp_path / "perf.json").read_text()) == rows
