"""Test-wide settings: no test may touch the real home directory."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _isolated_mosdb_home(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MOSDB_HOME", str(tmp_path_factory.mktemp("mosdb_home")))
    monkeypatch.delenv("MOSDB_MIRROR", raising=False)
