"""``mapworld leaderboard``: zoo entries trained and scored side by side over seeds, in the paper's tables.

A leaderboard config (``configs/leaderboard.yaml``) lists entries (a zoo config, the commands that
prepare its files, optionally a checkpoint to test instead of training), seeds, overlays layered on
every entry and the entry the others are compared with. For every entry x seed, in a process of its
own: the prepare commands (``mapworld anchors ... --if-missing``), ``mapworld fit`` on the entry's
own schedule, ``mapworld test`` of the best checkpoint on the split and of the last one (where it is
another step), each logged to a file as from a shell; the record keeps the validation curve and
whether its last two points still rise. A run that finished has a ``record.json`` and is not redone while its configs are unchanged
(an interrupted leaderboard resumes); a run that fails is recorded as failed with its log and the
others go on.

:func:`collect` reads every run's per-scene CSV and writes ``leaderboard.md`` / ``.csv`` / ``.json``
and two PNG plots into the results folder: means +- standard deviation over seeds, a 95 % interval
of the seed-averaged PDMS by a bootstrap over scenes, and for the reference entry against each
other a paired bootstrap of the per-scene PDMS difference (the same scenes for both).
"""

from __future__ import annotations

import csv
import datetime
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_open, write_json
from .data.cache import nest_dotted
from .metrics.intervals import bootstrap_mean, paired_bootstrap, paired_bootstrap_over_seeds
from .progress import duration
from .protocol import Protocol, ProtocolError, build_caches, cache_folder, check_data, load_protocol
from .protocol import overlay as protocol_overlay

RECORD = "record.json"
FITTED = "fitted.json"  # what a finished fit gives the tests: an interrupted run resumes after it
V1 = ("v1_nc", "v1_dac", "v1_ep", "v1_ttc", "v1_c", "pdms")
V2 = ("v2_nc", "v2_dac", "v2_ddc", "v2_tlc", "v2_ep", "v2_ttc", "v2_lk", "v2_hc", "v2_ec", "epdms")
OPEN_LOOP = tuple(f"ol_{m}_at_{t}s" for m in ("l2", "col") for t in (1, 2, 3))
MULTIMODAL = ("mm_coverage", "mm_min_ade_true", "mm_diversity", "mm_collapse", "mm_nll")  # from the summaries
# per scene (metrics.scorer.MODE_KEYS): the selected mode against the oracle and the weighted mix
MODE_SELECTION = ("mm_selected_pdms", "mm_oracle_pdms", "mm_weighted_pdms", "mm_argmax_accuracy", "mm_p_ce_spearman")
LOWER_IS_BETTER = {*(k for k in OPEN_LOOP), "mm_min_ade_true", "mm_collapse", "mm_nll", "latency_ms"}


class LeaderboardError(ValueError):
    """A leaderboard config or results folder that cannot be used, with the reason."""


@dataclass(frozen=True)
class Entry:
    name: str
    configs: tuple[str, ...]  # the zoo config, then the entry's own overlays (an ablation's)
    prepare: tuple[tuple[str, ...], ...] = ()
    ckpt: str | None = None
    tables: tuple[str, ...] = ()  # the ablation tables this entry is a row of (none: the main tables)
    seeds: tuple[int, ...] | None = None  # the entry's own seeds (none: the plan's)
    settings: tuple[tuple[str, object], ...] = ()  # dotted config keys set on top (an lr of a sweep)


@dataclass(frozen=True)
class Plan:
    source: str
    results: Path
    split: str
    seeds: tuple[int, ...]
    reference: str | None
    overlays: tuple[str, ...]
    entries: tuple[Entry, ...]
    quick: bool
    protocol: Protocol | None = None
    protocol_file: str | None = None
    also_test: tuple[str, ...] = ()  # other splits every run is tested on too (its best checkpoint)
    compare: tuple[tuple[str, str], ...] = ()  # entry pairs compared scene by scene, seeds resampled too

    def own_layers(self, entry: Entry) -> list[str]:
        """The entry's configs and the plan's overlays, as written by hand."""
        return [*entry.configs, *self.overlays]

    def generated_layer(self, entry: Entry) -> Path | None:
        """The config layer the leaderboard writes on top of an entry (:func:`write_generated_layers`): the
        protocol's settings and the entry's own ``set``; None where there is neither."""
        if self.protocol is None and not entry.settings:
            return None
        return self.results / "overlays" / f"{entry.name}.yaml"

    def layers(self, entry: Entry) -> list[str]:
        top = self.generated_layer(entry)
        return self.own_layers(entry) + ([str(top)] if top is not None else [])

    def seeds_of(self, entry: Entry) -> tuple[int, ...]:
        """The entry's own ``seeds`` where it has them, else the plan's; ``--quick`` runs the quick
        section's seeds for every entry."""
        return entry.seeds if entry.seeds is not None and not self.quick else self.seeds


def load_plan(path: str, quick: bool = False, results: str | None = None, overlays: list[str] | None = None) -> Plan:
    """The leaderboard config at ``path``; ``quick`` applies its ``quick`` section (seeds, overlays,
    protocol); ``overlays`` are layered after the config's own (``mapworld leaderboard --overlay``)."""
    extra = list(overlays or [])
    from omegaconf import OmegaConf

    raw = OmegaConf.to_container(OmegaConf.load(path))
    known = {"results", "split", "seeds", "reference", "overlays", "entries", "quick", "protocol", "also_test",
             "compare"}
    for key in raw:
        if key not in known:
            raise LeaderboardError(f"{path}: unknown key {key!r}; expected one of {sorted(known)}")
    section = raw.get("quick") or {}
    if quick and not section:
        raise LeaderboardError(f"{path}: --quick needs a 'quick' section (seeds, overlays, protocol)")
    seeds = section.get("seeds", raw.get("seeds", [0])) if quick else raw.get("seeds", [0])
    overlays = list(raw.get("overlays") or []) + (list(section.get("overlays") or []) if quick else []) + extra
    entries = []
    for i, item in enumerate(raw.get("entries") or []):
        where = f"{path}: entries[{i}]"
        unknown = set(item) - {"name", "config", "prepare", "ckpt", "table", "seeds", "set"}
        if unknown:
            raise LeaderboardError(f"{where}: unknown key {sorted(unknown)[0]!r}")
        if "name" not in item or "config" not in item:
            raise LeaderboardError(f"{where}: needs 'name' and 'config'")
        configs = tuple(item["config"] if isinstance(item["config"], list) else [item["config"]])
        for config in configs:
            if not Path(config).is_file():
                raise LeaderboardError(f"{where} ({item['name']}): unknown zoo entry, {config} does not exist")
        if item.get("ckpt") and not Path(item["ckpt"]).is_file():
            raise LeaderboardError(f"{where} ({item['name']}): checkpoint {item['ckpt']} does not exist")
        tables = item.get("table") or ()
        entry_seeds = item.get("seeds")
        if entry_seeds is not None and (not isinstance(entry_seeds, list) or not entry_seeds
                                        or not all(isinstance(v, int) for v in entry_seeds)):
            raise LeaderboardError(f"{where} ({item['name']}): seeds must be a non-empty list of integers, "
                                   f"got {entry_seeds!r}")
        settings = item.get("set") or {}
        if not isinstance(settings, dict) or not all(isinstance(k, str) and "." in k for k in settings):
            raise LeaderboardError(f"{where} ({item['name']}): set must map dotted config keys "
                                   f"(model.init_args.lr) to values, got {settings!r}")
        entries.append(Entry(item["name"], configs, tuple(tuple(str(a) for a in c) for c in item.get("prepare") or ()),
                             item.get("ckpt"), tuple([tables] if isinstance(tables, str) else tables),
                             None if entry_seeds is None else tuple(entry_seeds), tuple(sorted(settings.items()))))
    names = [e.name for e in entries]
    if not entries or len(set(names)) != len(names):
        raise LeaderboardError(f"{path}: entries must be a non-empty list of distinct names (got {names})")
    for overlay in overlays:
        if not Path(overlay).is_file():
            raise LeaderboardError(f"{path}: overlay {overlay} does not exist")
    reference = raw.get("reference")
    if reference is not None and reference not in names:
        raise LeaderboardError(f"{path}: reference {reference!r} is not one of the entries {names}")
    folder = Path(results or raw.get("results", "results/leaderboard"))
    if quick and results is None:
        folder = folder.with_name(folder.name + "_quick")
    split = str(raw.get("split", "test"))
    protocol, protocol_file = None, section.get("protocol", raw.get("protocol")) if quick else raw.get("protocol")
    if protocol_file:
        try:
            protocol = load_protocol(protocol_file)
        except ProtocolError as err:
            raise LeaderboardError(f"{path}: protocol: {err}") from None
        if split != protocol.test_split:
            raise LeaderboardError(f"{path}: split {split!r} is not the test split of protocol {protocol.name} "
                                   f"({protocol_file}: {protocol.test_split!r})")
    compare = [tuple(p) for p in raw.get("compare") or []]
    for pair in compare:
        if len(pair) != 2 or any(name not in names for name in pair):
            raise LeaderboardError(f"{path}: compare: {list(pair)} is not a pair of entries of {names}")
    also_test = tuple(str(s) for s in raw.get("also_test") or ())
    if split in also_test:
        raise LeaderboardError(f"{path}: also_test: {split!r} is the split every entry is tested on already")
    return Plan(str(path), folder, split, tuple(int(s) for s in seeds), reference, tuple(overlays), tuple(entries),
                quick, protocol, protocol_file, also_test, tuple(compare))


