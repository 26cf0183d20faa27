"""The registry of pretrained releases, in the style of timm's ``PretrainedCfg`` (docs/pretrained.md).

A release is named ``<zoo entry>.<tag>`` (``map_world.embedded``: MAP-World trained on the embedded
world); a bare zoo entry (``map_world``) names its first listed release, as timm's default tag.
Entries are read from the ``index.json`` of every configured source (:mod:`.settings`), so the
registry lists exactly the releases that exist at a source it can name. Each entry pins the sha256
and size of every file; a file is used only once its bytes match.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .settings import HubSettings, hub_settings

INDEX = "index.json"  # a source's list of releases
MANIFEST = "release.json"  # one release's entry, inside its folder
INDEX_FORMAT = "mapworld-releases/1"
NAME = re.compile(r"^[a-z0-9_]+\.[a-z0-9_-]+$")
MANIFEST_KEYS = ("name", "model", "class_path", "files", "metrics", "split", "data", "training", "created")


class HubError(RuntimeError):
    """A release that cannot be found, fetched, verified or loaded; the message says which and why."""


class UnknownRelease(HubError):
    pass


class IntegrityError(HubError):
    pass


class OfflineError(HubError):
    pass


class SourceError(HubError):
    pass


class ReleaseMismatch(HubError):
    """A release whose model is not the run's model (class, arguments or weights)."""


@dataclass(frozen=True)
class Source:
    """Where release files live: ``dir`` (a release directory), ``url`` (its HTTP(S) mirror), ``hf``
    (a Hugging Face Hub repo at ``revision``) or ``release`` (one release's own folder)."""

    kind: str
    location: str
    revision: str | None = None

    @classmethod
    def parse(cls, spec: str) -> Source:
        if spec.startswith("hf://"):
            repo, _, revision = spec[len("hf://"):].partition("@")
            if repo.count("/") != 1:
                raise SourceError(f"source {spec!r}: expected hf://<org>/<repo>[@<revision>]")
            return cls("hf", repo, revision or "main")
        if spec.startswith(("http://", "https://")):
            return cls("url", spec.rstrip("/"))
        path = spec[len("file://"):] if spec.startswith("file://") else spec
        return cls("dir", str(Path(path).expanduser().resolve()))

    @property
    def remote(self) -> bool:
        return self.kind in ("url", "hf")

    def relative(self, release: str, filename: str) -> str:
        return filename if self.kind == "release" else f"{release}/{filename}"

    def url(self, relative: str) -> str:
        if self.kind == "url":
            return f"{self.location}/{relative}"
        if self.kind == "hf":
            from huggingface_hub import constants, hf_hub_url

            # HF_ENDPOINT read now, not only when huggingface_hub was imported (a mirror set later works)
            endpoint = os.environ.get("HF_ENDPOINT") or constants.ENDPOINT
            return hf_hub_url(self.location, relative, revision=self.revision, endpoint=endpoint)
        raise ValueError(f"{self} is a local directory, not a URL")

    def path(self, relative: str) -> Path:
        return Path(self.location) / relative

    def __str__(self) -> str:
        return f"hf://{self.location}@{self.revision}" if self.kind == "hf" else self.location


@dataclass(frozen=True)
class ReleaseFile:
    name: str
    sha256: str
    bytes: int


@dataclass(frozen=True)
class PretrainedCfg:
    """One release: what it is (zoo entry, class, data, training), its files and where they are."""

    name: str
    model: str  # the zoo entry / registry name
    class_path: str
    files: tuple[ReleaseFile, ...]
    metrics: dict  # the scores of summary.json on ``split``
    split: str | None
    data: dict
    training: dict  # command, commit, seed, mapworld version
    created: str
    sources: tuple[Source, ...] = field(default=())

    @property
    def tag(self) -> str:
        return self.name.partition(".")[2]

    def file(self, name: str) -> ReleaseFile:
        for f in self.files:
            if f.name == name:
                return f
        raise UnknownRelease(f"release {self.name}: has no file {name!r} (files: {[f.name for f in self.files]})")

    def manifest(self) -> dict:
        """The JSON entry of ``index.json`` / ``release.json`` (without the sources)."""
        return {"name": self.name, "model": self.model, "class_path": self.class_path,
                "files": {f.name: {"sha256": f.sha256, "bytes": f.bytes} for f in self.files},
                "metrics": self.metrics, "split": self.split, "data": self.data, "training": self.training,
                "created": self.created}

    @classmethod
    def from_manifest(cls, entry: dict, sources: tuple[Source, ...], where: str) -> PretrainedCfg:
        if not isinstance(entry, dict):
            raise SourceError(f"{where}: a release entry must be a mapping")
        missing = [k for k in MANIFEST_KEYS if k not in entry]
        if missing:
            raise SourceError(f"{where}: the release entry lacks the key {missing[0]!r}")
        if not NAME.match(str(entry["name"])):
            raise SourceError(f"{where}: release name {entry['name']!r} is not <zoo entry>.<tag> (a-z, 0-9, _ and -)")
        try:
            files = tuple(ReleaseFile(n, str(f["sha256"]).lower(), int(f["bytes"])) for n, f in entry["files"].items())
        except (AttributeError, KeyError, TypeError, ValueError):
            raise SourceError(f"{where}: release {entry['name']!r}: files must map a name to its sha256 and bytes") \
                from None
        for f in files:
            if not re.fullmatch(r"[0-9a-f]{64}", f.sha256) or "/" in f.name or f.name.startswith("."):
                raise SourceError(f"{where}: release {entry['name']!r}: file {f.name!r} has a bad name or sha256")
        return cls(entry["name"], entry["model"], entry["class_path"], files, dict(entry["metrics"] or {}),
                   entry["split"], dict(entry["data"] or {}), dict(entry["training"] or {}), entry["created"],
                   sources)


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _cached_index(source: Source, settings: HubSettings) -> Path:
    return settings.cache_dir / "indexes" / f"{hashlib.sha256(str(source).encode()).hexdigest()[:16]}.json"


