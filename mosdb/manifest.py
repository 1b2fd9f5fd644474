"""The mirror manifest: which datasets a mirror holds, their files (path, size, sha256) and a summary.

A mirror is any static file server (or folder) whose root holds ``manifest.json`` and, by default, the
files at the paths the manifest lists. ``build_manifest`` writes one for a folder laid out as
``<root>/mosdb/<task>/<collector>-<cost>-v<N>/...``; the format is in ``docs/download.md``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

from mosdb.names import DatasetName, InvalidNameError

FORMAT = "mosdb-manifest"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = frozenset({1})
MANIFEST_NAME = "manifest.json"
SHARD_SUFFIXES = frozenset({".h5", ".hdf5"})
# Left-overs of interrupted transfers and writes: never part of a published dataset.
_SCRATCH_SUFFIXES = (".partial", ".tmp")
_HASH_CHUNK = 1 << 20


class ManifestError(ValueError):
    """A manifest that cannot be read or trusted, with a message meant for the user."""


@dataclass(frozen=True)
class FileEntry:
    """One file of a dataset, as published."""

    path: str
    """POSIX path relative to the mirror root, and where the file lands under the download folder."""
    size: int
    """Size in bytes."""
    sha256: str
    """Lowercase hex sha256 of the content."""
    url: str | None = None
    """Where to fetch it, relative to the mirror root, when that differs from ``path`` (flat hosts)."""

    @property
    def source(self) -> str:
        """Relative location on the mirror."""
        return self.url or self.path


@dataclass(frozen=True)
class Summary:
    """What a dataset holds, read from its shards' root attributes; ``None`` where unknown."""

    task: str | None = None
    collector: str | None = None
    cost_limit: float | None = None
    episodes: int | None = None
    steps: int | None = None


@dataclass(frozen=True)
class DatasetEntry:
    """A dataset on a mirror: its name, files and summary."""

    name: DatasetName
    files: tuple[FileEntry, ...]
    summary: Summary = field(default_factory=Summary)

    @property
    def size(self) -> int:
        """Total bytes over all files."""
        return sum(f.size for f in self.files)


@dataclass(frozen=True)
class Manifest:
    """All datasets of a mirror, sorted by name."""

    datasets: tuple[DatasetEntry, ...] = ()

    def __post_init__(self) -> None:
        _check_unique(self.datasets)

    def get(self, name: DatasetName | str) -> DatasetEntry | None:
        """The entry named ``name``, or ``None``."""
        key = str(name)
        return next((d for d in self.datasets if str(d.name) == key), None)

    def names(self) -> list[str]:
        """Names of all datasets, sorted."""
        return sorted(str(d.name) for d in self.datasets)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form (see docs/download.md)."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "datasets": [_dataset_to_dict(d) for d in sorted(self.datasets, key=lambda d: str(d.name))],
        }

    @classmethod
    def from_dict(cls, data: Any) -> Manifest:
        """Parse and check a manifest; raises :class:`ManifestError` on anything unexpected."""
        if not isinstance(data, Mapping):
            raise ManifestError("a manifest must be a JSON object")
        if data.get("format") != FORMAT:
            raise ManifestError(
                f"not a MOSDB manifest: 'format' is {data.get('format')!r}, expected {FORMAT!r}"
            )
        version = data.get("format_version")
        if version not in SUPPORTED_VERSIONS:
            raise ManifestError(
                f"manifest format_version {version!r} is not supported by this mosdb "
                f"(supported: {sorted(SUPPORTED_VERSIONS)}); upgrade mosdb"
            )
        datasets = data.get("datasets")
        if not isinstance(datasets, list):
            raise ManifestError("'datasets' must be a list")
        return cls(tuple(_dataset_from_dict(d) for d in datasets))

    def to_json(self) -> str:
        """Deterministic JSON text (sorted, indented), so a rebuilt manifest diffs cleanly."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    @classmethod
    def from_json(cls, text: str | bytes) -> Manifest:
        """Parse JSON text; raises :class:`ManifestError`."""
        try:
            data = json.loads(text)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ManifestError(f"manifest is not valid JSON: {exc}") from exc
        return cls.from_dict(data)

    def write(self, path: Path) -> None:
        """Write to ``path`` through a temporary name, so readers never see half a manifest."""
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json(), encoding="utf-8")
        os.replace(tmp, path)

    @classmethod
    def read(cls, path: Path) -> Manifest:
        """Read a manifest file; raises :class:`ManifestError` (also for one over ``MAX_MANIFEST_BYTES``)."""
        size = Path(path).stat().st_size
        if size > MAX_MANIFEST_BYTES:
            raise ManifestError(too_large_message(size))
        return cls.from_json(Path(path).read_bytes())


MAX_MANIFEST_BYTES = 64 * 2**20
"""The largest manifest read. An entry costs ~0.5 kB per file, so 64 MiB lists ~100,000 shards, tens
of times the paper's full grid; a bigger "manifest" is a wrong or hostile file, and is not read whole."""


