"""Fetching release files: a verified cache, resumable HTTP(S) downloads, offline mode.

The cache holds ``<cache_dir>/<release>/<file>``, each written as ``<file>.part`` (resumed with an
HTTP ``Range`` request after a cut connection) and renamed into place only once its sha256 matches
the release's, as ``torch.hub.download_url_to_file`` does; a part that fails the check is deleted.
A cached file is hashed again whenever it is used. Files of a local release directory are used
where they lie, verified the same way.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import urllib.error
import urllib.request
from http.client import HTTPException
from pathlib import Path

from ..atomic import copy_atomic, write_atomic
from .pretrained import MANIFEST, IntegrityError, OfflineError, PretrainedCfg, Source, SourceError, sha256_of
from .settings import HubSettings, hub_settings

CHUNK = 1 << 20
TIMEOUT_S = 30.0
RETRIES = 3  # reconnections (each resuming where the last one stopped) before a download gives up


def _headers(source: Source | None) -> dict:
    headers = {"User-Agent": "mapworld-hub"}
    if source is not None and source.kind == "hf":
        from huggingface_hub import get_token

        token = get_token()
        if token:
            headers["Authorization"] = f"Bearer {token}"
    return headers


def fetch_bytes(url: str, source: Source | None = None) -> bytes:
    """A small remote file (an index) in one request."""
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=_headers(source)), timeout=TIMEOUT_S) as r:
            return r.read()
    except urllib.error.HTTPError as err:
        raise SourceError(f"{url}: HTTP {err.code} {err.reason}") from None
    except (urllib.error.URLError, HTTPException, OSError) as err:
        raise SourceError(f"{url}: unreachable ({getattr(err, 'reason', err)})") from None


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK), b""):
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock on the directory ``path`` or on a lock file beside the file ``path`` (ranks of
    one run fetching the same file take turns; writers of one release index too)."""
    if path.is_dir():
        fd = os.open(path, os.O_RDONLY)
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path.with_name(f".{path.name}.lock"), os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX)
        except ImportError:  # no fcntl (Windows): concurrent fetches of one file are not serialised
            pass
        yield
    finally:
        os.close(fd)


def download_url(url: str, dest: Path, sha256: str, size: int | None = None, progress: bool = True,
                 source: Source | None = None) -> Path:
    """``url`` to ``dest`` via ``dest.part``: resumed with ``Range`` on reconnection (up to
    :data:`RETRIES` times, and by a later call), verified against ``sha256``, then renamed."""
    part = dest.with_name(dest.name + ".part")
    last_error = None
    for _ in range(RETRIES + 1):
        start = part.stat().st_size if part.is_file() else 0
        if size is not None and start >= size:
            break
        headers = _headers(source) | ({"Range": f"bytes={start}-"} if start else {})
        try:
            with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=TIMEOUT_S) as response:
                resumed = response.status == 206
                total = size or (int(response.headers["Content-Length"]) + (start if resumed else 0)
                                 if response.headers.get("Content-Length") else None)
                done = _stream(response, part, "ab" if resumed else "wb", start if resumed else 0, total,
                               progress, dest.name)
            if total is not None and done < total:  # the server closed the connection early
                last_error = ConnectionError(f"closed after {done} of {total} bytes")
                continue
            last_error = None
            break
        except urllib.error.HTTPError as err:
            if err.code == 416 and start:  # the part is already whole
                last_error = None
                break
            raise SourceError(f"{url}: HTTP {err.code} {err.reason}") from None
        except (urllib.error.URLError, HTTPException, OSError) as err:
            last_error = err
    if last_error is not None:
        kept = part.stat().st_size if part.is_file() else 0
        raise SourceError(f"{url}: connection lost ({getattr(last_error, 'reason', last_error)}) after "
                          f"{RETRIES + 1} tries; {kept} bytes kept in {part}, the next download resumes there")
    got = file_sha256(part)
    if got != sha256 or (size is not None and part.stat().st_size != size):
        part.unlink()
        raise IntegrityError(f"{url}: sha256 {got} does not match the release's {sha256}; the download was "
                             "deleted and nothing was loaded")
    os.replace(part, dest)
    return dest


