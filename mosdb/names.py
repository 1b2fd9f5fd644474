"""Dataset names: one grammar, a parser and its inverse.

A MOSDB dataset name reads ``mosdb/<task>/<collector>-<cost limit>[-<variant>]-v<version>``, e.g.
``mosdb/2x4Ant/mappo-lag-25-v0`` or ``mosdb/2x4Ant/mixed-25-filtered-v1``:

- ``task``: the task's short name, letters and digits in words joined by ``-`` (``2x4Ant``,
  ``9l8Humanoid``, ``Multi-Point1``); the task sits between slashes, so its hyphens are unambiguous;
- ``collector``: lowercase words joined by ``-`` (``mappo-lag``, ``macpo``, ``mixed``); each word starts
  with a letter, so the first all-digit part is the cost limit;
- ``cost limit``: the collector's cost limit, written canonically (``25``, ``2.5``; no leading zeros, no
  trailing zeros after the point, at most 6 digits before and 5 after it);
- ``variant`` (optional): one lowercase word telling curated data from raw (``filtered``); it may not
  look like a version (``v1``);
- ``version``: an integer from 0, bumped whenever the data under a name changes.

The canonical spelling makes ``str(DatasetName.parse(text)) == text`` for every valid ``text``, so a
name can key a manifest and name a folder (``DatasetName.path``). Modelled on Minari's ``DATASET_ID_RE``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import PurePosixPath

NAMESPACE = "mosdb"
GRAMMAR = "mosdb/<task>/<collector>-<cost limit>[-<variant>]-v<version>"
EXAMPLE = "mosdb/2x4Ant/mappo-lag-25-v0"

_TASK = r"[A-Za-z0-9]+(?:-[A-Za-z0-9]+)*"
_WORD = r"[a-z][a-z0-9]*"
_COLLECTOR = rf"{_WORD}(?:-{_WORD})*"
_COST = r"(?:0|[1-9][0-9]{0,5})(?:\.[0-9]{0,4}[1-9])?"
# A variant spelled like a version (``-v1-v0``) would read as two versions: refuse it.
_VARIANT = rf"(?!v[0-9]+(?:-|$)){_WORD}"
_VERSION = r"0|[1-9][0-9]*"

# Use with ``fullmatch``: with ``match``, a prefix of a longer string would pass.
DATASET_NAME_RE = re.compile(
    rf"{NAMESPACE}/(?P<task>{_TASK})/(?P<collector>{_COLLECTOR})-(?P<cost_limit>{_COST})"
    rf"(?:-(?P<variant>{_VARIANT}))?-v(?P<version>{_VERSION})"
)


class InvalidNameError(ValueError):
    """A string or a field that does not follow the dataset-name grammar."""


def _format_cost(cost_limit: float) -> str:
    """The canonical text of a cost limit: ``25`` rather than ``25.0``; ``repr`` is the shortest exact form."""
    return str(int(cost_limit)) if cost_limit.is_integer() else repr(cost_limit)


@dataclass(frozen=True)
class DatasetName:
    """A parsed dataset name; ``str()`` gives back its canonical text."""

    task: str
    """Task short name, e.g. ``2x4Ant``."""
    collector: str
    """Collector that produced the data, e.g. ``mappo-lag``, ``macpo``, ``mixed``."""
    cost_limit: float
    """Cost limit the collector trained under."""
    version: int = 0
    """Data version, bumped whenever the data under this name changes."""
    variant: str | None = None
    """Optional processing tag, e.g. ``filtered``."""

    def __post_init__(self) -> None:
        # Checked here too, so that every DatasetName, however built, prints as a name that parses back.
        if not re.fullmatch(_TASK, self.task):
            raise InvalidNameError(f"task {self.task!r} must be letters and digits (words joined by '-'), "
                                   "e.g. 2x4Ant or Multi-Point1")
        if not re.fullmatch(_COLLECTOR, self.collector):
            raise InvalidNameError(f"collector {self.collector!r} must be lowercase words joined by '-'")
        if isinstance(self.cost_limit, bool) or not isinstance(self.cost_limit, (int, float)):
            raise InvalidNameError(f"cost limit {self.cost_limit!r} must be a number")
        cost = float(self.cost_limit)
        if not math.isfinite(cost) or not re.fullmatch(_COST, _format_cost(cost)):
            raise InvalidNameError(
                f"cost limit {self.cost_limit!r} must be >= 0 with at most 6 digits before the point and 5 after"
            )
        object.__setattr__(self, "cost_limit", cost)
        if isinstance(self.version, bool) or not isinstance(self.version, int) or self.version < 0:
            raise InvalidNameError(f"version {self.version!r} must be an integer >= 0")
        if self.variant is not None and not re.fullmatch(_VARIANT, self.variant):
            raise InvalidNameError(f"variant {self.variant!r} must be one lowercase word, not like 'v1'")

    @classmethod
    def parse(cls, text: str) -> DatasetName:
        """Parse ``text``; raises :class:`InvalidNameError` naming the grammar when it does not follow it."""
        # fullmatch, not match with ``$``: ``$`` would accept a trailing newline.
        match = DATASET_NAME_RE.fullmatch(text) if isinstance(text, str) else None
        if match is None:
            raise InvalidNameError(f"invalid dataset name {text!r}: expected {GRAMMAR}, e.g. {EXAMPLE}")
        return cls(
            task=match["task"],
            collector=match["collector"],
            cost_limit=float(match["cost_limit"]),
            version=int(match["version"]),
            variant=match["variant"],
        )

    def __str__(self) -> str:
        variant = f"-{self.variant}" if self.variant else ""
        return f"{NAMESPACE}/{self.task}/{self.collector}-{_format_cost(self.cost_limit)}{variant}-v{self.version}"

    @property
    def path(self) -> PurePosixPath:
        """Folder of this dataset, relative to a mirror's root or to the local datasets folder."""
        return PurePosixPath(str(self))
