"""A benchmark protocol: the splits, profile, training budget, validation schedule and warm-up every
leaderboard entry shares (docs/leaderboard.md, "The protocol"; ``configs/protocols/``).

A protocol file is a plain spec, not a LightningCLI config. :func:`overlay` turns it into the one
config layer a leaderboard puts last on an entry (data splits and sizes, the trainer's budget and
validation points, the warm-up and cosine schedule of a learned model, the feature caches), so the
numbers of a protocol live in one file and an entry cannot override them. :func:`check_data` refuses
a data module whose splits, profile or caches are not the protocol's before anything trains.

The budget is in training samples: ``epochs`` passes over a train split of ``train_samples`` scenes for
every learned entry, whatever its batch, so entries see the same data the same number of times. Warm-up
is a fraction of those steps (linear, then cosine to 0: ``PlannerModule``'s ``warmup_epochs`` and
``lr_schedule``). Validation runs ``evaluations`` times, evenly spaced, on the first ``val_scenes``
scenes of the validation split.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

from .data.cache import nest_dotted

# the stage whose samples the protocol fixes as a feature cache (part of its identity). The leaderboard also
# reads the splits it scores from caches (leaderboard.write_evaluation_caches_layer), which changes no score.
CACHEABLE = ("train",)


LATER_FIELDS = {"epochs": 1}  # field -> its default: fields added after the first protocol-2 runs (see identity)
PER_ENTRY_FIELDS = ("lr",)  # in each run's config hash instead of the protocol's identity


class ProtocolError(ValueError):
    """A protocol file, or a run that does not follow its protocol, with the field and the fix."""


@dataclass(frozen=True)
class Protocol:
    name: str
    train_split: str
    val_split: str
    test_split: str
    profile: str
    train_samples: int  # the train split's size in scenes: every learned entry trains epochs passes over it
    val_scenes: int  # the fixed validation subset: the first val_scenes scenes of val_split
    evaluations: int  # validations per run, evenly spaced over the epoch
    warmup_fraction: float  # of the epoch's optimiser steps, linear warm-up
    lr_schedule: str = "cosine"
    test_scenes: int | None = None  # the first test_scenes scenes of test_split (None: the whole split)
    cache: tuple[str, ...] = CACHEABLE  # stages read from a feature cache built once per data configuration
    cache_root: str = "results/cache"
    lr: tuple[tuple[str, float], ...] = ()  # (model class name, lr) of every family the lr sweep has chosen
    epochs: int = 1  # passes over the train_samples scenes

    @property
    def samples_seen(self) -> int:
        """Training samples every learned entry sees: ``epochs`` x ``train_samples``."""
        return self.epochs * self.train_samples

    def lr_of(self, model_class: str | None) -> float | None:
        """The protocol's lr for a model class (``mapworld.models.transfuser.TransFuser`` or its name)."""
        name = (model_class or "").rsplit(".", 1)[-1]
        return dict(self.lr).get(name)

    def identity(self) -> str:
        """sha256 (16 hex digits) of the protocol's fields: what every record of it carries. A field added
        after protocols were first run (:data:`LATER_FIELDS`) counts only when it is set, so the identity
        of a protocol that does not use it is the one its records already carry. ``lr`` never counts: a
        family's lr reaches its runs through their generated layer, in their config hash, so adding the
        pick of a family swept later leaves the finished runs of the others in the protocol."""
        fields_ = {k: v for k, v in asdict(self).items()
                   if k not in PER_ENTRY_FIELDS and not (k in LATER_FIELDS and v == LATER_FIELDS[k])}
        return hashlib.sha256(json.dumps(fields_, sort_keys=True).encode()).hexdigest()[:16]

    def splits(self) -> dict[str, str]:
        return {"train": self.train_split, "val": self.val_split, "test": self.test_split}


def load_protocol(path: str | Path) -> Protocol:
    """The protocol at ``path``; a missing, unknown or out-of-range field is named with the file."""
    from omegaconf import OmegaConf

    from .data.world.config import SPLITS

    if not Path(path).is_file():
        raise ProtocolError(f"protocol {path} does not exist")
    raw = OmegaConf.to_container(OmegaConf.load(path)) or {}
    known = {f.name for f in fields(Protocol)}
    for key in raw:
        if key not in known:
            raise ProtocolError(f"{path}: unknown field {key!r}; expected one of {sorted(known)}")
    missing = sorted(f.name for f in fields(Protocol) if f.name not in raw and f.default is MISSING)
    if missing:
        raise ProtocolError(f"{path}: missing field {missing[0]!r}")
    raw["cache"] = tuple(raw.get("cache", CACHEABLE))
    lrs = raw.get("lr") or {}
    if not isinstance(lrs, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                                            for v in lrs.values()):
        raise ProtocolError(f"{path}: lr must map model class names to positive learning rates, got {lrs!r}")
    raw["lr"] = tuple(sorted((str(k), float(v)) for k, v in lrs.items()))
    protocol = Protocol(**raw)
    for field in ("train_split", "val_split", "test_split"):
        if getattr(protocol, field) not in SPLITS:
            raise ProtocolError(f"{path}: {field}={getattr(protocol, field)!r} is not a split of the embedded "
                                f"world ({', '.join(SPLITS)})")
    for field in ("train_samples", "val_scenes", "evaluations", "test_scenes", "epochs"):
        value = getattr(protocol, field)
        if field == "test_scenes" and value is None:
            continue
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ProtocolError(f"{path}: {field}={value!r}: expected an integer >= 1")
    if protocol.evaluations % protocol.epochs:
        raise ProtocolError(f"{path}: evaluations={protocol.evaluations} is not a multiple of epochs="
                            f"{protocol.epochs}: validations are evenly spaced within each epoch")
    if not 0 <= protocol.warmup_fraction < 1:
        raise ProtocolError(f"{path}: warmup_fraction={protocol.warmup_fraction!r}: expected a number in [0, 1)")
    if protocol.test_split == protocol.val_split and protocol.test_scenes not in (None, protocol.val_scenes):
        raise ProtocolError(f"{path}: test_scenes={protocol.test_scenes} on the validation split: its size is "
                            f"val_scenes={protocol.val_scenes}")
    if protocol.lr_schedule not in ("constant", "cosine"):
        raise ProtocolError(f"{path}: lr_schedule={protocol.lr_schedule!r}: expected constant or cosine")
    unknown = sorted(set(protocol.cache) - set(CACHEABLE))
    if unknown:
        raise ProtocolError(f"{path}: cache: {unknown[0]!r} is not one of {', '.join(CACHEABLE)}")
    return protocol


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _size_keys(protocol: Protocol) -> dict:
    sizes = {f"{protocol.train_split}_size": protocol.train_samples, f"{protocol.val_split}_size": protocol.val_scenes}
    if protocol.test_scenes is not None:
        sizes[f"{protocol.test_split}_size"] = protocol.test_scenes
    return sizes