def too_large_message(size: int | None) -> str:
    got = "more than that" if size is None else f"{size / 2**20:.0f} MiB"
    return (f"manifest is larger than {MAX_MANIFEST_BYTES // 2**20} MiB ({got}); a real one lists a few "
            "hundred kB per thousand shards, so this is not a MOSDB manifest")


def check_relative_path(text: Any, what: str = "path") -> PurePosixPath:
    """``text`` as a relative POSIX path that stays below its root; raises :class:`ManifestError` otherwise.

    A manifest comes from a server: a path like ``../../.bashrc`` or ``/etc/passwd`` must never decide
    where a file is written.
    """
    if not isinstance(text, str) or not text:
        raise ManifestError(f"{what} must be a non-empty string, got {text!r}")
    posix = PurePosixPath(text)
    if (
        "\\" in text
        or "\x00" in text
        or posix.is_absolute()
        or PureWindowsPath(text).drive
        or any(part in ("", ".", "..") for part in text.split("/"))
    ):
        raise ManifestError(
            f"{what} {text!r} is not a plain relative path below the mirror root; refusing it"
        )
    return posix


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's content, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def read_shard_summary(path: Path) -> Summary:
    """The summary stored in a shard's root attributes (``task``, ``collector_algo``, ``cost_limit``,
    ``num_episodes``, ``num_steps``); fields it lacks, or a file that is not HDF5, give ``None``."""
    import h5py  # imported here: building a manifest is rare, and the CLI must start fast

    if not h5py.is_hdf5(path):
        return Summary()
    with h5py.File(path, "r") as f:
        attrs = {key: _plain(f.attrs[key]) for key in f.attrs}

    def typed(key: str, kind: type | tuple[type, ...]) -> Any:
        value = attrs.get(key)
        return value if isinstance(value, kind) and not isinstance(value, bool) else None

    cost = typed("cost_limit", (int, float))
    return Summary(
        task=typed("task", str),
        collector=typed("collector_algo", str),
        cost_limit=float(cost) if cost is not None else None,
        episodes=typed("num_episodes", int),
        steps=typed("num_steps", int),
    )


def combine_summaries(summaries: Iterable[Summary]) -> Summary:
    """A dataset's summary from its shards': labels that all shards share, counts summed over them."""
    items = list(summaries)
    if not items:
        return Summary()

    def common(values: list[Any]) -> Any:
        return values[0] if None not in values and len(set(values)) == 1 else None

    def total(values: list[int | None]) -> int | None:
        return None if None in values else sum(v for v in values if v is not None)

    return Summary(
        task=common([s.task for s in items]),
        collector=common([s.collector for s in items]),
        cost_limit=common([s.cost_limit for s in items]),
        episodes=total([s.episodes for s in items]),
        steps=total([s.steps for s in items]),
    )


@dataclass(frozen=True)
class BuildResult:
    """What :func:`build_manifest` made, and the files it left out (relative paths)."""

    manifest: Manifest
    skipped: tuple[str, ...]


def build_manifest(root: Path, *, flat: bool = False) -> BuildResult:
    """Hash every file under ``root/<dataset name>/`` into a manifest.

    Files outside a dataset folder, hidden files, scratch files (``.partial``, ``.tmp``) and the root's
    ``manifest.json`` are skipped. With ``flat``, each file also gets a ``url`` made of its path with
    ``/`` replaced by ``__``, for hosts without folders (GitHub release assets): upload each file under
    that name.
    """
    from mosdb.data.isolated import shard_problems_isolated

    root = Path(root)
    grouped: dict[str, list[tuple[FileEntry, Summary | None]]] = {}
    skipped: list[str] = []
    files = _walk_files(root)
    # What the manifest reads of each shard (its root attributes) is read in a child first: a file that
    # crashes the HDF5 library is named, not a segfault.
    shards = [p for p in files if p.suffix in SHARD_SUFFIXES and not p.name.endswith(_SCRATCH_SUFFIXES)]
    for path, problems in zip(shards, shard_problems_isolated(shards, episodes=False), strict=True):
        crash = [p for p in problems if "crashed the HDF5 library" in p or "gave no answer" in p]
        if crash:
            raise ManifestError(f"{path}: {crash[0]}")
    for path in files:
        rel = path.relative_to(root).as_posix()
        parts = rel.split("/")
        if rel == MANIFEST_NAME or any(p.startswith(".") for p in parts) or rel.endswith(_SCRATCH_SUFFIXES):
            continue
        name = _dataset_of(parts)
        if name is None:
            skipped.append(rel)
            continue
        entry = FileEntry(
            path=rel,
            size=path.stat().st_size,
            sha256=sha256_file(path),
            url=rel.replace("/", "__") if flat else None,
        )
        try:
            summary = read_shard_summary(path) if path.suffix in SHARD_SUFFIXES else None
        except (OSError, RuntimeError, KeyError, ValueError, TypeError) as error:  # h5py's errors on corrupt files
            raise ManifestError(f"{path}: not a readable shard ({type(error).__name__}: {error}); "
                                f"mosdb verify {path} says more") from None
        grouped.setdefault(name, []).append((entry, summary))
    datasets = tuple(
        DatasetEntry(
            name=DatasetName.parse(name),
            files=tuple(entry for entry, _ in files),
            summary=combine_summaries(s for _, s in files if s is not None),
        )
        for name, files in sorted(grouped.items())
    )
    return BuildResult(Manifest(datasets), tuple(skipped))


