"""Feature cache: a split written once as checksummed shards, read back bit-identically.

Layout of a cache directory (one split)::

    DIR/index.json              format, split identity, flags, groups, shard list with checksums
    DIR/shards/shard-00000/     one ``<group>.<key>.npy`` per array key, stacked over the shard's
                                samples, and ``manifest.json`` (sample range, meta strings, sha256
                                of every file)

Arrays are stored losslessly in compact dtypes (camera as uint8 x / 255, LiDAR as uint8 counts / 5,
class maps as uint8) and decoded with the same arithmetic the world uses, so a cached sample
equals the on-the-fly one bit for bit; encoding refuses any value it could not restore. The scene's
rasters (``scene.*`` with two or more axes: the scorer's maps, about 4 MB a scene at ``default``
and mostly constant) are zlib-compressed one sample at a time (``<key>.zlib``, with
``<key>.offsets.npy`` and the dtype and shape in the manifest), about 100 x smaller, so a sample is
still read alone. Each
shard is built in a temporary directory and renamed into place, so an interrupted run leaves
no half-written shard and a rerun resumes with the missing ones. Checksums are verified when a
shard is first opened by a reader and by ``mapworld data verify DIR``, not on every read.

The writer takes any *sampler* with ``sample(split, i)`` (a contract sample, numpy) and
``token(split, i)``: the embedded world or a NAVSIM source. A sample that fails (a missing
sensor file, say) keeps its shard from being written; every other sample is still tried, the
failed tokens and their errors go to ``DIR/failed.json``, the complete shards stay, and the
index is written only once every shard exists (a rerun after fixing the data finishes it).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import shutil
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from ..atomic import write_json
from ..core.targets import HIST_MAX_PER_PIXEL
from ..progress import progress as report_progress
from .contract import ContractError, Dims, to_torch, validate
from .source import is_training_split

FORMAT = "mapworld-cache-1"
_SCALED = {"camera": 255.0, "lidar": float(HIST_MAX_PER_PIXEL)}  # float feature = uint8 / scale


class CacheError(RuntimeError):
    """A cache directory is missing, unreadable, corrupted or built for another configuration."""


@dataclass(frozen=True)
class CacheSpec:
    """What a cache holds; a reader refuses a cache whose spec differs from its configuration."""

    identity: str  # world.config.split_identity
    split: str
    profile: str
    sensors: bool
    future_sensors: bool
    groups: tuple[str, ...]
    size: int
    shard_size: int
    evaluation: bool | None = None  # samples carry the eval-only keys; None: every split but "train"

    def rebuild_hint(self, directory) -> str:
        flags = (" --sensors" if self.sensors else "") + (" --future-sensors" if self.future_sensors else "")
        return (f"rebuild it with: mapworld data cache --split {self.split} --profile {self.profile}{flags} "
                f"--groups {','.join(self.groups)} --to {directory}")


def _codec(key: str) -> str:
    leaf = key.rsplit(".", 1)[-1].removeprefix("future_")
    if leaf in _SCALED:
        return leaf
    if leaf in ("bev_semantic", "future_bev_semantic", "frame_bev_semantic", "agent_class"):
        return "uint8"
    return "raw"


def encode(key: str, value: np.ndarray) -> np.ndarray:
    codec = _codec(key)
    if codec == "raw":
        return value
    if codec == "uint8":
        out = value.astype(np.uint8)
    else:
        out = np.rint(value * _SCALED[codec]).astype(np.uint8)
    if not np.array_equal(decode(key, out), value):
        raise CacheError(f"cache: {key} holds values the {codec} codec cannot store exactly")
    return out


def decode(key: str, stored: np.ndarray) -> np.ndarray:
    codec = _codec(key)
    if codec == "raw":
        return np.asarray(stored)
    if codec == "uint8":
        return np.asarray(stored).astype(np.int64)
    return np.asarray(stored).astype(np.float32) / np.float32(_SCALED[codec])


def compressed(key: str, value: np.ndarray) -> bool:
    """Whether ``key`` is stored zlib-compressed per sample (the module docstring)."""
    return key.startswith("scene.") and np.ndim(value) >= 2


def _write_compressed(tmp: Path, key: str, values: list[np.ndarray]) -> dict:
    blobs = [zlib.compress(np.ascontiguousarray(v).tobytes(), 1) for v in values]
    (tmp / f"{key}.zlib").write_bytes(b"".join(blobs))
    np.save(tmp / f"{key}.offsets.npy", np.cumsum([0] + [len(b) for b in blobs]).astype(np.int64))
    return {"dtype": values[0].dtype.str, "shape": list(values[0].shape)}


def _flatten(node: dict, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for k, v in node.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def nest_dotted(flat: dict) -> dict:
    """``{"a.b": v}`` as ``{"a": {"b": v}}`` (the inverse of flattening nested keys with dots)."""
    out: dict = {}
    for path, v in flat.items():
        node = out
        *parents, leaf = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = v
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _shard_name(i: int) -> str:
    return f"shard-{i:05d}"


# -- writing ---------------------------------------------------------------------------------

def _build_shard(job) -> dict:
    """The shard's manifest, or ``{"shard": s, "failed": [{index, token, error}, ...]}`` if a sample failed."""
    sampler, split, directory, shard, first, count, groups = job
    final = Path(directory) / "shards" / _shard_name(shard)
    if (final / "manifest.json").exists():
        return json.loads((final / "manifest.json").read_text())
    arrays: dict[str, list] = {}
    meta, failed = [], []
    for i in range(first, first + count):
        try:
            sample = sampler.sample(split, i)
        except Exception as err:  # noqa: BLE001 - reported with its token; the other samples go on
            failed.append({"index": i, "token": sampler.token(split, i), "error": f"{type(err).__name__}: {err}"})
            continue
        meta.append(sample["meta"])
        for key, value in _flatten({g: sample[g] for g in groups if g != "meta"}).items():
            arrays.setdefault(key, []).append(encode(key, value))
    if failed:
        return {"shard": shard, "failed": failed}
    tmp = Path(directory) / "shards" / f"{_shard_name(shard)}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    packed = {key: _write_compressed(tmp, key, values) for key, values in arrays.items() if compressed(key, values[0])}
    for key, values in arrays.items():
        if key not in packed:
            np.save(tmp / f"{key}.npy", np.stack(values))
    files = {path.name: _sha256(path) for path in sorted(tmp.iterdir())}
    manifest = {"shard": shard, "first": first, "count": count, "meta": meta, "files": files, "compressed": packed}
    (tmp / "manifest.json").write_text(json.dumps(manifest))
    os.replace(tmp, final)  # atomic: a shard is there whole or not at all
    return manifest


