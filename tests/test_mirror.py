"""The mirror: manifests, and downloads against a real HTTP server on 127.0.0.1 and file:// folders.

The server (stdlib ``http.server`` in a thread) serves a folder, honours ``Range``, and can be told to
cut the connection halfway through a file once, to answer a status, or to ignore ``Range``. No test
reaches the network or the real home directory.
"""

from __future__ import annotations

import hashlib
import json
import logging
import random
import re
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

import h5py
import pytest
from click.testing import CliRunner

from mosdb import mirror
from mosdb.cli.download import download as download_cmd
from mosdb.cli.download import manifest as manifest_cmd
from mosdb.manifest import Manifest, ManifestError, build_manifest
from mosdb.mirror import MirrorError, RetryPolicy

FAST = RetryPolicy(attempts=3, initial_wait=0.01, max_wait=0.02)
ANT = "mosdb/2x4Ant/mappo-lag-25-v0"
SWIMMER = "mosdb/2x1Swimmer/macpo-10-v0"
BIG = f"{ANT}/shard-000.bin"  # big enough to be cut halfway
SMALL = f"{ANT}/shard-001.bin"
TINY = f"{SWIMMER}/data.bin"


# --- the test server ------------------------------------------------------------------------------


@dataclass
class ServerState:
    """What the handler serves and how it misbehaves; ``log`` records (path, Range header) per GET."""

    root: Path
    cut_once: set[str] = field(default_factory=set)
    status: dict[str, int] = field(default_factory=dict)
    ignore_range: bool = False
    log: list[tuple[str, str | None]] = field(default_factory=list)

    def gets(self, path: str) -> list[str | None]:
        """Range headers of the GETs of ``path``, in order."""
        return [rng for p, rng in self.log if p == path]


