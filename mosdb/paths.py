"""Where MOSDB keeps data: everything is rooted in ``MOSDB_HOME`` (default ``~/.mosdb``)."""

from __future__ import annotations

import os
from pathlib import Path


def mosdb_home() -> Path:
    """The root folder for datasets and runs; created on first use."""
    root = Path(os.environ.get("MOSDB_HOME", "~/.mosdb")).expanduser()
    root.mkdir(parents=True, exist_ok=True)
    return root


def datasets_dir() -> Path:
    """Folder holding downloaded and collected datasets."""
    path = mosdb_home() / "datasets"
    path.mkdir(parents=True, exist_ok=True)
    return path
