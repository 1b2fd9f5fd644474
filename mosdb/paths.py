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


HOME_PREFIX = "$MOSDB_HOME/"
"""How a path under ``MOSDB_HOME`` is written into records (run.json, cards), so that no record names
a machine's absolute path and the record stays valid where ``MOSDB_HOME`` lives elsewhere."""


def portable_path(path: str | os.PathLike) -> str:
    """``$MOSDB_HOME/<rest>`` for a path under ``MOSDB_HOME``, else the path as given."""
    resolved = Path(path).expanduser().resolve()
    try:
        return HOME_PREFIX + resolved.relative_to(mosdb_home().resolve()).as_posix()
    except ValueError:
        return str(path)


def expand_path(text: str | os.PathLike) -> Path:
    """The inverse of :func:`portable_path`: ``$MOSDB_HOME/<rest>`` under this machine's ``MOSDB_HOME``."""
    text = str(text)
    if text.startswith(HOME_PREFIX):
        return mosdb_home() / text[len(HOME_PREFIX):]
    return Path(text)