def files_hash(paths: list[str]) -> str:
    """sha256 (16 hex digits) over what the files say, in order: a YAML config's parsed content (so
    comments and layout do not count), any other file's bytes (a checkpoint)."""
    h = hashlib.sha256()
    for p in paths:
        h.update(_content(Path(p).read_bytes(), str(p)))
    return h.hexdigest()[:16]


def files_hash_at(commit: str, paths: list[str]) -> str:
    """:func:`files_hash` of the files as they were at ``commit`` (``git show``)."""
    h = hashlib.sha256()
    for p in paths:
        data = subprocess.run(["git", "show", f"{commit}:{p}"], capture_output=True, check=True).stdout
        h.update(_content(data, str(p)))
    return h.hexdigest()[:16]


def made_with_committed_configs(record: dict) -> bool:
    """Whether a run's ``config_hash`` is that of its configs at its commit: what an archived run of an
    earlier protocol is checked against. A run may have used uncommitted edits of its configs (its commit
    then reads ``<commit>-dirty``, or not where the record predates that mark) or files its leaderboard
    generated (the protocol layer, committed with the results); those are the configs of the next commit
    that changed them, where the edit or the results landed."""
    files = record["configs"] + ([record["given_ckpt"]] if record.get("given_ckpt") else [])
    base = record["commit"].removesuffix("-dirty")
    later = subprocess.run(["git", "log", "--format=%H", f"{base}..HEAD", "--", *files], capture_output=True,
                           text=True, check=True).stdout.split()

    def hash_at(commit: str) -> str | None:
        try:
            return files_hash_at(commit, files)
        except subprocess.CalledProcessError:  # a file not committed yet: a generated layer added with the results
            return None

    return any(hash_at(c) == record["config_hash"] for c in [base] + later[-1:])


def _content(data: bytes, name: str) -> bytes:
    if not name.endswith((".yaml", ".yml")):
        return data
    from omegaconf import OmegaConf

    parsed = OmegaConf.to_container(OmegaConf.create(data.decode()), resolve=False)
    return json.dumps(parsed, sort_keys=True).encode()


def bytes_hash(blobs: list[bytes]) -> str:
    """The hash records written before content hashing hold: sha256 over the files' bytes."""
    h = hashlib.sha256()
    for b in blobs:
        h.update(b)
    return h.hexdigest()[:16]


def rehash_records(results: Path) -> list[str]:
    """Move records written with the byte hash to the content hash, where that is provably the same run.

    A record qualifies if today's files, or its configs at its recorded commit (``git show``), have the
    byte hash it holds, and say the same as today's files; its ``config_hash`` is replaced (the byte hash is kept
    as ``config_hash_bytes``). Returns the records changed; others are left as they are."""
    changed = []
    for path in sorted(Path(results).glob("runs/*/seed_*/" + RECORD)):
        record = json.loads(path.read_text())
        files = record["configs"] + ([record["given_ckpt"]] if record.get("given_ckpt") else [])
        if record.get("config_hash") == files_hash(files):
            continue
        today = [Path(f).read_bytes() for f in files]
        if bytes_hash(today) == record.get("config_hash"):
            old = today  # today's files are byte for byte the ones it ran with
        else:
            try:
                old = [subprocess.run(["git", "show", f"{record['commit']}:{f}"], capture_output=True,
                                      check=True).stdout for f in files]
            except (OSError, subprocess.CalledProcessError):
                continue
        same = all(_content(o, f) == _content(t, f) for o, t, f in zip(old, today, files, strict=True))
        if bytes_hash(old) == record.get("config_hash") and same:
            record["config_hash_bytes"], record["config_hash"] = record["config_hash"], files_hash(files)
            _write_json(path, record)
            changed.append(str(path))
    return changed


def _write_json(path: Path, value) -> None:
    write_json(path, value, indent=1, sort_keys=True)


def _commit() -> str:
    from .hub.release import source_commit

    return source_commit()


def write_generated_layers(plan: Plan) -> None:
    """Write the layer :meth:`Plan.generated_layer` names for every entry that has one (rewritten only
    where it changed): the protocol's :func:`~mapworld.protocol.overlay` for the entry, with the feature
    caches of a learned entry's data configuration (:func:`~mapworld.protocol.cache_folder`), and the
    entry's ``set`` keys on top."""
    from .lightning_cli import data_from_configs

    for entry in plan.entries:
        path = plan.generated_layer(entry)
        if path is None:
            continue
        own, settings = plan.own_layers(entry), dict(entry.settings)
        if plan.protocol is None:
            layer = nest_dotted(settings)
        else:
            learned = trains(own) and not entry.ckpt
            model_class = model_section(own)[0]
            layer = protocol_overlay(plan.protocol, learned, settings, model_class=model_class)
            _write_layer(path, layer, plan)
            data = data_from_configs([*own, str(path)])
            caches = dict(data.source.cache)  # the entry's own (checked against the protocol), then the protocol's
            if learned:
                caches.update({data.splits[stage]: cache_folder(plan.protocol, data.source.cache_spec(data.splits[stage]))
                               for stage in plan.protocol.cache})
            if caches:
                layer = protocol_overlay(plan.protocol, learned, settings, caches, model_class)
        _write_layer(path, layer, plan)


def write_evaluation_caches_layer(plan: Plan, entry: Entry, directory: Path) -> Path | None:
    """Under a protocol, the run's execution layer ``<run>/execution.yaml``: the caches of the splits it is
    scored on (validation, test, ``also_test``; :data:`~mapworld.data.datamodule.EVALUATION_GROUPS`), built
    once per data configuration and shared by every entry and seed that has it, like the training cache.

    A cached sample is the generated one bit for bit (``mapworld.data.cache``), so the layer changes how
    fast a run is scored, never what it scores: it goes last on the run's commands but is not one of the
    record's ``configs`` and not in its ``config_hash``. Its folders go in the record
    (``evaluation_caches``)."""
    if plan.protocol is None:
        return None
    from .lightning_cli import data_from_configs

    data = data_from_configs(plan.layers(entry))
    splits = dict.fromkeys([data.splits["val"], data.splits["test"], *plan.also_test])
    caches = {split: str(cache_folder(plan.protocol, data.source.cache_spec(split))) for split in splits}
    path = directory / "execution.yaml"
    layer = {"data": {"init_args": {"source": {"init_args": {"cache": {**data.source.cache, **caches}}}}}}
    _write_layer(path, layer, plan, "the evaluation caches of this run; not part of its config hash")
    return path


