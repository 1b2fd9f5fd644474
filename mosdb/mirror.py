"""Download datasets from a mirror: verified by sha256, resumable, atomic.

Each file goes to ``<dest>/<path>.partial`` first. A transfer cut short is retried with backoff
(tenacity) and resumed where it stopped (HTTP ``Range``) when the server allows it; the next run resumes
the same ``.partial`` too. Only a file whose size and sha256 match the manifest, and that passes the
shard validator (``.h5``), is renamed to its final name, so a final name never holds half a file.
A mirror is an ``http(s)://`` or ``file://`` URL (or a local folder) whose root holds ``manifest.json``.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar
from urllib.parse import quote, urlsplit
from urllib.request import url2pathname

import requests
import tenacity
import urllib3
from tqdm.auto import tqdm

from mosdb import __version__
from mosdb.manifest import (
    MANIFEST_NAME,
    MAX_MANIFEST_BYTES,
    SHARD_SUFFIXES,
    DatasetEntry,
    FileEntry,
    Manifest,
    ManifestError,
    sha256_file,
    too_large_message,
)
from mosdb.names import DatasetName, InvalidNameError
from mosdb.paths import datasets_dir

DEFAULT_MIRROR = "https://github.com/mosdb/mosdb-data/releases/download/v0"
"""Where MOSDB releases its prebuilt datasets (see docs/download.md)."""
MIRROR_ENV = "MOSDB_MIRROR"
PARTIAL_SUFFIX = ".partial"
CHUNK_SIZE = 1 << 20
TIMEOUT = (10.0, 60.0)
"""Seconds to connect, and to wait for each read, before a try counts as failed."""

Validator = Callable[[Path], None]
"""Checks a downloaded shard before it is renamed into place; raises on a bad file."""

logger = logging.getLogger(__name__)
_T = TypeVar("_T")


class MirrorError(Exception):
    """A download or mirror problem; the message is written for the user, the CLI prints it and exits 1."""


class _Transient(Exception):
    """A failure worth another try: a 5xx answer, a dropped connection, a body cut short."""


# What tenacity retries. requests.ConnectionError covers refused and reset connections, ConnectTimeout
# and reads that time out mid-body; ChunkedEncodingError is a body that ended early.
_RETRYABLE = (
    _Transient,
    requests.ConnectionError,
    requests.Timeout,
    requests.exceptions.ChunkedEncodingError,
)


@dataclass(frozen=True)
class RetryPolicy:
    """How hard to try before giving up on one request or file."""

    attempts: int = 5
    """Tries in all, the first included."""
    initial_wait: float = 1.0
    """Seconds before the second try; doubles each time, plus up to as much random jitter."""
    max_wait: float = 30.0
    """Longest wait between two tries, in seconds."""


@dataclass(frozen=True)
class FileResult:
    """One file of a download: where it is and whether this run transferred it."""

    path: Path
    fetched: bool


@dataclass(frozen=True)
class DatasetResult:
    """One downloaded dataset: its folder and files."""

    name: str
    path: Path
    files: tuple[FileResult, ...]


def validate_if_available(path: Path) -> None:
    """The default validator: ``mosdb.data.validate``'s checks, run in a child process, when that module
    exists, else nothing.

    Looked up at call time, so downloads gain validation as soon as the shard schema lands; a module
    that exists but fails to import raises, rather than silently skipping validation.
    """
    try:
        spec = importlib.util.find_spec("mosdb.data.validate")
    except ModuleNotFoundError:  # no mosdb.data package at all
        return
    if spec is None:
        return
    # In a child process: a file that crashes the HDF5 library fails its download with a message
    # instead of killing it (and every rerun) with a segfault.
    from mosdb.data.isolated import shard_problems_isolated
    from mosdb.data.schema import ShardError

    problems = shard_problems_isolated([path])[0]
    if problems:
        raise ShardError(path, "; ".join(problems))


def resolve_mirror(mirror: str | None = None) -> str:
    """The mirror URL without a trailing slash: ``mirror``, else ``$MOSDB_MIRROR``, else :data:`DEFAULT_MIRROR`.

    A local folder is accepted and turned into a ``file://`` URL.
    """
    chosen = mirror or os.environ.get(MIRROR_ENV) or DEFAULT_MIRROR
    scheme = urlsplit(chosen).scheme.lower()
    if scheme in ("http", "https", "file"):
        return chosen.rstrip("/")
    if scheme == "" or len(scheme) == 1:  # a path; one letter is a Windows drive
        return Path(chosen).expanduser().resolve().as_uri()
    raise MirrorError(f"unsupported mirror {chosen!r}: give an http(s):// or file:// URL, or a local folder")


def fetch_manifest(
    mirror: str | None = None, *, retry: RetryPolicy | None = None, session: requests.Session | None = None
) -> Manifest:
    """Read ``manifest.json`` from the mirror; raises :class:`MirrorError`."""
    return _read_manifest(resolve_mirror(mirror), _Transport(session), retry or RetryPolicy())


def _read_manifest(base: str, transport: _Transport, retry: RetryPolicy) -> Manifest:
    url = f"{base}/{MANIFEST_NAME}"
    data = _with_retries(retry, f"fetching {url}", lambda: transport.read(url, limit=MAX_MANIFEST_BYTES))
    try:
        return Manifest.from_json(data)
    except ManifestError as exc:
        raise MirrorError(f"the manifest at {url} cannot be used: {exc}") from exc


def download(
    names: Sequence[str],
    *,
    mirror: str | None = None,
    dest_dir: Path | None = None,
    retry: RetryPolicy | None = None,
    validator: Validator | None = validate_if_available,
    progress: bool | None = None,
    session: requests.Session | None = None,
) -> list[DatasetResult]:
    """Download the named datasets into ``dest_dir`` (default ``$MOSDB_HOME/datasets``).

    All names and paths are checked before the first byte moves. Files already present and verified are
    not fetched again. ``validator`` (``None`` to skip) sees each ``.h5`` file before its rename.
    ``progress``: ``True`` shows tqdm bars, ``False`` hides them, ``None`` shows them on a terminal only.
    Raises :class:`MirrorError`.
    """
    retry = retry or RetryPolicy()
    base = resolve_mirror(mirror)
    root = Path(dest_dir).expanduser() if dest_dir is not None else datasets_dir()
    transport = _Transport(session)
    manifest = _read_manifest(base, transport, retry)
    entries = [_lookup(manifest, base, text) for text in dict.fromkeys(names)]
    plans = [
        (entry, [(f, _target(root, f.path), _file_url(base, f)) for f in entry.files]) for entry in entries
    ]
    results = []
    for entry, files in plans:
        done = tuple(
            FileResult(target, _fetch_file(transport, url, target, f, retry, validator, progress))
            for f, target, url in files
        )
        results.append(DatasetResult(str(entry.name), _target(root, str(entry.name.path)), done))
    return results


def _lookup(manifest: Manifest, base: str, text: str) -> DatasetEntry:
    """The manifest entry for ``text``, or an error that lists what the mirror has."""
    known = manifest.names()
    listing = "\n".join(f"  {n}" for n in known) or "  (none)"
    try:
        name = DatasetName.parse(text)
    except InvalidNameError as exc:
        raise MirrorError(f"{exc}\nDatasets on {base}:\n{listing}") from exc
    entry = manifest.get(name)
    if entry is None:
        close = difflib.get_close_matches(text, known, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise MirrorError(f"unknown dataset {text}{hint}\nDatasets on {base}:\n{listing}")
    return entry


def _target(root: Path, rel: str) -> Path:
    """Where ``rel`` lands under ``root``; refuses a path that leaves it (``..``, absolute).

    The manifest reader refuses such paths already; this second, lexical check guards the write itself.
    Symlinks are not resolved on purpose: only the user can create them locally (say, the datasets
    folder linked to a bigger disk), a manifest cannot.
    """
    base = os.path.normpath(os.path.abspath(root))
    target = os.path.normpath(os.path.join(base, rel))
    if os.path.isabs(rel) or os.path.commonpath([base, target]) != base or target == base:
        raise MirrorError(f"refusing manifest path {rel!r}: it leads outside {base}")
    return Path(target)


def _file_url(base: str, entry: FileEntry) -> str:
    return f"{base}/{quote(entry.source, safe='/')}"


def _fetch_file(
    transport: _Transport,
    url: str,
    target: Path,
    entry: FileEntry,
    retry: RetryPolicy,
    validator: Validator | None,
    progress: bool | None,
) -> bool:
    """Make ``target`` hold exactly ``entry``; returns whether it had to be transferred."""
    if target.is_dir():
        raise MirrorError(f"{target} is a folder, but the manifest lists a file there")
    if target.is_file():
        if target.stat().st_size == entry.size and sha256_file(target) == entry.sha256:
            return False
        logger.warning("%s does not match the manifest; fetching it again", target)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + PARTIAL_SUFFIX)
    bar = tqdm(
        total=entry.size,
        desc=target.name,
        unit="B",
        unit_scale=True,
        unit_divisor=1024,
        disable=None if progress is None else not progress,
        leave=False,
    )
    with bar:
        _with_retries(
            retry,
            f"downloading {url}",
            lambda: _transfer(transport, url, partial, entry.size, bar),
            keeps=partial,
        )
    _verify(partial, entry)
    if validator is not None and target.suffix in SHARD_SUFFIXES:
        try:
            validator(partial)
        except Exception as exc:  # any failure of the validator means the file must not go into place
            partial.unlink(missing_ok=True)
            raise MirrorError(
                f"{entry.path} matches its checksum but is not a valid shard "
                f"({type(exc).__name__}: {exc}); the download was deleted"
            ) from exc
    os.replace(partial, target)  # atomic on one filesystem: the final name appears complete or not at all
    return True


def _transfer(transport: _Transport, url: str, partial: Path, size: int, bar: tqdm) -> None:
    """One try at completing ``partial`` to ``size`` bytes, resuming from what it already holds."""
    have = partial.stat().st_size if partial.exists() else 0
    if have > size:  # longer than the file: not a prefix of it, start over
        partial.unlink()
        have = 0
    if have == size:  # complete from an earlier run that stopped before verifying (or an empty file)
        partial.touch()
        bar.n = have
        bar.refresh()
        return
    start, chunks, close = transport.open(url, have)
    written, overflow = start, False
    try:
        with partial.open("r+b" if partial.exists() else "wb") as out:
            # The server may resume earlier than asked, or (answering 200) from byte 0.
            out.truncate(start)
            out.seek(start)
            bar.n = start
            bar.refresh()
            for chunk in chunks:
                if written + len(chunk) > size:
                    overflow = True
                    break
                out.write(chunk)
                written += len(chunk)
                bar.update(len(chunk))
            out.flush()
            os.fsync(out.fileno())
    finally:
        close()
    if overflow:
        partial.unlink(missing_ok=True)
        raise MirrorError(
            f"{url}: the mirror sent more than the {size} bytes the manifest lists; download deleted"
        )
    if written < size:
        raise _Transient(f"the connection closed after {written} of {size} bytes")


def _verify(partial: Path, entry: FileEntry) -> None:
    """Delete ``partial`` and raise unless its size and sha256 are the manifest's."""
    actual_size = partial.stat().st_size
    actual = sha256_file(partial)
    if actual_size == entry.size and actual == entry.sha256:
        return
    partial.unlink(missing_ok=True)
    raise MirrorError(
        f"checksum mismatch for {entry.path}; the download was deleted.\n"
        f"  expected sha256 {entry.sha256} ({entry.size} bytes)\n"
        f"  actual   sha256 {actual} ({actual_size} bytes)\n"
        "Run the command again; if this repeats, the mirror's copy is damaged."
    )


