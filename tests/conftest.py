"""Test-wide settings: no test may touch the real home directory."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _isolated_mosdb_home(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MOSDB_HOME", str(tmp_path_factory.mktemp("mosdb_home")))
    monkeypatch.delenv("MOSDB_MIRROR", raising=False)


@pytest.fixture
def lock_holder():
    """Start a second process that holds ``mosdb.locks.folder_lock(path)`` until the test ends."""
    import subprocess
    import sys

    holders = []

    def hold(path):
        code = ("import time; from pathlib import Path; from mosdb.locks import folder_lock\n"
                f"with folder_lock(Path({str(path)!r}), 'x'):\n"
                "    print('locked', flush=True); time.sleep(60)")
        holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        holders.append(holder)
        assert holder.stdout.readline().strip() == "locked"
        return holder

    yield hold
    for holder in holders:
        holder.kill()
        holder.wait()