def _walk_files(root: Path) -> list[Path]:
    """All regular files below ``root``, sorted, without following directory symlinks (no loops) and
    without file symlinks: a link could publish any file of the machine (``/etc/passwd``)."""
    found: list[Path] = []
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        found.extend(Path(folder) / f for f in sorted(files)
                     if (Path(folder) / f).is_file() and not (Path(folder) / f).is_symlink())
    return sorted(found)


def _dataset_of(parts: list[str]) -> str | None:
    """The dataset name a file's path starts with, if its first three parts form one and a file follows."""
    if len(parts) < 4:
        return None
    candidate = "/".join(parts[:3])
    try:
        DatasetName.parse(candidate)
    except InvalidNameError:
        return None
    return candidate


def _plain(value: Any) -> Any:
    """An HDF5 attribute as a plain Python value: numpy scalars unwrapped, bytes decoded."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        value = value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return value


def _dataset_to_dict(entry: DatasetEntry) -> dict[str, Any]:
    files = []
    for f in sorted(entry.files, key=lambda f: f.path):
        item: dict[str, Any] = {"path": f.path, "size": f.size, "sha256": f.sha256}
        if f.url is not None:
            item["url"] = f.url
        files.append(item)
    s = entry.summary
    return {
        "name": str(entry.name),
        "summary": {
            "task": s.task,
            "collector": s.collector,
            "cost_limit": s.cost_limit,
            "episodes": s.episodes,
            "steps": s.steps,
        },
        "files": files,
    }


def _dataset_from_dict(data: Any) -> DatasetEntry:
    if not isinstance(data, Mapping):
        raise ManifestError("each dataset must be a JSON object")
    try:
        name = DatasetName.parse(data.get("name", ""))
    except (InvalidNameError, TypeError) as exc:
        raise ManifestError(f"dataset entry: {exc}") from exc
    files = data.get("files")
    if not isinstance(files, list) or not files:
        raise ManifestError(f"{name}: 'files' must be a non-empty list")
    entries = tuple(_file_from_dict(name, f) for f in files)
    return DatasetEntry(name=name, files=entries, summary=_summary_from_dict(name, data.get("summary", {})))


def _file_from_dict(name: DatasetName, data: Any) -> FileEntry:
    if not isinstance(data, Mapping):
        raise ManifestError(f"{name}: each file must be a JSON object")
    path = check_relative_path(data.get("path"), f"{name}: file path")
    # A dataset's files live in its own folder, so a name alone tells where its data is on disk.
    if path.parts[:3] != name.path.parts or len(path.parts) < 4:
        raise ManifestError(f"{name}: file path {str(path)!r} is not inside the dataset folder {name}/")
    url = data.get("url")
    if url is not None:
        check_relative_path(url, f"{name}: file url")
    size, digest = data.get("size"), data.get("sha256")
    if isinstance(size, bool) or not isinstance(size, int) or size < 0:
        raise ManifestError(f"{name}: {path}: size must be an integer >= 0, got {size!r}")
    if not isinstance(digest, str) or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise ManifestError(f"{name}: {path}: sha256 must be 64 lowercase hex digits, got {digest!r}")
    return FileEntry(path=str(path), size=size, sha256=digest, url=url)


def _summary_from_dict(name: DatasetName, data: Any) -> Summary:
    if data is None:
        return Summary()
    if not isinstance(data, Mapping):
        raise ManifestError(f"{name}: 'summary' must be a JSON object")

    def get(key: str, kind: type | tuple[type, ...]) -> Any:
        value = data.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, kind)):
            raise ManifestError(f"{name}: summary {key!r} has the wrong type: {value!r}")
        return value

    cost = get("cost_limit", (int, float))
    return Summary(
        task=get("task", str),
        collector=get("collector", str),
        cost_limit=float(cost) if cost is not None else None,
        episodes=get("episodes", int),
        steps=get("steps", int),
    )


def _check_unique(datasets: tuple[DatasetEntry, ...]) -> None:
    """Refuse duplicate names, and two files (of any datasets) at one path or one url."""
    names: set[str] = set()
    places: set[str] = set()
    for d in datasets:
        if str(d.name) in names:
            raise ManifestError(f"dataset {d.name} is listed twice")
        names.add(str(d.name))
        for f in d.files:
            for place in {f.path, f.source}:
                if place in places:
                    raise ManifestError(f"{d.name}: {place!r} is listed twice")
                places.add(place)