def _with_retries(policy: RetryPolicy, what: str, attempt: Callable[[], _T], keeps: Path | None = None) -> _T:
    """Run ``attempt`` until it succeeds, retrying transient failures with exponential backoff and jitter."""
    retrying = tenacity.Retrying(
        retry=tenacity.retry_if_exception(_is_transient),
        stop=tenacity.stop_after_attempt(policy.attempts),
        # Not wait_exponential_jitter: its arguments differ between tenacity 8 and 9.
        wait=tenacity.wait_exponential(multiplier=policy.initial_wait, max=policy.max_wait)
        + tenacity.wait_random(0, policy.initial_wait),
        before_sleep=lambda state: logger.warning(
            "%s failed (try %d of %d): %s; retrying in %.1fs",
            what,
            state.attempt_number,
            policy.attempts,
            _describe(state.outcome.exception()) if state.outcome else "?",
            state.next_action.sleep if state.next_action else 0.0,
        ),
        reraise=True,
    )
    try:
        return retrying(attempt)
    except _RETRYABLE as exc:
        if not _is_transient(exc):  # e.g. a certificate problem: another try would fail the same way
            raise MirrorError(f"{what} failed: {_describe(exc)}") from exc
        kept = f"\nThe partial download is kept at {keeps} and the next run resumes it." if keeps else ""
        raise MirrorError(f"gave up {what} after {policy.attempts} tries: {_describe(exc)}{kept}") from exc
    except requests.RequestException as exc:  # a bad URL, too many redirects...: the user's to fix
        raise MirrorError(f"{what} failed: {_describe(exc)}") from exc