def _write_layer(path: Path, layer: dict, plan: Plan, what: str = "do not edit") -> None:
    import yaml

    text = (f"# written by mapworld leaderboard ({plan.source}"
            + (f", protocol {plan.protocol_file}" if plan.protocol_file else "") + f"): {what}\n"
            + yaml.safe_dump(layer, sort_keys=True))
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "w") as f:
            f.write(text)


def check_protocol_lr(plan: Plan, entry: Entry) -> None:
    """A protocol that chooses learning rates (its ``lr``) must have one for every learned entry it runs
    (or the entry sets its own: a sweep point); otherwise the run is refused, naming the sweep to run."""
    protocol = plan.protocol
    if protocol is None or not protocol.lr or entry.ckpt or not trains(plan.own_layers(entry)):
        return
    model_class = model_section(plan.own_layers(entry))[0]
    if protocol.lr_of(model_class) is None and "model.init_args.lr" not in dict(entry.settings):
        raise LeaderboardError(f"entry {entry.name}: protocol {protocol.name} has no lr for "
                               f"{(model_class or '').rsplit('.', 1)[-1]}; run its points of configs/sweeps/lr.yaml "
                               f"and add the pick to {plan.protocol_file} (lr)")


def check_protocol(plan: Plan) -> None:
    """Before anything trains: every entry's data follows the plan's protocol (its splits, profile,
    sizes and caches; :func:`~mapworld.protocol.check_data`), or the leaderboard stops naming the entry
    and the mismatch."""
    from .lightning_cli import data_from_configs

    if plan.protocol is None:
        return
    for entry in plan.entries:
        try:
            check_data(plan.protocol, data_from_configs(plan.layers(entry)), f"entry {entry.name}")
        except ProtocolError as err:
            raise LeaderboardError(str(err)) from None


def identity_of_tested_split(plan: Plan, entry: Entry) -> str:
    """The identity of the split this entry is tested on (``DataSource.identity``)."""
    from .lightning_cli import data_from_configs

    data = data_from_configs(plan.layers(entry))
    return data.source.identity(plan.split)


_IDENTITIES: dict[str, str] = {}  # (the layers' data sections, split) -> identity, for this process


def identities_of_tested_split(plan: Plan) -> dict[str, str]:
    """:func:`identity_of_tested_split` of every entry, built once per process for each distinct sequence
    of ``data`` sections and split (a data module costs about a second to build; resuming or running a
    piece of the plan asks again)."""
    identities = {}
    for entry in plan.entries:
        key = json.dumps([config_sections(plan.layers(entry), "data"), plan.split], sort_keys=True, default=str)
        if key not in _IDENTITIES:
            _IDENTITIES[key] = identity_of_tested_split(plan, entry)
        identities[entry.name] = _IDENTITIES[key]
    return identities


class RunFailed(RuntimeError):
    def __init__(self, step: str, log: Path):
        super().__init__(f"{step} failed; see {log}")
        self.step, self.log = step, log


def _mapworld(main, args: list[str], log: Path, step: str, append: bool = False) -> str:
    """``mapworld ARGS`` (``main``: :func:`mapworld.cli.main`) in this process, the run's own, its stdout
    and stderr (and those of any process it starts, a DDP rank) written to ``log`` as from a shell
    (``append``: after what an earlier attempt wrote); the text of the log."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    code: int | str | None = 0
    with open(log, "a" if append else "w") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            main(args)
        except SystemExit as done:
            code = done.code
        except Exception:  # a bug of the command: its traceback goes to the log, the run is failed
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
    if code not in (0, None):
        raise RunFailed(step, log)
    return log.read_text()


def config_sections(configs, key: str) -> list:
    """The ``key`` section (``model``, ``data``) of each YAML config, None where one has none."""
    import yaml

    return [(yaml.safe_load(Path(config).read_text()) or {}).get(key) for config in configs]


def model_section(configs) -> tuple[str | None, dict]:
    """The ``model.class_path`` and the merged ``model.init_args`` the layered configs resolve to (later layers win)."""
    path, arguments = None, {}
    for model in config_sections(configs, "model"):
        model = model or {}
        path = model.get("class_path", path)
        arguments.update(model.get("init_args") or {})
    return path, arguments


def trains(configs) -> bool:
    """Whether the entry's model learns anything (a reference planner does not: its fit would only say so)."""
    from .models.registry import class_at

    path = model_section(configs)[0]
    return path is None or bool(getattr(class_at(path), "trainable", True))


def check_checkpoint(entry: Entry) -> None:
    """A given checkpoint must be of the entry's model with the entry's model arguments."""
    import torch

    hparams = torch.load(entry.ckpt, map_location="cpu", weights_only=False).get("hyper_parameters", {})
    want, arguments = model_section(entry.configs)
    got = hparams.get("_class_path")
    if want and got and want != got:
        raise LeaderboardError(f"entry {entry.name}: checkpoint {entry.ckpt} is a {got}, the entry is a {want}")
    for key, value in arguments.items():
        if value is not None and key in hparams and hparams[key] != value:
            raise LeaderboardError(f"entry {entry.name}: checkpoint {entry.ckpt} has {key}={hparams[key]!r}, the "
                                   f"entry's configs {list(entry.configs)} have {key}={value!r}")


