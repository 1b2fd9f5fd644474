"""The Python API: load_dataset by path, by name, from a mirror, the build hint; DSRL keys; torch datasets."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import mosdb
from mosdb.api import DatasetNotFoundError
from mosdb.data import build_demo_shard
from mosdb.envs.observation import joint_observation
from mosdb.torch_data import SequenceDataset, TransitionDataset


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("api") / "s.h5", task="2x1Swimmer", episodes=4, seed=0,
                            max_steps=30)


def test_readme_python_examples_run(tmp_path, monkeypatch):
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = [part.split("```", 1)[0] for part in section.split("```python\n")[1:]]
    assert len(blocks) == 2  # the library, then the OSRL drop-in (which reuses the first's names)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, "README.md", "exec"), namespace)


def test_load_by_path_and_by_name(shard, tmp_path):
    by_path = mosdb.load_dataset(shard)
    assert by_path.name is None and len(by_path) == 4
    name = "mosdb/2x1Swimmer/mappo-lag-25-lite-v0"
    folder = Path(os.environ["MOSDB_HOME"]) / "datasets" / name
    folder.mkdir(parents=True)
    shutil.copy(shard, folder / "shard-000.h5")
    by_name = mosdb.load_dataset(name, download=False)
    assert by_name.name == name and by_name.num_steps == by_path.num_steps
    shutil.rmtree(folder)


def test_a_missing_name_tries_the_mirror_then_gives_the_build_command(tmp_path):
    (tmp_path / "manifest.json").write_text('{"format": "mosdb-manifest", "format_version": 1, "datasets": []}')
    with pytest.raises(DatasetNotFoundError, match="mosdb build mosdb/2x4Ant/mappo-lag-25-lite-v0"):
        mosdb.load_dataset("mosdb/2x4Ant/mappo-lag-25-lite-v0", mirror=str(tmp_path))
    with pytest.raises(DatasetNotFoundError, match="neither an existing file"):
        mosdb.load_dataset(tmp_path / "nothing.h5")


def test_a_name_is_downloaded_from_a_mirror(shard, tmp_path):
    from mosdb.manifest import build_manifest

    name = "mosdb/2x1Swimmer/mappo-lag-25-lite-v0"
    (tmp_path / "mirror" / name).mkdir(parents=True)
    shutil.copy(shard, tmp_path / "mirror" / name / "shard-000.h5")
    build_manifest(tmp_path / "mirror").manifest.write(tmp_path / "mirror" / "manifest.json")
    ds = mosdb.load_dataset(name, mirror=str(tmp_path / "mirror"))
    assert ds.name == name and len(ds) == 4
    shutil.rmtree(Path(os.environ["MOSDB_HOME"]) / "datasets" / "mosdb")


def test_to_dsrl_joint_is_the_baselines_input(shard):
    ds = mosdb.load_dataset(shard)
    state, joint = ds.to_dsrl(obs="state"), ds.to_dsrl(obs="joint")
    assert state["observations"].shape[1] == 8 and joint["observations"].shape[1] == 20
    np.testing.assert_array_equal(joint["observations"], joint_observation(state["observations"], 2))
    np.testing.assert_array_equal(joint["rewards"], state["rewards"])
    with pytest.raises(ValueError, match="obs must be one of"):
        ds.to_dsrl(obs="local")
    env = ds.make_env()
    assert env.possible_agents == ["agent_0", "agent_1"]


def test_torch_datasets_shapes_determinism_and_workers(shard):
    ds = mosdb.load_dataset(shard)
    seq = next(iter(DataLoader(SequenceDataset(ds.per_agent(), seq_len=5, seed=3), batch_size=6)))
    assert seq["returns_to_go"].shape == (6, 5, 2) and seq["observations"].shape == (6, 5, 2, 10)
    assert seq["mask"].dtype == torch.bool
    again = next(iter(DataLoader(SequenceDataset(ds.per_agent(), seq_len=5, seed=3), batch_size=6)))
    assert torch.equal(seq["returns_to_go"], again["returns_to_go"])
    view = ds.centralized()
    tr = next(iter(DataLoader(TransitionDataset(view, seed=0), batch_size=16)))
    assert tr["observations"].shape == (16, 8) and tr["next_observations"].shape == (16, 8)
    two = DataLoader(TransitionDataset(view, seed=0), batch_size=4, num_workers=2)
    batches = [b for _, b in zip(range(2), two, strict=False)]
    assert not torch.equal(batches[0]["observations"], batches[1]["observations"])  # workers differ