def _stream(response, part: Path, mode: str, done: int, total: int | None, progress: bool, label: str) -> int:
    """Append (``ab``) or write (``wb``) the response body to ``part``; the part's size after."""
    from tqdm.auto import tqdm

    part.parent.mkdir(parents=True, exist_ok=True)
    with open(part, mode) as out, tqdm(total=total, initial=done, unit="B", unit_scale=True, desc=label,
                                       disable=not progress or None, file=sys.stderr, leave=False) as bar:
        for block in iter(lambda: response.read(CHUNK), b""):
            out.write(block)
            bar.update(len(block))
            done += len(block)
    return done


def fetch_file(cfg: PretrainedCfg, filename: str, settings: HubSettings | None = None,
               progress: bool = True) -> Path:
    """A verified local copy of one release file: the cache's (hashed again), a local source's, or a
    fresh download from the first remote source that serves it (none when offline)."""
    return _fetch(cfg, filename, settings or hub_settings(), progress)[0]


def release_bytes(cfg: PretrainedCfg, filename: str, settings: HubSettings | None = None,
                  progress: bool = True) -> bytes:
    """The verified bytes of one release file (what is loaded is what was hashed; a cached or local
    copy is read and hashed once)."""
    path, data = _fetch(cfg, filename, settings or hub_settings(), progress)
    return data if data is not None else read_verified(path, cfg.file(filename).sha256)


def _fetch(cfg: PretrainedCfg, filename: str, settings: HubSettings, progress: bool) -> tuple[Path, bytes | None]:
    """(path, its verified bytes) of a cached or local copy, or (path of a fresh download, None)."""
    entry = cfg.file(filename)
    dest = settings.cache_dir / cfg.name / filename
    tried = []
    with _locked(dest):
        if dest.is_file():
            data = dest.read_bytes()
            if sha256_of(data) == entry.sha256:
                return dest, data
            dest.unlink()  # corrupt or from an older release of the same name: fetched again below
            tried.append(f"cached {dest}: sha256 mismatch, removed")
        for source in cfg.sources:
            relative = source.relative(cfg.name, filename)
            if not source.remote:
                path = source.path(relative)
                if not path.is_file():
                    tried.append(f"{path}: missing")
                    continue
                data = path.read_bytes()
                if sha256_of(data) == entry.sha256:
                    return path, data
                tried.append(f"{path}: sha256 does not match the release's {entry.sha256}")
                continue
            if settings.offline:
                tried.append(f"{source}: not fetched (offline)")
                continue
            try:
                return download_url(source.url(relative), dest, entry.sha256, entry.bytes, progress, source), None
            except SourceError as err:
                tried.append(str(err))
    if settings.offline and any(s.remote for s in cfg.sources):
        raise OfflineError(f"release {cfg.name}: {filename} is not in the cache ({dest}) and offline mode is on "
                           f"(MAPWORLD_OFFLINE / HF_HUB_OFFLINE); run `mapworld download {cfg.name}` once online. "
                           + "; ".join(tried))
    cls = IntegrityError if any("sha256" in t for t in tried) else SourceError
    raise cls(f"release {cfg.name}: no source gave a verified {filename}: " + "; ".join(tried))


def read_verified(path: Path, sha256: str) -> bytes:
    """The bytes of ``path``, refused unless they hash to ``sha256`` (hashed as read, so what is
    loaded is what was checked)."""
    data = path.read_bytes()
    got = sha256_of(data)
    if got != sha256:
        raise IntegrityError(f"{path}: sha256 {got} does not match the release's {sha256}; nothing was loaded")
    return data


def download_release(cfg: PretrainedCfg, to: Path | None = None, settings: HubSettings | None = None,
                     progress: bool = True) -> dict[str, Path]:
    """Every file of a release, verified; copied into ``to/<name>/`` when given (atomically per file,
    with the release's ``release.json``, so the folder is a release of its own)."""
    paths = {f.name: fetch_file(cfg, f.name, settings, progress) for f in cfg.files}
    if to is None:
        return paths
    folder = Path(to) / cfg.name
    folder.mkdir(parents=True, exist_ok=True)
    copied = {}
    for name, path in paths.items():
        copied[name] = copy_atomic(path, folder / name)
    write_atomic(folder / MANIFEST, json.dumps(cfg.manifest(), indent=1).encode())
    return copied
