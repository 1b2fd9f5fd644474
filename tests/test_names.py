"""The dataset-name grammar: parse and str are inverses, and bad names fail with the grammar in the message."""

from __future__ import annotations

import dataclasses

import pytest

from mosdb.names import DatasetName, InvalidNameError

VALID = [
    "mosdb/2x4Ant/mappo-lag-25-v0",
    "mosdb/2x1Swimmer/macpo-0-v3",
    "mosdb/9l8Humanoid/mixed-2.5-v12",
    "mosdb/PointMultiGoal1/mappo-lag-100-filtered-v1",
    "mosdb/6x1HalfCheetah/a2-b3-c-123456.12345-v0",
    "mosdb/Multi-Point1/mappo-lag-25-lite-v0",  # the goal tasks' hyphenated names
]

INVALID = [
    "2x4Ant/mappo-lag-25-v0",  # namespace missing
    "minari/2x4Ant/mappo-lag-25-v0",  # another namespace
    "mosdb/2x4Ant/mappo-lag-v0",  # cost limit missing
    "mosdb/2x4Ant/mappo-lag-25",  # version missing
    "mosdb/2x4Ant/mappo-lag-25-v01",  # version not canonical
    "mosdb/2x4Ant/mappo-lag-025-v0",  # cost limit not canonical
    "mosdb/2x4Ant/mappo-lag-25.0-v0",  # cost limit not canonical
    "mosdb/2x4Ant/mappo-lag-25.50-v0",  # trailing zero
    "mosdb/2x4Ant/Mappo-25-v0",  # collector upper case
    "mosdb/2x4Ant-/mappo-25-v0",  # task ending in a dash
    "mosdb/Multi--Point1/mappo-25-v0",  # empty word in the task
    "mosdb/2x4Ant/mappo-25-v1-v0",  # variant spelled like a version
    "mosdb/2x4Ant/mappo-25-two-words-v0",  # variant of two words
    "mosdb/2x4Ant/25-v0",  # collector missing
    "mosdb/2x4Ant/mappo-lag-25-v0/",  # trailing slash
    "mosdb/2x4Ant/mappo-lag-25-v0\n",
    "",
]


@pytest.mark.parametrize("text", VALID)
def test_parse_and_str_are_inverses(text: str) -> None:
    name = DatasetName.parse(text)
    assert str(name) == text
    assert DatasetName.parse(str(name)) == name


def test_fields() -> None:
    name = DatasetName.parse("mosdb/PointMultiGoal1/mappo-lag-2.5-filtered-v1")
    assert name == DatasetName(
        task="PointMultiGoal1", collector="mappo-lag", cost_limit=2.5, version=1, variant="filtered"
    )
    assert str(name.path) == "mosdb/PointMultiGoal1/mappo-lag-2.5-filtered-v1"
    assert DatasetName("2x4Ant", "macpo", 25).cost_limit == 25.0  # ints are stored as floats
    assert str(DatasetName("2x4Ant", "macpo", 25)) == "mosdb/2x4Ant/macpo-25-v0"
    with pytest.raises(dataclasses.FrozenInstanceError):
        name.task = "other"  # type: ignore[misc]


@pytest.mark.parametrize("text", INVALID)
def test_invalid_names_are_refused_with_the_grammar(text: str) -> None:
    with pytest.raises(InvalidNameError, match="expected mosdb/<task>/<collector>"):
        DatasetName.parse(text)


@pytest.mark.parametrize(
    "fields",
    [
        {"task": "2x4Ant-"},
        {"task": "Multi/Point1"},
        {"collector": "MAPPO"},
        {"cost_limit": -1.0},
        {"cost_limit": float("nan")},
        {"cost_limit": 1e-9},
        {"cost_limit": True},
        {"version": -1},
        {"version": 1.0},
        {"variant": "v2"},
        {"variant": "two-words"},
    ],
)
def test_constructor_refuses_fields_that_would_not_parse_back(fields: dict) -> None:
    base = {"task": "2x4Ant", "collector": "mappo-lag", "cost_limit": 25.0, "version": 0}
    with pytest.raises(InvalidNameError):
        DatasetName(**{**base, **fields})
