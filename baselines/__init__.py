"""Centralized (CTCE) offline safe RL baselines: BC-All, BC-Safe, BCQ-Lag, BEAR-Lag, CPQ, COptiDICE, CDT.

Each module holds one algorithm (config dataclass, networks, losses); shared networks live in
:mod:`baselines.networks`, shared plumbing in :mod:`baselines.common`, and every algorithm trains
through :func:`mosdb.offline.train` (via :func:`train` here) and acts through the
:class:`mosdb.offline.Policy` protocol.
"""

from __future__ import annotations

from baselines.registry import ALGORITHMS, get_algorithm, load, make_config, train

__all__ = ["ALGORITHMS", "get_algorithm", "load", "make_config", "train"]