class RangeHandler(BaseHTTPRequestHandler):
    """Serves ``state.root`` over HTTP/1.1 with single ``bytes=N-`` ranges."""

    protocol_version = "HTTP/1.1"
    server: ThreadingHTTPServer

    def log_message(self, format: str, *args: object) -> None:  # keep pytest output clean
        pass

    def do_GET(self) -> None:
        state: ServerState = self.server.state  # type: ignore[attr-defined]
        path = unquote(urlsplit(self.path).path).lstrip("/")
        requested = self.headers.get("Range")
        state.log.append((path, requested))
        if path in state.status:
            self._reply(state.status[path], b"injected failure\n")
            return
        file = state.root / path
        if not file.is_file():
            self._reply(404, b"not found\n")
            return
        data = file.read_bytes()
        start = 0
        if requested and not state.ignore_range:
            match = re.fullmatch(r"bytes=(\d+)-", requested)
            assert match, requested
            start = int(match[1])
            if start >= len(data):
                self._reply(416, b"", {"Content-Range": f"bytes */{len(data)}"})
                return
        body = data[start:]
        self.send_response(206 if start else 200)
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if path in state.cut_once:
            # Promise the whole body, send half, hang up: what a dropped connection looks like.
            state.cut_once.discard(path)
            self.wfile.write(body[: len(body) // 2])
            self.wfile.flush()
            self.close_connection = True
            return
        self.wfile.write(body)

    def _reply(self, status: int, body: bytes, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _bytes(n: int, seed: int) -> bytes:
    return random.Random(seed).randbytes(n)


def _publish(root: Path) -> Manifest:
    """A mirror folder with two datasets and its manifest.json; returns the manifest."""
    for rel, data in ((BIG, _bytes(300_000, 1)), (SMALL, _bytes(1_000, 2)), (TINY, _bytes(10, 3))):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    built = build_manifest(root).manifest
    built.write(root / "manifest.json")
    return built


@pytest.fixture(autouse=True)
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """MOSDB_HOME in tmp_path; no MOSDB_MIRROR, so a test uses only the mirror it names."""
    monkeypatch.setenv("MOSDB_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("MOSDB_MIRROR", raising=False)
    return tmp_path / "home"


@pytest.fixture
def published(tmp_path: Path) -> Path:
    root = tmp_path / "mirror"
    _publish(root)
    return root


@pytest.fixture
def server(published: Path) -> Iterator[tuple[str, ServerState]]:
    """(base URL, state) of a server on 127.0.0.1 serving the published folder."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), RangeHandler)
    httpd.daemon_threads = True
    httpd.state = ServerState(published)  # type: ignore[attr-defined]
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", httpd.state  # type: ignore[attr-defined]
    finally:
        httpd.shutdown()
        httpd.server_close()


def _files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def _assert_same(dest: Path, published: Path, rels: list[str]) -> None:
    for rel in rels:
        assert (dest / rel).read_bytes() == (published / rel).read_bytes(), rel
    assert not [p for p in dest.rglob("*.partial")], "a .partial was left behind"


# --- manifest ---------------------------------------------------------------------------------------


def test_manifest_round_trip(published: Path) -> None:
    (published / "README.txt").write_text("not a dataset")
    (published / ANT / "shard-002.bin.partial").write_bytes(b"scratch")
    built = build_manifest(published)
    assert built.skipped == ("README.txt",)
    manifest = built.manifest
    assert manifest.names() == [SWIMMER, ANT]
    files = {f.path: f for f in manifest.get(ANT).files}
    assert set(files) == {BIG, SMALL}
    big = (published / BIG).read_bytes()
    assert files[BIG].size == len(big) and files[BIG].sha256 == hashlib.sha256(big).hexdigest()

    assert Manifest.read(published / "manifest.json") == manifest
    assert Manifest.from_dict(manifest.to_dict()) == manifest
    assert Manifest.from_json(manifest.to_json()).to_json() == manifest.to_json()
    assert build_manifest(published).manifest.to_json() == manifest.to_json()  # deterministic
    data = json.loads(manifest.to_json())
    assert data["format"] == "mosdb-manifest" and data["format_version"] == 1
    assert data["datasets"][1]["summary"] == dict.fromkeys(
        ["task", "collector", "cost_limit", "episodes", "steps"]
    )


def test_manifest_flat_urls(published: Path, tmp_path: Path) -> None:
    manifest = build_manifest(published, flat=True).manifest
    big = next(f for f in manifest.get(ANT).files if f.path == BIG)
    assert big.url == "mosdb__2x4Ant__mappo-lag-25-v0__shard-000.bin"
    assert Manifest.from_json(manifest.to_json()) == manifest
    flat = tmp_path / "flat"  # a host without folders, like GitHub release assets
    flat.mkdir()
    manifest.write(flat / "manifest.json")
    for f in manifest.get(ANT).files:
        (flat / f.url).write_bytes((published / f.path).read_bytes())
    mirror.download([ANT], mirror=str(flat), dest_dir=tmp_path / "out", validator=None)
    _assert_same(tmp_path / "out", published, [BIG, SMALL])


def _shard(path: Path, **attrs: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f.attrs.update(attrs)


def test_manifest_summary_from_shard_attributes(tmp_path: Path) -> None:
    meta = {"task": "2x4Ant", "collector_algo": "mappo-lag", "cost_limit": 25.0}
    _shard(tmp_path / ANT / "a.h5", **meta, num_episodes=3, num_steps=3000)
    _shard(tmp_path / ANT / "b.h5", **meta, num_episodes=2, num_steps=2000)
    _shard(tmp_path / SWIMMER / "bare.h5")  # a shard without the attributes
    manifest = build_manifest(tmp_path).manifest
    ant = manifest.get(ANT).summary
    assert (ant.task, ant.collector, ant.cost_limit, ant.episodes, ant.steps) == (
        "2x4Ant",
        "mappo-lag",
        25.0,
        5,
        5000,
    )
    assert manifest.get(SWIMMER).summary == type(ant)()
    assert Manifest.from_json(manifest.to_json()) == manifest


def _entry(path: str = BIG, **changes: object) -> dict:
    file = {"path": path, "size": 3, "sha256": "0" * 64, **changes}
    return {"format": "mosdb-manifest", "format_version": 1, "datasets": [{"name": ANT, "files": [file]}]}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (_entry("../escape.bin"), "not a plain relative path"),
        (_entry("/etc/passwd"), "not a plain relative path"),
        (_entry(f"{ANT}/../../../../escape.bin"), "not a plain relative path"),
        (_entry("C:/Windows/escape.bin"), "not a plain relative path"),
        (_entry(f"{ANT}\\..\\..\\escape.bin"), "not a plain relative path"),
        (_entry(f"{SWIMMER}/other.bin"), "not inside the dataset folder"),
        (_entry(url="../../escape.bin"), "not a plain relative path"),
        (_entry(sha256="XYZ"), "sha256 must be"),
        (_entry(size=-1), "size must be"),
        ({**_entry(), "format_version": 2}, "not supported"),
        ({**_entry(), "format": "minari"}, "not a MOSDB manifest"),
        ({**_entry(), "datasets": _entry()["datasets"] * 2}, "listed twice"),
        ({**_entry(), "datasets": [{"name": "ant", "files": []}]}, "invalid dataset name"),
    ],
)
def test_manifest_refuses_bad_entries(data: dict, message: str) -> None:
    with pytest.raises(ManifestError, match=re.escape(message)):
        Manifest.from_dict(data)


# --- downloads over HTTP --------------------------------------------------------------------------


def test_download_and_verify(server: tuple[str, ServerState], published: Path, home: Path) -> None:
    url, _ = server
    results = mirror.download([ANT, SWIMMER], mirror=url, retry=FAST, validator=None)
    dest = home / "datasets"  # MOSDB_HOME's datasets folder is the default
    assert [r.name for r in results] == [ANT, SWIMMER]
    assert results[0].path == dest / ANT
    assert all(f.fetched for r in results for f in r.files)
    assert _files_under(dest) == {BIG, SMALL, TINY}
    _assert_same(dest, published, [BIG, SMALL, TINY])


def test_second_download_is_a_noop(server: tuple[str, ServerState], tmp_path: Path) -> None:
    url, state = server
    dest = tmp_path / "out"
    mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    stamp = (dest / BIG).stat().st_mtime_ns
    state.log.clear()
    results = mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    assert not any(f.fetched for f in results[0].files)
    assert [p for p, _ in state.log] == ["manifest.json"]
    assert (dest / BIG).stat().st_mtime_ns == stamp


def test_resume_after_the_server_cuts_the_connection(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, state = server
    state.cut_once.add(BIG)
    dest = tmp_path / "out"
    mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    first, second = state.gets(BIG)
    assert first is None
    resumed_at = int(second.removeprefix("bytes=").rstrip("-"))
    assert resumed_at == 150_000  # every byte received before the cut was kept; only the rest was asked for
    _assert_same(dest, published, [BIG, SMALL])


def test_next_run_resumes_a_partial_file(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, state = server
    dest = tmp_path / "out"
    (dest / ANT).mkdir(parents=True)
    (dest / f"{BIG}.partial").write_bytes((published / BIG).read_bytes()[:1234])
    mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    assert state.gets(BIG) == ["bytes=1234-"]
    _assert_same(dest, published, [BIG, SMALL])


def test_server_ignoring_range_restarts_from_zero(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, state = server
    state.ignore_range = True
    dest = tmp_path / "out"
    (dest / ANT).mkdir(parents=True)
    (dest / f"{BIG}.partial").write_bytes(b"\0" * 1234)  # not even a prefix: only a full rewrite is right
    mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    _assert_same(dest, published, [BIG, SMALL])


def test_corrupted_bytes_are_rejected(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, _ = server
    good = (published / BIG).read_bytes()
    bad = bytes([good[0] ^ 1]) + good[1:]
    (published / BIG).write_bytes(bad)  # the mirror's copy rots after the manifest was made
    dest = tmp_path / "out"
    with pytest.raises(MirrorError) as caught:
        mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    message = str(caught.value)
    assert hashlib.sha256(good).hexdigest() in message and hashlib.sha256(bad).hexdigest() in message
    assert not (dest / BIG).exists() and not (dest / f"{BIG}.partial").exists()


def test_oversized_body_is_rejected(server: tuple[str, ServerState], published: Path, tmp_path: Path) -> None:
    url, _ = server
    (published / TINY).write_bytes(_bytes(5000, 9))
    with pytest.raises(MirrorError, match="more than the 10 bytes"):
        mirror.download([SWIMMER], mirror=url, dest_dir=tmp_path / "out", retry=FAST, validator=None)
    assert _files_under(tmp_path / "out") == set()


def test_a_local_file_that_does_not_match_is_replaced(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, _ = server
    dest = tmp_path / "out"
    (dest / SWIMMER).mkdir(parents=True)
    (dest / TINY).write_bytes(b"0123456789")  # right size, wrong bytes
    results = mirror.download([SWIMMER], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    assert results[0].files[0].fetched
    _assert_same(dest, published, [TINY])


def test_path_traversal_is_refused(server: tuple[str, ServerState], published: Path, tmp_path: Path) -> None:
    url, _ = server
    data = _entry(f"{ANT}/../../../escape.bin")
    (published / "manifest.json").write_text(json.dumps(data))
    dest = tmp_path / "deep" / "out"
    with pytest.raises(MirrorError, match="not a plain relative path"):
        mirror.download([ANT], mirror=url, dest_dir=dest, retry=FAST, validator=None)
    assert not list(tmp_path.rglob("escape.bin"))
    # The write itself checks too, should a path ever get past the manifest reader.
    with pytest.raises(MirrorError, match="leads outside"):
        mirror._target(dest, "../escape.bin")


def test_http_errors_give_clear_messages(
    server: tuple[str, ServerState], published: Path, tmp_path: Path
) -> None:
    url, state = server
    (published / TINY).unlink()
    with pytest.raises(MirrorError, match=r"answered 404 Not Found \(no such file"):
        mirror.download([SWIMMER], mirror=url, dest_dir=tmp_path / "out", retry=FAST, validator=None)
    state.status[SMALL] = 500
    with pytest.raises(MirrorError, match=r"gave up downloading .* after 3 tries: .*answered 500"):
        mirror.download([ANT], mirror=url, dest_dir=tmp_path / "out", retry=FAST, validator=None)
    assert len(state.gets(SMALL)) == 3  # 500 is transient: retried, then given up
    assert not (tmp_path / "out" / SMALL).exists()
    with pytest.raises(MirrorError, match="404 Not Found"):
        mirror.fetch_manifest(f"{url}/nowhere", retry=FAST)


def test_a_dead_server_gives_a_clear_message(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with (
        caplog.at_level(logging.WARNING, "mosdb.mirror"),
        pytest.raises(MirrorError, match="could not connect"),
    ):
        mirror.download([ANT], mirror=f"http://127.0.0.1:{port}", retry=FAST, validator=None)
    assert "retrying" in caplog.text


def test_unknown_and_invalid_names_list_the_known_ones(server: tuple[str, ServerState]) -> None:
    url, state = server
    with pytest.raises(MirrorError, match="did you mean mosdb/2x4Ant/mappo-lag-25-v0") as caught:
        mirror.download(["mosdb/2x4Ant/mappo-lag-20-v0"], mirror=url, retry=FAST)
    assert ANT in str(caught.value) and SWIMMER in str(caught.value)
    with pytest.raises(MirrorError, match="expected mosdb/<task>") as caught:
        mirror.download([ANT, "2x4Ant"], mirror=url, retry=FAST)
    assert ANT in str(caught.value)
    assert [p for p, _ in state.log] == [
        "manifest.json",
        "manifest.json",
    ]  # names checked before any transfer


# --- the validator hook ---------------------------------------------------------------------------


def _not_empty(path: Path) -> None:
    """A trivial real validator."""
    if path.stat().st_size == 0:
        raise ValueError("empty shard")


def _publish_shards(root: Path) -> None:
    (root / ANT).mkdir(parents=True, exist_ok=True)
    (root / ANT / "good.h5").write_bytes(b"\x89HDF-ish")
    (root / ANT / "notes.txt").write_bytes(b"")
    (root / SWIMMER).mkdir(parents=True, exist_ok=True)
    (root / SWIMMER / "empty.h5").write_bytes(b"")
    build_manifest(root).manifest.write(root / "manifest.json")


def test_validator_sees_each_h5_before_its_rename(tmp_path: Path) -> None:
    _publish_shards(tmp_path / "mirror")
    dest = tmp_path / "out"
    seen: list[Path] = []

    def record(path: Path) -> None:
        assert path.name.endswith(".h5.partial") and path.exists()
        assert not path.with_name(path.name.removesuffix(".partial")).exists()  # not yet in place
        seen.append(path)
        _not_empty(path)

    mirror.download([ANT], mirror=str(tmp_path / "mirror"), dest_dir=dest, validator=record)
    assert [p.name for p in seen] == ["good.h5.partial"]  # .txt files are not shards
    assert _files_under(dest) == {f"{ANT}/good.h5", f"{ANT}/notes.txt"}
    with pytest.raises(MirrorError, match="not a valid shard .*ValueError: empty shard"):
        mirror.download([SWIMMER], mirror=str(tmp_path / "mirror"), dest_dir=dest, validator=_not_empty)
    assert not (dest / SWIMMER / "empty.h5").exists() and not (dest / SWIMMER / "empty.h5.partial").exists()


def test_default_validator_checks_each_shard_in_a_child_process(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import mosdb.data.isolated as isolated

    calls: list[str] = []

    def record(paths):
        calls.extend(Path(p).name for p in paths)
        return [[] for _ in paths]

    _publish_shards(tmp_path / "mirror")
    monkeypatch.setattr(isolated, "shard_problems_isolated", record)
    mirror.download([ANT], mirror=str(tmp_path / "mirror"), dest_dir=tmp_path / "out")
    assert calls == ["good.h5.partial"]
    # Unpatched, the published bytes (not an HDF5 file) fail the real validator and are deleted.
    monkeypatch.undo()
    with pytest.raises(mirror.MirrorError, match="matches its checksum but is not a valid shard"):
        mirror.download([ANT], mirror=str(tmp_path / "mirror"), dest_dir=tmp_path / "out2")
    assert not list((tmp_path / "out2").rglob("*.h5*"))


# --- file:// mirrors and mirror resolution --------------------------------------------------------


def test_file_mirror(published: Path, tmp_path: Path) -> None:
    dest = tmp_path / "out"
    (dest / ANT).mkdir(parents=True)
    (dest / f"{BIG}.partial").write_bytes((published / BIG).read_bytes()[:777])  # resumes from files too
    mirror.download([ANT], mirror=published.as_uri(), dest_dir=dest, validator=None)
    mirror.download([SWIMMER], mirror=str(published), dest_dir=dest, validator=None)  # a plain folder
    _assert_same(dest, published, [BIG, SMALL, TINY])
    (published / TINY).unlink()
    with pytest.raises(MirrorError, match="no such file on the mirror"):
        mirror.download([SWIMMER], mirror=str(published), dest_dir=tmp_path / "other", validator=None)


def test_mirror_resolution(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert mirror.resolve_mirror() == mirror.DEFAULT_MIRROR
    assert mirror.DEFAULT_MIRROR.startswith("https://")
    monkeypatch.setenv("MOSDB_MIRROR", "https://example.invalid/m/")
    assert mirror.resolve_mirror() == "https://example.invalid/m"
    assert mirror.resolve_mirror("http://127.0.0.1:1") == "http://127.0.0.1:1"
    assert mirror.resolve_mirror(str(tmp_path)) == tmp_path.resolve().as_uri()
    with pytest.raises(MirrorError, match="unsupported mirror"):
        mirror.resolve_mirror("ftp://example.invalid")


# --- CLI --------------------------------------------------------------------------------------------


def test_cli_download_list_and_get(server: tuple[str, ServerState], published: Path, home: Path) -> None:
    url, _ = server
    runner = CliRunner()
    listed = runner.invoke(download_cmd, ["--list", "--mirror", url])
    assert listed.exit_code == 0, listed.output
    assert ANT in listed.output and SWIMMER in listed.output
    as_json = runner.invoke(download_cmd, ["--list", "--json", "--mirror", url])
    assert as_json.exit_code == 0
    assert {r["name"] for r in json.loads(as_json.stdout)} == {ANT, SWIMMER}

    got = runner.invoke(download_cmd, [ANT, "--mirror", url, "--quiet"])
    assert got.exit_code == 0, got.output
    assert "2 files (2 fetched, 0 already here)" in got.output
    _assert_same(home / "datasets", published, [BIG, SMALL])
    again = runner.invoke(download_cmd, [ANT, "--mirror", url, "--json"])
    assert again.exit_code == 0
    assert [f["fetched"] for f in json.loads(again.stdout)[0]["files"]] == [False, False]


def test_cli_uses_mosdb_mirror(
    server: tuple[str, ServerState], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    url, _ = server
    monkeypatch.setenv("MOSDB_MIRROR", url)
    result = CliRunner().invoke(download_cmd, [SWIMMER, "--dir", str(tmp_path / "out"), "-q"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / TINY).is_file()


def test_cli_exit_codes_on_errors(server: tuple[str, ServerState], published: Path, tmp_path: Path) -> None:
    url, _ = server
    runner = CliRunner()
    usage = runner.invoke(download_cmd, [])
    assert usage.exit_code == 2 and "--list" in usage.output

    unknown = runner.invoke(download_cmd, ["mosdb/2x4Ant/nope-1-v0", "--mirror", url])
    assert unknown.exit_code == 1
    assert "unknown dataset" in unknown.output and ANT in unknown.output and SWIMMER in unknown.output
    assert "Traceback" not in unknown.output and isinstance(unknown.exception, SystemExit)

    good = (published / TINY).read_bytes()
    (published / TINY).write_bytes(good[::-1])
    bad = runner.invoke(download_cmd, [SWIMMER, "--mirror", url, "--dir", str(tmp_path / "out"), "-q"])
    assert bad.exit_code == 1
    assert "checksum mismatch" in bad.output
    assert (
        hashlib.sha256(good).hexdigest() in bad.output
        and hashlib.sha256(good[::-1]).hexdigest() in bad.output
    )
    assert _files_under(tmp_path / "out") == set()


def test_cli_manifest(published: Path, tmp_path: Path) -> None:
    (published / "manifest.json").unlink()
    (published / "stray.bin").write_bytes(b"x")
    runner = CliRunner()
    result = runner.invoke(manifest_cmd, [str(published)])
    assert result.exit_code == 0, result.output
    assert "2 datasets, 3 files" in result.output and "skipped stray.bin" in result.output
    assert Manifest.read(published / "manifest.json").names() == [SWIMMER, ANT]
    out = tmp_path / "elsewhere.json"
    as_json = runner.invoke(manifest_cmd, [str(published), "--out", str(out), "--json"])
    assert as_json.exit_code == 0 and Manifest.from_json(as_json.stdout) == Manifest.read(out)
    (tmp_path / "empty").mkdir()
    empty = runner.invoke(manifest_cmd, [str(tmp_path / "empty")])
    assert empty.exit_code == 1 and "no dataset folders" in empty.output


def test_commands_are_registered() -> None:
    from mosdb.cli.main import cli

    assert {"download", "manifest"} <= set(cli.commands)


def test_an_oversized_manifest_is_refused_without_being_read_whole(tmp_path: Path, monkeypatch) -> None:
    import mosdb.manifest as manifest_module

    monkeypatch.setattr(manifest_module, "MAX_MANIFEST_BYTES", 1024)
    monkeypatch.setattr(mirror, "MAX_MANIFEST_BYTES", 1024)
    big = tmp_path / "site"
    big.mkdir()
    (big / "manifest.json").write_bytes(b'{"version": 1, "datasets": [' + b" " * 4096 + b"]}")
    with pytest.raises(ManifestError, match="larger than 0 MiB"):
        Manifest.read(big / "manifest.json")
    read = []
    real_open = mirror._Transport.open

    def counting_open(self, url, offset):
        start, chunks, close = real_open(self, url, offset)
        return start, (read.append(len(c)) or c for c in chunks), close
    monkeypatch.setattr(mirror._Transport, "open", counting_open)
    with pytest.raises(mirror.MirrorError, match="not a MOSDB manifest"):
        mirror.fetch_manifest(big.as_uri())
    assert sum(read) <= 1024 + max(read)  # it stopped at the first chunk past the limit
