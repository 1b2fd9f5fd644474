"""MOSDB shards: schema v1, writer, reader, views, samplers and validator (format: ``docs/format.md``).

Importing this package pulls in h5py and numpy only; the task environments are built lazily.
"""

from mosdb.data.reader import Dataset, EpisodeTable, open_dataset
from mosdb.data.samplers import SequenceSampler, TransitionSampler, returns_to_go
from mosdb.data.schema import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SUPPORTED_VERSIONS,
    CollectorInfo,
    Episode,
    ShardError,
    ShardLayout,
    task_layout,
    team_rule,
    team_signal,
)
from mosdb.data.validate import ShardSummary, shard_problems, validate_shard
from mosdb.data.views import CentralizedView, PerAgentView, StepView
from mosdb.data.writer import ShardWriter


def build_demo_shard(*args, **kwargs):
    """See :func:`mosdb.data.demo.build_demo_shard` (imported lazily: it builds an environment)."""
    from mosdb.data.demo import build_demo_shard as build

    return build(*args, **kwargs)


__all__ = [
    "FORMAT_NAME", "FORMAT_VERSION", "SUPPORTED_VERSIONS", "CentralizedView", "CollectorInfo", "Dataset",
    "Episode", "EpisodeTable", "PerAgentView", "SequenceSampler", "ShardError", "ShardLayout", "ShardSummary",
    "ShardWriter", "StepView", "TransitionSampler", "build_demo_shard", "open_dataset", "returns_to_go",
    "shard_problems", "task_layout", "team_rule", "team_signal", "validate_shard",
]