def run_entry(plan: Plan, entry: Entry, seed: int) -> dict:
    """Prepare, fit and test one entry x seed unless a finished record with the same configs exists: in a
    process of its own (one interpreter for the run's commands; a run that crashes it is recorded as
    failed and the leaderboard goes on)."""
    directory = plan.results / "runs" / entry.name / f"seed_{seed}"
    layers = plan.layers(entry)
    digest = files_hash(layers + ([entry.ckpt] if entry.ckpt else []))
    record_file = directory / RECORD
    if record_file.is_file():
        record = json.loads(record_file.read_text())
        if record.get("status") == "done" and record.get("config_hash") == digest:
            return {**record, "skipped": True}
    attempt = {"commit": _commit(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": machine_name(),
               "started_epoch": time.time()}
    earlier = interrupted_run(directory, digest)
    if earlier is None:
        if directory.exists():
            shutil.rmtree(directory)  # a failed or stale run is redone from the start
        directory.mkdir(parents=True)
        record = {"entry": entry.name, "seed": seed, "configs": layers, "given_ckpt": entry.ckpt, "config_hash": digest,
                  "split": plan.split, "machine": machine_name(), "protocol": protocol_of(plan),
                  "commit": attempt["commit"], "started": attempt["started"], "attempts": []}
    else:  # an interrupted run goes on from its last step checkpoint (fit_and_test)
        record = earlier
        if not record.get("attempts"):  # begun by a version that kept no attempts: its start is the record's
            started = datetime.datetime.strptime(record["started"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
            record["attempts"] = [{"commit": record.get("commit"), "started": record["started"],
                                   "machine": record.get("machine"), "started_epoch": started}]
        for previous in record["attempts"]:
            previous.setdefault("wall_s", round(last_activity(directory) - previous["started_epoch"], 1))
        for key in ("status", "reason", "log", "interrupted", "wall_s"):
            record.pop(key, None)
    record["attempts"].append(attempt)
    t0 = time.perf_counter()
    try:
        if entry.ckpt:
            check_checkpoint(entry)
        check_protocol_lr(plan, entry)
    except LeaderboardError as err:
        record.update(status="failed", reason=str(err), log=None, wall_s=round(time.perf_counter() - t0, 1))
        _write_json(record_file, record)
        return record
    spec = directory / "run_spec.json"
    execution = write_evaluation_caches_layer(plan, entry, directory)
    _write_json(spec, {"record": record, "prepare": [list(c) for c in entry.prepare], "also_test": list(plan.also_test),
                       "build_caches": plan.protocol is not None, "resume": earlier is not None,
                       "execution": None if execution is None else str(execution)})
    log = directory / "run.log"
    with open(log, "a" if earlier is not None else "w") as f:
        # the commands are the top layer: the run's process hands them to fit_and_test
        done = subprocess.run([sys.executable, "-c", "import sys; from mapworld.cli import main; from mapworld."
                               "leaderboard import fit_and_test; fit_and_test(sys.argv[1], main)", str(spec)],
                              stdout=f, stderr=subprocess.STDOUT)
    if not record_file.is_file():  # the process died before it could say how the run ended
        record.update(status="failed", reason=f"the run's process exited with code {done.returncode}; see {log}",
                      log=str(log), interrupted=done.returncode < 0 or done.returncode in INTERRUPTED_CODES)
    else:
        record = json.loads(record_file.read_text())
    record["attempts"][-1]["wall_s"] = round(time.perf_counter() - t0, 1)
    record["wall_s"] = round(sum(a["wall_s"] for a in record["attempts"]), 1)  # every attempt's, interrupted ones too
    _write_json(record_file, record)
    return record


INTERRUPTED_CODES = (130, 137, 143)  # SIGINT, SIGKILL, SIGTERM through a shell


def last_activity(directory: Path) -> float:
    """When anything in a run's folder was last written (an interrupted attempt ended then)."""
    return max((p.stat().st_mtime for p in directory.rglob("*") if p.is_file()), default=time.time())


def interrupted_run(directory: Path, digest: str) -> dict | None:
    """The record of a run of these configs that was interrupted, not failed: its process was killed (a
    signal, the machine going away) before it wrote a record, or its record says so. A run that failed on
    its own (a command's error) is redone from the start, not resumed from state its bug may have made."""
    spec_file = directory / "run_spec.json"
    if not spec_file.is_file():
        return None
    record = json.loads(spec_file.read_text())["record"]
    if record.get("config_hash") != digest:
        return None
    if (directory / RECORD).is_file():
        written = json.loads((directory / RECORD).read_text())
        if not (written.get("status") == "failed" and written.get("interrupted")):
            return None
        record = {**written, "attempts": written.get("attempts", record.get("attempts", []))}
    return record


def keep_attempt_metrics(version: Path) -> Path | None:
    """Move an interrupted attempt's ``metrics.csv`` to ``metrics_attempt_<n>.csv`` before the fit resumes in
    the same folder (Lightning's CSVLogger deletes the file it finds there); the path it went to."""
    metrics = version / "metrics.csv"
    if not metrics.is_file():
        return None
    kept = version / f"metrics_attempt_{len(list(version.glob('metrics_attempt_*.csv'))) + 1}.csv"
    metrics.rename(kept)
    return kept


def fit_and_test(spec_file: str, main) -> None:
    """The body of :func:`run_entry`, in the run's process: the prepare commands, ``fit`` (unless the entry
    gives a checkpoint or trains nothing), ``test`` of the best checkpoint, each a ``mapworld`` command
    (``main``) logged to a file; then the record."""
    directory = Path(spec_file).parent
    spec = json.loads(Path(spec_file).read_text())
    record, layers = spec["record"], spec["record"]["configs"]
    seed, ckpt = record["seed"], record["given_ckpt"]
    run_layers = layers + ([spec["execution"]] if spec.get("execution") else [])
    config_args = [a for c in run_layers for a in ("--config", c)]
    common = [f"--seed_everything={seed}", f"--trainer.logger.init_args.save_dir={directory}",
              "--trainer.logger.init_args.version=0", "--trainer.enable_progress_bar=false"]
    try:
        # the protocol's caches of this data configuration (training, evaluation), once, first: the prepare
        # commands read them
        if spec.get("build_caches"):
            from .lightning_cli import data_from_configs

            t_cache = time.perf_counter()
            data = data_from_configs(run_layers)
            record["caches_built"] = build_caches(data)
            record["cache_s"] = round(time.perf_counter() - t_cache, 1)
            if spec.get("execution"):
                record["evaluation_caches"] = {s: f for s, f in data.source.cache.items() if s != data.splits["train"]}
        for i, command in enumerate(spec["prepare"]):
            _mapworld(main, [*command, *(a for c in layers for a in ("--data", c)), "--if-missing"],
                      directory / f"prepare_{i}.log", f"prepare {' '.join(command)}")
        from .runs import find_resumable

        last, resume = None, bool(spec.get("resume"))
        fitted_file = directory / FITTED
        if resume and fitted_file.is_file():  # an earlier attempt finished the fit: only tests are left
            fitted = json.loads(fitted_file.read_text())
            record.update(fitted["record"])
            ckpt, last = fitted["ckpt"], fitted["last"]
        elif not ckpt and trains(layers):  # a reference planner is tested directly: no fit that only says so
            saved = directory / "fit" / "version_0" / "checkpoints"
            go_on = resume and find_resumable(directory, "fit") is not None  # from the last step checkpoint
            if go_on:
                keep_attempt_metrics(saved.parent)
            t_fit = time.perf_counter()
            out = _mapworld(main, ["fit", *config_args, *common, "--trainer.logger.init_args.name=fit"]
                            + (["--ckpt_path=last"] if go_on else []), directory / "fit.log", "fit", append=go_on)
            fit = {"fit_s": round(time.perf_counter() - t_fit, 1), "resumed": go_on}
            if "nothing to train" not in out:
                found = checkpoints_to_test(saved, directory / "fit.log")
                ckpt, last = str(found["best"]), None if found.get("last") is None else str(found["last"])
                val = directory / "fit" / "version_0" / "val_scores"
                fit.update(val_curve=validation_curve(val), convergence=last_two_evaluations(val))
                record.update(fit)
                _write_json(fitted_file, {"record": fit, "ckpt": ckpt, "last": last})
        record["trained"] = "fit_s" in record
        args = ["test", *config_args, *common, "--trainer.limit_test_batches=null"]

        def test(name: str, extra: list[str], path: str | None) -> None:
            if resume and (directory / name / "version_0" / "test_scores" / "summary.json").is_file():
                return  # an earlier attempt finished this test
            _mapworld(main, [*args, *extra, f"--trainer.logger.init_args.name={name}"]
                      + ([f"--ckpt_path={path}"] if path else []), directory / f"{name}.log", name.replace("_", " "))

        test("test", [], ckpt)
        if last is not None:
            test("test_last", [], last)
        for split in spec.get("also_test", ()):  # the same checkpoint on another split
            name = f"test_on_{split}"
            test(name, [f"--data.init_args.test_split={split}"], ckpt)
            other = directory / name / "version_0" / "test_scores"
            record.setdefault("also_test", {})[split] = {"per_scene": str(other / "per_scene.csv"),
                                                         "summary": str(other / "summary.json")}
        scores = directory / "test" / "version_0" / "test_scores"
        record.update(status="done", ckpt=ckpt, per_scene=str(scores / "per_scene.csv"),
                      summary=str(scores / "summary.json"))
        if record["trained"]:  # the last checkpoint too: the best one's scores where it is the same step
            last_scores = directory / "test_last" / "version_0" / "test_scores" if last else scores
            record["last"] = {"ckpt": str(last or ckpt), "same_as_best": last is None,
                              "per_scene": str(last_scores / "per_scene.csv"),
                              "summary": str(last_scores / "summary.json")}
    except RunFailed as err:
        record.update(status="failed", reason=str(err), log=str(err.log))
    _write_json(directory / RECORD, record)  # run_entry adds wall_s, the process's start included


def checkpoint_step(path: Path) -> int:
    """The global step a Lightning checkpoint was saved at (memory-mapped: no weights are read)."""
    import torch

    return int(torch.load(path, map_location="cpu", mmap=True, weights_only=False)["global_step"])


def checkpoints_to_test(saved: Path, log: Path) -> dict[str, Path]:
    """A fit's checkpoints to test: ``best`` (ModelCheckpoint's best on val, or the final state where the run
    never validated) and ``last``, the final state, where it is another step than the best. The final state
    is the newer of ``last.ckpt`` and ``resume.ckpt``: ModelCheckpoint's ``save_last`` copies only the
    checkpoints it saves, so where validation stopped improving its ``last.ckpt`` is the best one, and the
    fit's own ``resume.ckpt`` (written at the end) holds the model the run ended with."""
    from .runs import RESUME_NAME

    best = sorted(p for p in saved.glob("*.ckpt") if p.name not in ("last.ckpt", RESUME_NAME))
    final = [p for p in (saved / "last.ckpt", saved / RESUME_NAME) if p.is_file()]
    if not best and not final:
        raise RunFailed("fit (no checkpoint)", log)
    last = max(final, key=checkpoint_step) if final else None  # the first of equals: last.ckpt
    if not best:
        return {"best": last}
    if last is not None and checkpoint_step(last) != checkpoint_step(best[-1]):
        return {"best": best[-1], "last": last}
    return {"best": best[-1]}


def validation_curve(val_scores: Path) -> list[dict]:
    """Every validation of a fit: its step, mean PDMS and scene count (``per_scene_step_*.csv``, written by
    the planner module at each evaluation)."""
    curve = []
    for path in sorted(val_scores.glob("per_scene_step_*.csv")):
        scores = [_float(r["pdms"]) for r in _read_scenes(str(path)).values()]
        curve.append({"step": int(path.stem.rsplit("_", 1)[1]), "pdms": round(float(np.mean(scores)), 6),
                      "scenes": len(scores)})
    return curve


def last_two_evaluations(val_scores: Path) -> dict | None:
    """The paired bootstrap of the last validation's per-scene PDMS against the one before (the same
    scenes); ``still_rising`` where its 95 % interval lies above 0: the run is under-trained."""
    paths = sorted(val_scores.glob("per_scene_step_*.csv"))
    if len(paths) < 2:
        return None
    before, last = _read_scenes(str(paths[-2])), _read_scenes(str(paths[-1]))
    common = sorted(set(before) & set(last))
    test = paired_bootstrap(np.array([_float(last[t]["pdms"]) for t in common]),
                            np.array([_float(before[t]["pdms"]) for t in common]), np.random.default_rng(0))
    return {**test, "still_rising": test["ci95"][0] > 0}


def machine_name() -> str:
    """The machine a run's times were measured on: its processor and core count (times from different
    machines are not comparable, and the tables say which is which)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def existing_record(plan: Plan, entry: Entry, seed: int) -> dict:
    """The recorded run of entry x seed, or a ``pending`` stand-in when there is none."""
    path = plan.results / "runs" / entry.name / f"seed_{seed}" / RECORD
    if path.is_file():
        return {**json.loads(path.read_text()), "skipped": True}
    return {"entry": entry.name, "seed": seed, "status": "pending"}


def protocol_of(plan: Plan) -> dict | None:
    """What a record and the results folder say of the plan's protocol: name, identity, file."""
    if plan.protocol is None:
        return None
    return {"name": plan.protocol.name, "identity": plan.protocol.identity(), "file": plan.protocol_file}


def run(plan: Plan, echo=print, only: list[str] | None = None, only_seeds: list[int] | None = None) -> list[dict]:
    """Every entry x seed (resuming), then :func:`collect`; ``only`` / ``only_seeds``: run just these
    entries / seeds now (a piece of a long leaderboard) and tabulate the others from their records.
    Refuses a results folder of another split or protocol."""
    unknown = sorted(set(only or ()) - {e.name for e in plan.entries})
    if unknown:
        raise LeaderboardError(f"--only: {unknown[0]!r} is not an entry of {plan.source}")
    write_generated_layers(plan)
    check_protocol(plan)
    identities = identities_of_tested_split(plan)
    if len(set(identities.values())) != 1:
        raise LeaderboardError(f"entries are tested on different scenes (split identities {identities}); "
                               "give them the same data for the test split")
    identity = next(iter(identities.values()))
    plan.results.mkdir(parents=True, exist_ok=True)
    marker = plan.results / "split.json"
    protocol = protocol_of(plan)
    if marker.is_file():
        previous = json.loads(marker.read_text())
        if previous.get("identity") != identity:
            raise LeaderboardError(f"{plan.results} holds a leaderboard of split {previous.get('split')!r} with identity "
                                   f"{previous.get('identity')}; this config tests on {plan.split!r} with identity "
                                   f"{identity}: use another results folder")
        if previous.get("protocol") != protocol:
            raise LeaderboardError(f"{plan.results} holds a leaderboard of protocol {previous.get('protocol')}; this config "
                                   f"runs protocol {protocol}: use another results folder")
    _write_json(marker, {"split": plan.split, "identity": identity, "protocol": protocol})
    records = []
    t0 = time.perf_counter()
    def now(entry: Entry, seed: int) -> bool:
        return (only is None or entry.name in only) and (only_seeds is None or seed in only_seeds)

    total, started = sum(now(e, s) for e in plan.entries for s in plan.seeds_of(e)), 0
    for entry in plan.entries:
        for i, seed in enumerate(plan.seeds_of(entry)):
            if not now(entry, seed):
                record = existing_record(plan, entry, seed)
                if i == 0 or record["status"] != "pending":
                    records.append(record)
                continue
            if i > 0 and records[-1].get("trained") is False:
                break  # nothing was trained (a reference planner, a given checkpoint): another seed is the same run
            started += 1
            echo(f"leaderboard: [{started}/{total}] {entry.name} seed {seed}: running "
                 f"({duration(time.perf_counter() - t0)} so far)")
            record = run_entry(plan, entry, seed)
            state = "kept" if record.get("skipped") else record["status"]
            echo(f"leaderboard: {entry.name} seed {seed}: {state} ({record.get('wall_s', 0):.0f} s)"
                 + (f" - {record['reason']}" if record["status"] == "failed" else ""))
            records.append(record)
    collect(plan, records, identity, time.perf_counter() - t0)
    return records


# -- tables ---------------------------------------------------------------------------------------

def _read_scenes(path: str) -> dict[str, dict]:
    with open(path) as f:
        return {r["token"]: r for r in csv.DictReader(f)}


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _nanmean(values: list[float]) -> float | None:
    present = [v for v in values if v == v]
    return float(np.mean(present)) if present else None


DESCRIPTION = "description.json"


def described(plan: Plan, entry: Entry, record: dict) -> dict:
    """:func:`_describe` of a run, measured once per run and machine and kept beside its record (a run
    that is redone loses it with its folder): tabulating again, or resuming, re-measures nothing."""
    path = plan.results / "runs" / entry.name / f"seed_{record['seed']}" / DESCRIPTION
    key = {"config_hash": record.get("config_hash"), "ckpt": record.get("ckpt"), "machine": machine_name()}
    if path.is_file():
        kept = json.loads(path.read_text())
        if kept.get("key") == key:
            return kept["description"]
    description = _describe(plan, entry, record.get("ckpt"))
    _write_json(path, {"key": key, "description": description})
    return description


def _describe(plan: Plan, entry: Entry, ckpt: str | None, runs: int = 10) -> dict:
    """What a method uses (``tab:sota_qualitative``), its output size, parameters and latency: eval-mode
    ``plan`` on one sample of the split, batch 1, 2 threads, median of ``runs`` calls after 3 warm-up
    calls, with the weights (and anchors) of ``ckpt``."""
    import torch

    from .bench import time_plans
    from .data.contract import collate
    from .lightning_cli import lightning_cli

    cli = lightning_cli([a for c in plan.layers(entry) for a in ("--config", c)], run=False)
    model = cli.model
    if ckpt and Path(ckpt).is_file():
        model.load_state_dict(torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"])
    elif hasattr(model, "anchor_set"):  # checkpoints are not kept in the repository
        model.anchor_set.for_timing(cli.datamodule)
    model.eval()
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        latency = time_plans({entry.name: model}, collate([cli.datamodule.source.dataset(plan.split)[0]]), runs, 3)[entry.name]
    finally:
        torch.set_num_threads(threads)
    inputs = set(getattr(model, "inputs", ()))
    targets = set(getattr(model, "targets", ()))
    k = getattr(getattr(model, "anchor_set", None), "k", None)
    modes = k or getattr(model.hparams, "num_modes", None) or 1
    return {"camera": "features.camera" in inputs, "lidar": "features.lidar" in inputs,
            "ego_status": "features.ego_status" in inputs, "history": "features.history" in inputs,
            "privileged": not inputs & {"features.camera", "features.lidar"} and not model.trainable,
            "perception_labels": bool(targets & {"targets.agent_states", "targets.bev_semantic"})
            or float(getattr(model.hparams, "bev_semantic_weight", 0) or 0) > 0,
            "world_model": hasattr(model, "world_model") and model.world_model is not None,
            "anchors": k or 0, "trajectories": int(modes), "latency_ms": latency,
            "params_m": round(sum(p.numel() for p in model.parameters()) / 1e6, 2)}


def outdated_scorer(entry: str, summaries: list[dict]) -> str | None:
    """Why an entry's runs cannot be compared with runs of the current metric suite (their summaries'
    ``scorer_version``; none written: 1), or None. Runs of one entry scored by different versions
    are refused: their mean would mix rules."""
    from .metrics.scorer import SCORER_VERSION

    scored_by = sorted({s.get("scorer_version", 1) for s in summaries})
    if len(scored_by) > 1:
        raise LeaderboardError(f"entry {entry}: its runs were scored by scorer versions {scored_by}; rerun the "
                               f"older ones (the suite is at {SCORER_VERSION})")
    if scored_by != [SCORER_VERSION]:
        return (f"scored by scorer version {scored_by[0]}; the metric suite is at {SCORER_VERSION} "
                "(rerun to compare with current runs)")
    return None


def collect(plan: Plan, records: list[dict], identity: str, wall_s: float) -> dict:
    """Aggregate the runs' per-scene scores into the results folder (module docstring)."""
    rng = np.random.default_rng(0)
    by_entry: dict[str, list[dict]] = {}
    for r in records:
        by_entry.setdefault(r["entry"], []).append(r)
    rows, scene_means, failed, outdated = [], {}, [], {}
    for entry in plan.entries:
        done = [r for r in by_entry.get(entry.name, []) if r["status"] == "done"]
        failed += [r for r in by_entry.get(entry.name, []) if r["status"] == "failed"]
        if not done:
            state = "failed" if any(r["status"] == "failed" for r in by_entry.get(entry.name, [])) else "pending"
            rows.append({"entry": entry.name, "tables": list(entry.tables), "seeds": 0, "status": state})
            continue
        per_seed = [_read_scenes(r["per_scene"]) for r in done]
        summaries = [json.loads(Path(r["summary"]).read_text()) for r in done]
        note = outdated_scorer(entry.name, summaries)
        if note:
            outdated[entry.name] = note
        tokens = sorted(set.intersection(*(set(s) for s in per_seed)))
        row = {"entry": entry.name, "tables": list(entry.tables), "seeds": len(done), "status": "done", "scenes": len(tokens),
               "fit_s": round(float(np.mean([r["fit_s"] for r in done if "fit_s" in r])), 1)
               if any("fit_s" in r for r in done) else None,
               "trained": any(r.get("trained", "fit_s" in r) for r in done),
               "fit_machine": "; ".join(sorted({r.get("machine", "not recorded") for r in done if "fit_s" in r})) or None}
        for key in V1 + V2 + MODE_SELECTION:
            seed_means = [_nanmean([_float(s[t].get(key)) for t in tokens]) for s in per_seed]
            if any(m is None for m in seed_means):  # not defined for this planner (e.g. no modes, no earlier frame)
                row[key] = None
                continue
            row[key] = float(np.mean(seed_means))
            row[key + "_std"] = float(np.std(seed_means, ddof=1)) if len(seed_means) > 1 else 0.0
        for key in OPEN_LOOP + MULTIMODAL:
            row[key] = _nanmean([_float(s.get(key)) for s in summaries])
        lasts = [_read_scenes(r["last"]["per_scene"]) for r in done if r.get("last")]
        if lasts:  # the last checkpoints' PDMS beside the best-on-val ones'
            row["pdms_last"] = float(np.mean([_nanmean([_float(s[t]["pdms"]) for t in s]) for s in lasts]))
        row["still_rising"] = [r["seed"] for r in done if (r.get("convergence") or {}).get("still_rising")]
        pdms = np.array([[_float(s[t]["pdms"]) for t in tokens] for s in per_seed]).mean(0)
        row["pdms_ci95"] = list(bootstrap_mean(pdms, rng))
        scene_means[entry.name] = (dict(zip(tokens, pdms, strict=True)),
                                   {t: per_seed[0][t]["scenario_type"] for t in tokens})
        rows.append(row)
    for entry, row in zip(plan.entries, rows, strict=True):
        if row["status"] == "done":
            first = min((r for r in by_entry[entry.name] if r["status"] == "done"), key=lambda r: r["seed"])
            row.update(described(plan, entry, first))
    comparisons = {}
    ref = plan.reference
    if ref in scene_means:
        for name, (scores, _) in scene_means.items():
            if name == ref:
                continue
            common = sorted(set(scores) & set(scene_means[ref][0]))
            a = np.array([scene_means[ref][0][t] for t in common])
            b = np.array([scores[t] for t in common])
            comparisons[name] = paired_bootstrap(a, b, rng)
    scenario = {}
    for name, (scores, types) in scene_means.items():
        groups: dict[str, list[float]] = {}
        for t, v in scores.items():
            groups.setdefault(types[t], []).append(v)
        scenario[name] = {g: float(np.mean(v)) for g, v in sorted(groups.items())}
    splits = {plan.split: {}}
    for split in plan.also_test:
        splits[split] = {"pdms": {name: _split_pdms(by_entry, name, split) for name in by_entry}}
        splits[split]["pdms"] = {k: v for k, v in splits[split]["pdms"].items() if v is not None}
    for split, table in splits.items():
        table["compare"] = {f"{a} - {b}": _compare(by_entry, a, b, split if split != plan.split else None)
                            for a, b in plan.compare}
    result = {"command": " ".join(["mapworld", "leaderboard", "--config", plan.source] + (["--quick"] if plan.quick else [])),
              "commit": _commit(), "split": plan.split, "split_identity": identity, "seeds": list(plan.seeds),
              "overlays": list(plan.overlays), "quick": plan.quick,
              "config_hashes": {e.name: files_hash(plan.layers(e)) for e in plan.entries},
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
              "wall_s": round(wall_s, 1), "runs_wall_s": round(sum(r.get("wall_s", 0) for r in records), 1),
              "reference": ref, "rows": rows, "paired_vs_reference": comparisons, "per_scenario_pdms": scenario,
              "protocol": protocol_of(plan), "splits": splits,
              "superseded": {**outdated, **superseded_entries(plan.results)},
              "failed": [{"entry": r["entry"], "seed": r["seed"], "reason": r.get("reason"), "log": r.get("log")}
                         for r in failed]}
    _write_json(plan.results / "leaderboard.json", result)
    _write_csv(plan.results / "leaderboard.csv", rows)
    (plan.results / "leaderboard.md").write_text(markdown(result))
    _plots(plan.results, result)
    return result


def _per_seed_scores(runs: list[dict], split: str | None) -> dict[str, dict[str, float]]:
    """seed -> token -> PDMS of the finished runs, on the tested split (None) or an ``also_test`` one."""
    out = {}
    for r in runs:
        if r["status"] != "done" or (split is not None and split not in r.get("also_test", {})):
            continue
        path = r["per_scene"] if split is None else r["also_test"][split]["per_scene"]
        out[r["seed"]] = {t: _float(row["pdms"]) for t, row in _read_scenes(path).items()}
    return out


def _split_pdms(by_entry: dict, name: str, split: str) -> dict | None:
    scores = _per_seed_scores(by_entry.get(name, []), split)
    if not scores:
        return None
    means = [_nanmean(list(s.values())) for s in scores.values()]
    return {"pdms": float(np.mean(means)), "pdms_std": float(np.std(means, ddof=1)) if len(means) > 1 else 0.0,
            "seeds": len(means), "scenes": len(next(iter(scores.values())))}


def _compare(by_entry: dict, a: str, b: str, split: str | None) -> dict | None:
    """Entry ``a`` - entry ``b`` on the scenes both scored: the paired bootstrap of the seed means over
    scenes, and over seeds and scenes (:func:`~mapworld.metrics.intervals.paired_bootstrap_over_seeds`)."""
    sa, sb = _per_seed_scores(by_entry.get(a, []), split), _per_seed_scores(by_entry.get(b, []), split)
    if not sa or not sb:
        return None
    tokens = sorted(set.intersection(*(set(s) for s in [*sa.values(), *sb.values()])))
    ma = np.array([[s[t] for t in tokens] for s in sa.values()])
    mb = np.array([[s[t] for t in tokens] for s in sb.values()])
    return {"scenes_only": paired_bootstrap(ma.mean(0), mb.mean(0), np.random.default_rng(0)),
            "seeds_and_scenes": paired_bootstrap_over_seeds(ma, mb, np.random.default_rng(0)),
            "seeds": [sorted(sa), sorted(sb)]}


SUPERSEDED = "superseded.json"


def superseded_entries(results: Path) -> dict[str, str]:
    """``results/superseded.json``: entry -> why its runs were made by code that has since changed (a
    record hashes its configs, not the code, so it cannot say so itself); the tables mark those rows."""
    path = Path(results) / SUPERSEDED
    if not path.exists():
        return {}
    entries = json.loads(path.read_text())
    if not isinstance(entries, dict) or not all(isinstance(v, str) for v in entries.values()):
        raise LeaderboardError(f"{path}: expected an object of entry name -> reason")
    return entries


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows([{k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()} for r in rows])


NOT_RANKED = {"trajectories", "anchors", "params_m", "seeds", "scenes", "fit_s",  # counts, sizes, wall times
              "mm_diversity"}  # the spread of the modes: neither more nor less is better by itself
MULTI_MODE_ONLY = {"mm_coverage", "mm_min_ade_true", "mm_collapse", "mm_nll", "mm_selected_pdms", "mm_oracle_pdms",
                   "mm_weighted_pdms", "mm_argmax_accuracy", "mm_p_ce_spearman"}  # a single mode has them trivially


def best_values(rows: list[dict], keys) -> dict:
    """The best value of each rankable column among the learned entries (the reference planners, the
    human log among them, are bounds to read against, not contenders), in the column's direction
    (``LOWER_IS_BETTER``); the multi-modal columns among planners with more than one mode only."""
    best = {}
    for key in keys:
        if key in NOT_RANKED:
            continue
        contenders = [r for r in rows if r["status"] == "done" and r.get("trained", True)
                      and (key not in MULTI_MODE_ONLY or (r.get("trajectories") or 1) > 1)]
        values = [r[key] for r in contenders if isinstance(r.get(key), int | float) and not isinstance(r.get(key), bool)
                  and r.get(key) == r.get(key)]
        if values:
            best[key] = min(values) if key in LOWER_IS_BETTER else max(values)
    return best


def _table(rows: list[dict], columns: list[tuple[str, str]], std: bool = False) -> str:
    best = best_values(rows, [key for key, _ in columns])
    lines = ["| method | " + " | ".join(h for _, h in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for r in rows:
        if r["status"] != "done":
            state = "failed (see leaderboard.json)" if r["status"] == "failed" else "not run yet"
            lines.append(f"| {r['entry']} | {state} |" + " |" * (len(columns) - 1))
            continue
        cells = []
        for key, _ in columns:
            v = r.get(key)
            if isinstance(v, bool):
                cell = "x" if v else ""
            elif isinstance(v, float):
                cell = f"{v:.3f}" + (f" +- {r[key + '_std']:.3f}" if std and key + "_std" in r and r["seeds"] > 1 else "")
                cell = f"**{cell}**" if best.get(key) == v else cell
            else:
                cell = "-" if v is None else str(v)
            cells.append(cell)
        lines.append(f"| {r['entry']}{' †' if r.get('superseded') else ''} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    everything = result["rows"]
    rows = [r for r in everything if not r.get("tables")]
    superseded = result.get("superseded", {})
    for r in everything:
        r["superseded"] = superseded.get(r["entry"])
        if r["status"] == "done":
            lo, hi = r["pdms_ci95"]
            r["pdms_interval"] = f"[{lo:.3f}, {hi:.3f}]"
    parts = [f"# Leaderboard ({'quick' if result['quick'] else 'full'})", "",
             f"Command: `{result['command']}`; commit `{result['commit'][:12]}`; split `{result['split']}` "
             f"(identity {result['split_identity']}); seeds {result['seeds']}; overlays {result['overlays'] or 'none'}; "
             f"machine {result['machine']['platform']}, {result['machine']['cpus']} CPUs; wall time "
             f"{result['wall_s']:.0f} s (runs done now; {result['runs_wall_s']:.0f} s over all runs recorded). "
             "Means over seeds +- their standard deviation; the PDMS interval is a 95 % bootstrap over scenes "
             "of the seed-averaged per-scene PDMS. Bold: the best learned entry of a column where a direction is "
             "better (reference planners are bounds, not contenders; multi-modal columns among multi-mode "
             "planners; diversity, sizes and times unranked).", "",
             *[line for name, why in superseded.items() for line in (f"† `{name}`: {why}", "")],
             *[line for r in everything if r.get("still_rising") for line in (
                 f"Under-trained: `{r['entry']}` (seeds {r['still_rising']}): its last two validations differ beyond "
                 "their paired 95 % interval (still rising); not compared as converged.", "")],
             "## PDMS (NAVSIM v1, `tab:sota_navsim`)", "",
             _table(rows, [("trajectories", "#traj"), ("anchors", "anchors"), ("v1_nc", "NC"), ("v1_dac", "DAC"),
                           ("v1_ep", "EP"), ("v1_ttc", "TTC"), ("v1_c", "Comf."), ("pdms", "PDMS"),
                           ("pdms_interval", "PDMS 95 %"), ("pdms_last", "PDMS (last ckpt)"), ("seeds", "seeds")],
                    std=True), "",
             "## EPDMS (NAVSIM v2, `tab:navsimv2`)", "",
             _table(rows, [("v2_nc", "NC"), ("v2_dac", "DAC"), ("v2_ddc", "DDC"), ("v2_tlc", "TLC"), ("v2_ep", "EP"),
                           ("v2_ttc", "TTC"), ("v2_lk", "LK"), ("v2_hc", "HC"), ("v2_ec", "EC"), ("epdms", "EPDMS")],
                    std=True), "",
             "## Open loop (`tab:nuscenes` shape): L2 (m) and collision rate at 1 / 2 / 3 s, values at the horizon "
             "(not averaged up to it), ego box against the logged boxes", "",
             _table(rows, [(k, k[3:].replace("_at_", " @ ")) for k in OPEN_LOOP]), "",
             "## Multi-modal (against the world's true futures)", "",
             _table(rows, [(k, k.replace("mm_", "")) for k in MULTIMODAL]), "",
             "## Mode selection: PDMS of the most probable mode, of the best scored mode (oracle) and the "
             "probability-weighted PDMS; argmax accuracy (the most probable mode is the one nearest the logged "
             "expert); Spearman's rho of p_k and -CE_k (MAP-World's world model). '-': n/a (a single-mode "
             "planner, no world model, or a run recorded before the column existed)", "",
             _table(rows, [("mm_selected_pdms", "selected"), ("mm_oracle_pdms", "oracle"),
                           ("mm_weighted_pdms", "weighted"), ("mm_argmax_accuracy", "argmax acc."),
                           ("mm_p_ce_spearman", "rho(p, -CE)")], std=True), "",
             "## Inputs (`tab:sota_qualitative`) and size", "",
             _table(rows, [("camera", "camera"), ("lidar", "LiDAR"), ("ego_status", "ego status"),
                           ("history", "history"), ("perception_labels", "perception labels"),
                           ("world_model", "world model"), ("params_m", "params (M)"),
                           ("latency_ms", "latency (ms, batch 1)"), ("fit_s", "fit (s, mean)"),
                           ("fit_machine", "fit on")]), ""]
    for table in dict.fromkeys(t for r in everything for t in r.get("tables", ())):
        parts += [f"## Ablation `{table}`", "",
                  _table([r for r in everything if table in r.get("tables", ())],
                         [("pdms", "PDMS"), ("pdms_interval", "PDMS 95 %"), ("epdms", "EPDMS"), ("trajectories", "K"),
                          ("mm_coverage", "coverage"), ("mm_min_ade_true", "min ADE (true)"),
                          ("mm_diversity", "diversity"), ("mm_nll", "NLL"), ("seeds", "seeds")], std=True), ""]
    if result["paired_vs_reference"]:
        parts += [f"## {result['reference']} against each entry: paired bootstrap of the per-scene PDMS difference", "",
                  "| entry | mean difference | 95 % interval | p | scenes |", "|---|---|---|---|---|"]
        for name, c in result["paired_vs_reference"].items():
            lo, hi = c["ci95"]
            parts.append(f"| {name} | {c['mean_difference']:+.3f} | [{lo:+.3f}, {hi:+.3f}] | {c['p_value']:.3f} | "
                         f"{c['scenes']} |")
        parts.append("")
    scenario = result["per_scenario_pdms"]
    if scenario:
        types = sorted({t for v in scenario.values() for t in v})
        parts += ["## PDMS per scenario type", "", "| entry | " + " | ".join(types) + " |",
                  "|---" * (len(types) + 1) + "|"]
        for name, v in scenario.items():
            parts.append(f"| {name} | " + " | ".join(f"{v[t]:.3f}" if t in v else "-" for t in types) + " |")
        parts.append("")
    for split, table in (result.get("splits") or {}).items():
        if table.get("pdms"):
            parts += [f"## PDMS on `{split}` (the same checkpoints)", "", "| entry | PDMS | seeds | scenes |",
                      "|---|---|---|---|"]
            parts += [f"| {n} | {v['pdms']:.3f} +- {v['pdms_std']:.3f} | {v['seeds']} | {v['scenes']} |"
                      for n, v in table["pdms"].items()] + [""]
        pairs = {k: v for k, v in table.get("compare", {}).items() if v}
        if pairs:
            parts += [f"## Compared pairs on `{split}`: per-scene PDMS difference, 95 % paired bootstrap", "",
                      "| pair | mean difference | scenes only | seeds and scenes | seeds | scenes |",
                      "|---|---|---|---|---|---|"]
            for k, v in pairs.items():
                one, two = v["scenes_only"]["ci95"], v["seeds_and_scenes"]["ci95"]
                parts.append(f"| {k} | {v['scenes_only']['mean_difference']:+.4f} | [{one[0]:+.4f}, {one[1]:+.4f}] | "
                             f"[{two[0]:+.4f}, {two[1]:+.4f}] | {v['seeds']} | {v['scenes_only']['scenes']} |")
            parts.append("")
    if result["failed"]:
        parts += ["## Failed runs", ""] + [f"- {f['entry']} seed {f['seed']}: {f['reason']}" for f in result["failed"]]
    return "\n".join(parts) + "\n"


MARKERS = "osD^vP*Xh<>p"


def entry_styles(rows: list[dict]) -> dict[str, dict]:
    """A colour and marker per entry, unique over the table (matplotlib's 20-colour ``tab20`` crossed
    with 12 markers); reference planners (nothing trained) hollow, learned entries filled."""
    import matplotlib

    colours = matplotlib.colormaps["tab20"].colors
    styles = {}
    for i, r in enumerate(rows):
        colour = colours[(2 * i) % 20 if i < 10 else (2 * i + 1) % 20]
        styles[r["entry"]] = {"color": colour, "marker": MARKERS[i % len(MARKERS)],
                              "reference": not r.get("trained", True)}
    return styles


def caption(result: dict) -> str:
    seeds = sorted({r["seeds"] for r in result["rows"] if r["status"] == "done"})
    return (f"{result['split']} split (identity {result['split_identity']}), seeds {result['seeds']} "
            f"(per entry: {', '.join(map(str, seeds))}); error bars: standard deviation of the per-seed mean "
            "over seeds; hollow: reference planners (nothing trained)")


PLOTS = ("pdms_vs_latency.png", "per_scenario.png")


def figures(result: dict) -> dict:
    """The leaderboard's two figures (matplotlib, constrained layout): PDMS against latency and PDMS per
    scenario type; a unique colour and marker per entry (:func:`entry_styles`), legends beside the axes
    (never over points or bars), the caption (:func:`caption`) as the figure's title."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in result["rows"] if r["status"] == "done"]
    styles = entry_styles(done)
    by_latency = any(r.get("latency_ms") for r in done)
    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    for r in done:
        st = styles[r["entry"]]
        x = (r.get("latency_ms") if by_latency else r.get("params_m")) or 0
        ax.errorbar(x, r["pdms"], yerr=r.get("pdms_std", 0) if r["seeds"] > 1 else None, fmt=st["marker"],
                    color=st["color"], mfc="none" if st["reference"] else st["color"], ms=7, capsize=3,
                    label=r["entry"] + (" (reference)" if st["reference"] else ""))
    ax.set_xlabel("inference latency per sample (ms, batch 1)" if by_latency else "parameters (M)")
    ax.set_ylabel("PDMS (NAVSIM v1)")
    ax.set_title("PDMS against latency", fontsize=10)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside right upper", fontsize=7, frameon=False)
    fig.suptitle(textwrap.fill(caption(result), 120), fontsize=7)
    scenario = result["per_scenario_pdms"]
    types = sorted({t for v in scenario.values() for t in v})
    bars, bx = plt.subplots(figsize=(max(9, len(types) * 1.4), 5), layout="constrained")
    width = 0.8 / max(1, len(scenario))
    for i, (name, v) in enumerate(scenario.items()):
        st = styles.get(name, {"color": None, "reference": False})
        bx.bar(np.arange(len(types)) + i * width, [v.get(t, 0) for t in types], width, color=st["color"],
               hatch="//" if st["reference"] else None, edgecolor="white" if st["reference"] else None,
               label=name + (" (reference)" if st["reference"] else ""))
    bx.set_xticks(np.arange(len(types)) + 0.4 - width / 2,
                  [textwrap.fill(t.replace("_", " "), 12) for t in types], fontsize=7)
    bx.set_xlabel("scenario type")
    bx.set_ylabel("PDMS (mean over seeds)")
    bx.set_title("PDMS per scenario type", fontsize=10)
    bars.legend(loc="outside right upper", fontsize=7, frameon=False)
    bars.suptitle(textwrap.fill(caption(result).split("; error bars")[0] + "; hatched: reference planners", 120),
                  fontsize=7)
    return {"pdms_vs_latency.png": fig, "per_scenario.png": bars}


def _plots(folder: Path, result: dict) -> None:
    import matplotlib.pyplot as plt

    for name, fig in figures(result).items():
        fig.savefig(folder / name, dpi=120)
        plt.close(fig)