def _parse_index(data: bytes, where: str) -> dict:
    try:
        index = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SourceError(f"{where}: not a release index ({err})") from None
    if not isinstance(index, dict) or index.get("format") != INDEX_FORMAT or not isinstance(index.get("releases"), dict):
        raise SourceError(f"{where}: not a release index (expected format {INDEX_FORMAT!r} and a releases mapping)")
    return index["releases"]


def read_index(source: Source, settings: HubSettings) -> dict:
    """The releases a source lists: a directory's ``index.json``; a remote index fetched and cached
    (the cached copy serves offline and when the source is unreachable, saying so)."""
    from ..atomic import write_atomic
    from .download import fetch_bytes

    if not source.remote:
        path = source.path(INDEX)
        if not path.is_file():
            raise SourceError(f"{path}: no release index (a release directory holds index.json; "
                              "`mapworld export` / `mapworld release` write it)")
        return _parse_index(path.read_bytes(), str(path))
    cached = _cached_index(source, settings)
    url = source.url(INDEX)
    if not settings.offline:
        try:
            data = fetch_bytes(url)
            releases = _parse_index(data, url)
            write_atomic(cached, data)
            return releases
        except SourceError as err:
            if not cached.is_file():
                raise
            print(f"mapworld hub: {err}; using the index cached at {cached}", file=sys.stderr)
    if not cached.is_file():
        raise OfflineError(f"{url}: offline (MAPWORLD_OFFLINE / HF_HUB_OFFLINE) and no cached copy of the index")
    return _parse_index(cached.read_bytes(), str(cached))


def pretrained_cfgs(settings: HubSettings | None = None) -> tuple[dict[str, PretrainedCfg], list[str]]:
    """Every release the configured sources list, and what went wrong with the others. A release
    listed by several sources with the same files gets them all as mirrors (tried in order); one with
    other files is kept from the first source that lists it."""
    settings = settings or hub_settings()
    cfgs: dict[str, PretrainedCfg] = {}
    problems = []
    for spec in settings.sources:
        try:
            source = Source.parse(spec)
            releases = read_index(source, settings)
            for name, entry in releases.items():
                cfg = PretrainedCfg.from_manifest(entry, (source,), f"{source} {INDEX} [{name}]")
                if name in cfgs:
                    if cfgs[name].files == cfg.files:
                        cfgs[name] = PretrainedCfg(**{**cfgs[name].__dict__, "sources": cfgs[name].sources + (source,)})
                    else:
                        problems.append(f"{source}: {name} differs from the one at {cfgs[name].sources[0]}; "
                                        "the first is used")
                else:
                    cfgs[name] = cfg
        except HubError as err:
            problems.append(str(err))
    return cfgs, problems


def list_pretrained(pattern: str = "*", settings: HubSettings | None = None) -> list[str]:
    """Release names matching a shell-style ``pattern`` (``map_world.*``), sorted."""
    return sorted(n for n in pretrained_cfgs(settings)[0] if fnmatch.fnmatch(n, pattern))


def release_from_folder(folder: Path) -> PretrainedCfg:
    """A release read from its own folder (``release.json`` beside the files)."""
    path = folder / MANIFEST
    try:
        entry = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise SourceError(f"{path}: not a release manifest ({err})") from None
    return PretrainedCfg.from_manifest(entry, (Source("release", str(folder.resolve())),), str(path))


def get_pretrained_cfg(name: str, settings: HubSettings | None = None) -> PretrainedCfg:
    """The release ``name`` (``<entry>.<tag>``, a bare zoo entry for its first release, or the path of
    a release folder); an unknown name is refused with the known ones listed."""
    if "/" in name or name.startswith(".") or Path(name).is_dir():
        return release_from_folder(Path(name))
    settings = settings or hub_settings()
    cfgs, problems = pretrained_cfgs(settings)
    if name in cfgs:
        return cfgs[name]
    by_entry = [n for n in cfgs if n.partition(".")[0] == name]
    if "." not in name and by_entry:
        return cfgs[by_entry[0]]
    known = ", ".join(sorted(cfgs)) or "none"
    where = ", ".join(settings.sources) or ("no source is configured: set MAPWORLD_RELEASES to a release "
                                            "directory or mirror, or release_url in " + str(Path("~/.config/mapworld/hub.yaml")))
    note = "; " + "; ".join(problems) if problems else ""
    raise UnknownRelease(f"unknown release {name!r}; known: {known} (sources: {where}){note}")