def _is_transient(exc: BaseException) -> bool:
    return isinstance(exc, _RETRYABLE) and not isinstance(exc, requests.exceptions.SSLError)


def _describe(exc: BaseException | None) -> str:
    """A short account of a failure; requests' own messages run to several hundred characters."""
    if isinstance(exc, _Transient):
        return str(exc)
    if isinstance(exc, requests.exceptions.ChunkedEncodingError):
        return "the connection broke off mid-transfer"
    if isinstance(exc, requests.exceptions.SSLError):
        return f"TLS/SSL error: {exc}"
    if isinstance(exc, requests.Timeout):
        return "the mirror did not answer in time"
    if isinstance(exc, requests.ConnectionError):
        return "could not connect to the mirror (is the URL right, and the network up?)"
    return f"{type(exc).__name__}: {exc}"


class _Transport:
    """Reads a mirror over HTTP(S) (requests) or from ``file://`` URLs, both with the same interface."""

    def __init__(self, session: requests.Session | None = None) -> None:
        self._session = session

    @property
    def session(self) -> requests.Session:
        if self._session is None:
            self._session = requests.Session()
            self._session.headers["User-Agent"] = f"mosdb/{__version__}"
        return self._session

    def read(self, url: str, limit: int | None = None) -> bytes:
        """The whole body at ``url``; with ``limit``, a :class:`MirrorError` once it passes that many bytes."""
        start, chunks, close = self.open(url, 0)
        try:
            body, size = [], 0
            for chunk in chunks:
                size += len(chunk)
                if limit is not None and size > limit:
                    raise MirrorError(f"{url}: {too_large_message(None)}")
                body.append(chunk)
            return b"".join(body)
        finally:
            close()

    def open(self, url: str, offset: int) -> tuple[int, Iterator[bytes], Callable[[], None]]:
        """The body of ``url`` from ``offset`` if the source can skip there: (where it starts, chunks, close)."""
        if urlsplit(url).scheme == "file":
            return _open_file(url, offset)
        return self._open_http(url, offset)

    def _open_http(self, url: str, offset: int) -> tuple[int, Iterator[bytes], Callable[[], None]]:
        # identity: a compressed body's bytes are not the file's, and Range would count the wrong ones.
        headers = {"Accept-Encoding": "identity"}
        if offset:
            headers["Range"] = f"bytes={offset}-"
        response = self.session.get(url, headers=headers, stream=True, timeout=TIMEOUT)
        status = response.status_code
        if status in (200, 206):
            start = _range_start(response) if status == 206 else 0
            if start is None or start > offset:
                response.close()
                raise MirrorError(f"{url}: the server resumed at a place it was not asked for")
            encoding = response.headers.get("Content-Encoding", "identity").lower()
            if encoding != "identity":
                response.close()
                raise MirrorError(
                    f"{url}: the server sent the file compressed (Content-Encoding: {encoding}) although "
                    "asked not to; serve it as-is"
                )
            return start, _raw_chunks(response), response.close
        response.close()
        if status == 416:
            # Nothing left after ``offset``: what we hold is the whole file, or verifying it says why not.
            return offset, iter(()), lambda: None
        message = f"{url}: the mirror answered {status} {response.reason or ''}".rstrip()
        if status in (408, 429) or status >= 500:
            raise _Transient(message)
        if status == 404:
            message += " (no such file: check the mirror URL, --mirror or $MOSDB_MIRROR)"
        raise MirrorError(message)