def overlay(protocol: Protocol, trainable: bool, settings: dict | None = None, caches: dict | None = None,
            model_class: str | None = None) -> dict:
    """The config layer that puts an entry on ``protocol``: the data splits, sizes and profile, the
    budget (``epochs`` passes, every batch) and validation points, and for a learned model the warm-up,
    schedule and the protocol's lr of its ``model_class`` (where it has one); ``settings`` (dotted keys: an lr of a sweep) and ``caches`` (split -> cache folder: the
    source's whole mapping, which replaces the entry's) on top."""
    init = {"profile": protocol.profile, "world": _size_keys(protocol)}
    if caches:
        init["cache"] = {split: str(path) for split, path in caches.items()}
    layer = {
        "data": {"class_path": "mapworld.data.datamodule.DrivingDataModule",
                 "init_args": {"train_split": protocol.train_split, "val_split": protocol.val_split,
                               "test_split": protocol.test_split,
                               "source": {"class_path": "mapworld.data.datamodule.WorldSource", "init_args": init}}},
        "trainer": {"max_epochs": protocol.epochs, "max_steps": -1, "limit_train_batches": None,
                    "limit_val_batches": None, "val_check_interval": protocol.epochs / protocol.evaluations,
                    "check_val_every_n_epoch": 1},
    }
    if trainable:
        layer["model"] = {"init_args": {"lr_schedule": protocol.lr_schedule, "warmup_steps": 0,
                                        "warmup_epochs": protocol.warmup_fraction * protocol.epochs,
                                        "schedule_epochs": None}}
        if protocol.lr_of(model_class) is not None:
            layer["model"]["init_args"]["lr"] = protocol.lr_of(model_class)
    return _merge(layer, nest_dotted(settings or {}))


def cache_folder(protocol: Protocol, spec) -> Path:
    """Where the feature cache of one data configuration's split lives: named by its spec (split
    identity, profile, sensors, groups, size), so entries with the same inputs share it and a cache
    of another configuration is never picked up."""
    digest = hashlib.sha256(json.dumps(asdict(spec), sort_keys=True, default=str).encode()).hexdigest()[:16]
    return Path(protocol.cache_root) / f"{spec.split}-{digest}"


def check_data(protocol: Protocol, data, where: str) -> None:
    """Refuse a data module that does not follow ``protocol`` (``where``: the entry, for the message):
    its splits, the embedded world's profile and split sizes, and every feature cache it reads (a cache
    of another split identity: an old world version, another profile or size)."""
    from .data.cache import CacheError
    from .data.datamodule import WorldSource

    for stage, split in protocol.splits().items():
        if data.splits[stage] != split:
            raise ProtocolError(f"{where}: {stage} split {data.splits[stage]!r} is not protocol {protocol.name}'s "
                                f"{split!r}")
    source = data.source
    if not isinstance(source, WorldSource):
        raise ProtocolError(f"{where}: protocol {protocol.name} is defined on the embedded world; the data "
                            f"source is a {type(source).__name__}")
    if source.profile != protocol.profile:
        raise ProtocolError(f"{where}: profile {source.profile!r} is not protocol {protocol.name}'s "
                            f"{protocol.profile!r}")
    for key, size in _size_keys(protocol).items():
        if getattr(source.world, key) != size:
            raise ProtocolError(f"{where}: world.{key}={getattr(source.world, key)} is not protocol "
                                f"{protocol.name}'s {size}")
    for split, folder in source.cache.items():
        if not (Path(folder) / "index.json").is_file():
            continue  # a protocol cache not built (or not finished) yet: the run builds it for this configuration
        try:
            source.dataset(split)
        except CacheError as err:
            raise ProtocolError(f"{where}: the {split} cache does not match protocol {protocol.name}: {err}") from None


def build_caches(data, workers: int = 2) -> list[str]:
    """Write every feature cache ``data`` names that does not exist yet (the world's samples of that
    split, as ``mapworld data cache`` writes them); the folders written."""
    from .data.cache import write_cache

    written = []
    for split, folder in data.source.cache.items():
        if (Path(folder) / "index.json").is_file():
            continue
        spec = data.source.cache_spec(split)
        write_cache(data.source.generator, spec, folder, workers=workers, progress=False)
        written.append(str(folder))
    return written