_WORKER_SAMPLER = {}


def _init_worker(sampler) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER_SAMPLER["sampler"] = sampler


def _build_in_worker(job) -> dict:
    return _build_shard((_WORKER_SAMPLER["sampler"], *job))


def write_cache(sampler, spec: CacheSpec, directory, workers: int = 2, progress: bool = True) -> Path:
    """Write (or resume writing) ``spec.split`` of ``sampler`` to ``directory``; returns the index path.

    Raises :class:`CacheError` after the other shards are written if any sample failed (see the
    module docstring: ``DIR/failed.json``)."""
    directory = Path(directory)
    (directory / "shards").mkdir(parents=True, exist_ok=True)
    index_path = directory / "index.json"
    if index_path.exists():
        existing = read_index(directory)
        if existing["spec"] != _spec_dict(spec):
            raise CacheError(f"cache {directory} was built for another configuration; "
                             "choose an empty directory or remove it")
    for stale in (directory / "shards").glob("*.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)  # left by an interrupted run
    jobs = [(spec.split, str(directory), s, first, min(spec.shard_size, spec.size - first), spec.groups)
            for s, first in enumerate(range(0, spec.size, spec.shard_size))]
    label = f"data cache {spec.split} (shards)"

    def shown(items):
        return report_progress(items, total=len(jobs), label=label) if progress else items

    if workers > 1 and len(jobs) > 1:
        with mp.get_context("fork").Pool(workers, initializer=_init_worker, initargs=(sampler,)) as pool:
            manifests = list(shown(pool.imap_unordered(_build_in_worker, jobs)))
    else:
        manifests = [_build_shard((sampler, *job)) for job in shown(jobs)]
    manifests.sort(key=lambda m: m["shard"])
    report = directory / "failed.json"
    failed = [f for m in manifests for f in m.get("failed", ())]
    if failed:
        _atomic_json(report, {"split": spec.split, "failed": failed,
                              "incomplete_shards": [_shard_name(m["shard"]) for m in manifests if "failed" in m]})
        raise CacheError(f"cache {directory}: {len(failed)} sample(s) failed (first: {failed[0]['token']}: "
                         f"{failed[0]['error']}); all are listed in {report}. The other "
                         f"{sum('failed' not in m for m in manifests)} shard(s) are written; fix the data and rerun "
                         "to finish the cache")
    report.unlink(missing_ok=True)
    index = {"format": FORMAT, "spec": _spec_dict(spec),
             "shards": [{"name": _shard_name(m["shard"]), "first": m["first"], "count": m["count"],
                         "files": m["files"]} for m in manifests]}
    _atomic_json(index_path, index)
    return index_path


def _atomic_json(path: Path, payload: dict) -> None:
    write_json(path, payload, indent=1)


def _spec_dict(spec: CacheSpec) -> dict:
    d = asdict(spec)
    d["groups"] = list(spec.groups)
    return d


# -- reading ---------------------------------------------------------------------------------

def read_index(directory) -> dict:
    directory = Path(directory)
    path = directory / "index.json"
    if not directory.is_dir():
        raise CacheError(f"cache directory {directory} does not exist or is not a directory")
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise CacheError(f"cache {directory}: no index.json (an unfinished or foreign directory); "
                         "rerun mapworld data cache to finish it") from None
    except (OSError, ValueError) as err:
        raise CacheError(f"cache {directory}: cannot read {path.name} ({err})") from None
    if index.get("format") != FORMAT:
        raise CacheError(f"cache {directory}: format {index.get('format')!r}, expected {FORMAT!r}")
    return index


def verify_shard(directory, entry: dict, spec: CacheSpec) -> None:
    """Check one shard's files against the index; raise :class:`CacheError` naming the shard."""
    shard_dir = Path(directory) / "shards" / entry["name"]
    for name, digest in entry["files"].items():
        path = shard_dir / name
        try:
            ok = _sha256(path) == digest
        except OSError as err:
            raise CacheError(f"cache shard {shard_dir}: cannot read {name} ({err}); "
                             f"{spec.rebuild_hint(directory)} (delete the shard first)") from None
        if not ok:
            raise CacheError(f"cache shard {shard_dir} is corrupted ({name} fails its checksum); delete "
                             f"{shard_dir} and {spec.rebuild_hint(directory)}")


def verify_cache(directory) -> dict:
    """Verify every shard of a cache; returns a summary, raises :class:`CacheError` on the first bad one."""
    index = read_index(directory)
    spec = CacheSpec(**{**index["spec"], "groups": tuple(index["spec"]["groups"])})
    covered = sum(e["count"] for e in index["shards"])
    if covered != spec.size:
        raise CacheError(f"cache {directory}: shards hold {covered} samples, the split has {spec.size}")
    nbytes = 0
    for entry in index["shards"]:
        verify_shard(directory, entry, spec)
        nbytes += sum((Path(directory) / "shards" / entry["name"] / n).stat().st_size for n in entry["files"])
    return {"cache": str(directory), "split": spec.split, "identity": spec.identity, "samples": spec.size,
            "shards": len(index["shards"]), "bytes": nbytes, "bytes_per_sample": round(nbytes / max(spec.size, 1))}


class _Compressed:
    """One shard's per-sample zlib blobs of a key, indexed like the stacked array they replace."""

    def __init__(self, shard_dir: Path, key: str, layout: dict):
        self.blob = np.load(shard_dir / f"{key}.offsets.npy"), np.memmap(shard_dir / f"{key}.zlib", np.uint8, "r")
        self.dtype, self.shape = np.dtype(layout["dtype"]), tuple(layout["shape"])

    def __getitem__(self, j: int) -> np.ndarray:
        offsets, data = self.blob
        raw = bytearray(zlib.decompress(data[offsets[j]:offsets[j + 1]].tobytes()))
        return np.frombuffer(raw, self.dtype).reshape(self.shape)


class CachedDataset(Dataset):
    """Samples read from a cache directory; refuses a cache built for another configuration."""

    def __init__(self, directory, expected: CacheSpec, dims: Dims):
        self.directory = Path(directory)
        index = read_index(self.directory)
        stored = index["spec"]
        want = _spec_dict(expected)
        mismatch = [k for k in ("identity", "split", "profile", "sensors", "future_sensors", "size")
                    if stored.get(k) != want[k]]
        if mismatch:
            k = mismatch[0]
            raise CacheError(f"cache {self.directory} holds {k}={stored.get(k)!r} but the data config asks for "
                             f"{want[k]!r}; {expected.rebuild_hint(self.directory)}")
        self.spec = CacheSpec(**{**stored, "groups": tuple(stored["groups"])})
        self.shards = index["shards"]
        self.dims = dims
        self._open: dict[int, tuple[dict, list]] = {}

    def __len__(self) -> int:
        return self.spec.size

    def shard_ranges(self) -> list[tuple[int, int]]:
        """(first sample, count) of every shard, for samplers that keep each rank on its own shards."""
        return [(e["first"], e["count"]) for e in self.shards]

    def opened_shards(self) -> list[int]:
        return sorted(self._open)

    def open_shards(self) -> None:
        """Open (and verify) every shard now instead of on first read."""
        for s in range(len(self.shards)):
            self._shard(s)

    def _shard(self, s: int):
        if s not in self._open:
            entry = self.shards[s]
            verify_shard(self.directory, entry, self.spec)
            shard_dir = self.directory / "shards" / entry["name"]
            manifest = json.loads((shard_dir / "manifest.json").read_text())
            packed = manifest.get("compressed", {})
            arrays = {name[:-4]: np.load(shard_dir / name, mmap_mode="r") for name in entry["files"]
                      if name.endswith(".npy") and name[:-len(".offsets.npy")] not in packed}
            for key, layout in packed.items():
                arrays[key] = _Compressed(shard_dir, key, layout)
            self._open[s] = (arrays, manifest["meta"])
        return self._open[s]

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.spec.size:
            raise IndexError(f"index {index} out of range for cached split {self.spec.split!r} of size "
                             f"{self.spec.size}")
        s = index // self.spec.shard_size
        arrays, meta = self._shard(s)
        j = index - self.shards[s]["first"]
        flat = {k: decode(k, np.array(a[j])) for k, a in arrays.items()}
        sample = nest_dotted(flat)
        sample["meta"] = meta[j]
        for group in ("features", "targets", "scene"):
            sample.setdefault(group, {})
        try:
            evaluation = not is_training_split(self.spec.split) if self.spec.evaluation is None else self.spec.evaluation
            validate(sample, self.dims, evaluation=evaluation, sensors=self.spec.sensors,
                     future_sensors=self.spec.future_sensors, groups=self.spec.groups)
        except ContractError as err:
            raise ContractError(f"cache {self.directory} sample {index}: {err}") from None
        return to_torch(sample)