def _raw_chunks(response: requests.Response) -> Iterator[bytes]:
    """The body exactly as sent, with urllib3's errors turned into requests' (as ``iter_content`` does).

    Not ``iter_content``: when a connection breaks, it can drop the bytes it had buffered for the chunk,
    and every byte kept is a byte the resume need not fetch again.
    """
    try:
        yield from response.raw.stream(CHUNK_SIZE, decode_content=False)
    except urllib3.exceptions.ReadTimeoutError as exc:
        raise requests.exceptions.ReadTimeout(exc) from exc
    except urllib3.exceptions.ProtocolError as exc:
        raise requests.exceptions.ChunkedEncodingError(exc) from exc


def _range_start(response: requests.Response) -> int | None:
    """First byte offset of a 206 answer, from ``Content-Range: bytes START-END/TOTAL``."""
    value = response.headers.get("Content-Range", "")
    unit, _, rest = value.partition(" ")
    first = rest.split("-", 1)[0]
    return int(first) if unit == "bytes" and first.isdigit() else None


def _open_file(url: str, offset: int) -> tuple[int, Iterator[bytes], Callable[[], None]]:
    parts = urlsplit(url)
    if parts.netloc not in ("", "localhost"):
        raise MirrorError(f"{url}: file:// URLs on another host are not supported")
    path = Path(url2pathname(parts.path))
    try:
        handle = path.open("rb")
    except FileNotFoundError as exc:
        raise MirrorError(f"{url}: no such file on the mirror") from exc
    except OSError as exc:
        raise MirrorError(f"{url}: cannot read it: {exc.strerror}") from exc
    start = min(offset, os.fstat(handle.fileno()).st_size)
    handle.seek(start)
    return start, iter(lambda: handle.read(CHUNK_SIZE), b""), handle.close
