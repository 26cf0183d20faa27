"""Writing releases: ``mapworld export`` (one checkpoint) and ``mapworld release`` (a leaderboard).

A release directory, servable by any static host or uploadable to a Hub repo as it is::

    index.json                      every release in the directory (format mapworld-releases/1)
    <entry>.<tag>/model.safetensors the LightningModule's state_dict (no pickle)
    <entry>.<tag>/config.yaml       the run's resolved LightningCLI config
    <entry>.<tag>/README.md         the model card: entry, data, training command, commit, scores
    <entry>.<tag>/release.json      the index entry: the three files' sha256 and sizes, the scores

A release folder replaces an older one of the same name whole (written beside it, then renamed);
``index.json`` is rewritten atomically under a lock.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import subprocess
from pathlib import Path

from .._version import __version__
from ..atomic import write_atomic
from .download import _locked
from .pretrained import INDEX, INDEX_FORMAT, MANIFEST, NAME, HubError, PretrainedCfg, ReleaseFile, sha256_of

WEIGHTS, CONFIG, CARD = "model.safetensors", "config.yaml", "README.md"
RUN_INFO = "run.json"  # written beside a run's config.yaml by the CLI: the command and the commit
TAGS = {"WorldSource": "embedded", "NavsimSource": "navsim"}  # release tag of a data source class
CARD_METRICS = ("pdms", "epdms", "v1_nc", "v1_dac", "v1_ttc", "v1_c", "v1_ep", "ol_l2_mean_to_3s",
                "ol_col_mean_to_3s", "min_ade", "min_fde", "miss_rate", "mm_coverage", "mm_nll")


def source_commit() -> str:
    """The git commit of the mapworld source tree in use, ``-dirty`` when tracked files differ from
    it ("unknown" outside a git checkout)."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                                cwd=here).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                 text=True, check=True, cwd=here).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{commit}-dirty" if changed else commit


def zoo_entry_of(class_path: str) -> str:
    """The registry name of a planner class (the zoo entry)."""
    from ..models.registry import class_at, registered_name

    try:
        cls = class_at(class_path)
    except ValueError as err:
        raise HubError(f"model.{err}") from None
    entry = registered_name(cls)
    if entry is None:
        raise HubError(f"model.class_path {class_path!r} is not a registered zoo model (mapworld.list_models())")
    return entry


def _checkpoint(ckpt: Path) -> dict:
    import pickle

    import torch

    try:
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, pickle.UnpicklingError) as err:
        raise HubError(f"{ckpt}: not a readable Lightning checkpoint ({str(err).splitlines()[0]})") from None
    if not isinstance(state, dict) or not isinstance(state.get("state_dict"), dict):
        raise HubError(f"{ckpt}: no state_dict (expected a checkpoint written by mapworld fit)")
    return state


def _monitored_score(state: dict) -> dict:
    """ModelCheckpoint's best monitored score in the checkpoint (e.g. ``val/pdms``), if any."""
    for key, value in (state.get("callbacks") or {}).items():
        if key.startswith("ModelCheckpoint") and value.get("best_model_score") is not None:
            return {str(value.get("monitor")): round(float(value["best_model_score"]), 4)}
    return {}


def _data_summary(config: dict) -> dict:
    source = ((config.get("data") or {}).get("init_args") or {}).get("source") or {}
    return {"source": source.get("class_path"), **{k: v for k, v in (source.get("init_args") or {}).items()
                                                     if k in ("profile", "world", "split_names", "logs")}}


def card_text(cfg: PretrainedCfg) -> str:
    """The model card (README.md of the release)."""
    zoo = f"zoo/{cfg.model}.yaml"
    rows = [f"| {k} | {cfg.metrics[k]:.4f} |" for k in CARD_METRICS if isinstance(cfg.metrics.get(k), (int, float))]
    rows += [f"| {k} | {v:.4f} |" for k, v in cfg.metrics.items() if "/" in k and isinstance(v, (int, float))]
    data = cfg.data
    t = cfg.training
    lines = [f"# {cfg.name}", "",
             f"`{cfg.class_path}` (zoo entry `{cfg.model}`, `{zoo}`) trained on "
             f"{'the embedded driving world' if cfg.tag == 'embedded' else 'NAVSIM' if cfg.tag == 'navsim' else cfg.tag}.",
             "", "| | |", "|---|---|",
             f"| data | `{data.get('source')}`, profile `{data.get('profile')}` |",
             f"| training command | `{t.get('command')}` |",
             f"| commit | `{t.get('commit')}` (mapworld {t.get('mapworld')}) |",
             f"| seed | {t.get('seed')} |",
             f"| checkpoint | {t.get('checkpoint')} (epoch {t.get('epoch')}, step {t.get('global_step')}) |",
             f"| created | {cfg.created} |", "",
             f"## Scores ({'split ' + repr(cfg.split) if cfg.split else 'not tested'}"
             f"{', ' + str(cfg.metrics['scenes']) + ' scenes' if 'scenes' in cfg.metrics else ''})", ""]
    lines += (["| metric | value |", "|---|---|", *rows] if rows else ["none recorded"])
    lines += ["", "## Files", "", "| file | bytes | sha256 |", "|---|---|---|",
              *[f"| {f.name} | {f.bytes} | `{f.sha256}` |" for f in cfg.files],
              "", "## Use", "", "```bash",
              f"lightning test --config {zoo} --ckpt_path pretrained:{cfg.name}",
              f"lightning fit --config {zoo} --init_from pretrained:{cfg.name}   # fine-tune from these weights",
              "```", "", "```python", "import mapworld",
              f"model = mapworld.load_pretrained({cfg.name!r})  # verified, then loaded from safetensors", "```", ""]
    return "\n".join(lines)


def export_release(ckpt: str | Path, to: str | Path, name: str | None = None, config: str | Path | None = None,
                   metrics: str | Path | dict | None = None, split: str | None = None,
                   training: dict | None = None) -> PretrainedCfg:
    """Write the release of a checkpoint into the release directory ``to`` (module docstring).

    ``config``: the run's resolved config (default: ``config.yaml`` of the checkpoint's run,
    ``<run>/checkpoints/x.ckpt`` -> ``<run>/config.yaml``); ``metrics``: a ``summary.json`` of a test
    run (or its dict) scored on ``split`` (default: its stage), else the checkpoint's monitored
    validation score; ``training``: command / commit / seed, default from the run's ``run.json``.
    The weights are loaded into the config's model before anything is written, so a checkpoint
    that does not fit its config is refused.
    """
    import safetensors.torch
    import yaml

    from .load import fit_weights, model_from_config

    ckpt = Path(ckpt)
    config_path = Path(config) if config else ckpt.parent.parent / CONFIG
    if not config_path.is_file():
        raise HubError(f"{config_path}: no config of the checkpoint's run (the CLI writes config.yaml in the "
                       "run's log directory); pass --config")
    run_config = yaml.safe_load(config_path.read_text())
    class_path = (run_config.get("model") or {}).get("class_path")
    if not class_path:
        raise HubError(f"{config_path}: no model.class_path")
    entry = zoo_entry_of(class_path)
    source = _data_summary(run_config).get("source") or ""
    name = name or f"{entry}.{TAGS.get(source.rpartition('.')[2], 'data')}"
    if not NAME.match(name):
        raise HubError(f"release name {name!r}: expected <zoo entry>.<tag> (a-z, 0-9, _ and -)")
    if name.partition(".")[0] != entry:
        raise HubError(f"release name {name!r}: the checkpoint is a {entry} ({class_path}); name it {entry}.<tag>")
    state = _checkpoint(ckpt)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in state["state_dict"].items()}
    fit_weights(model_from_config(run_config, config_path), tensors, name, run_config)
    if isinstance(metrics, (str, Path)):
        summary = json.loads(Path(metrics).read_text())
    else:
        summary = dict(metrics or {})
    scores = {k: v for k, v in summary.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    if not scores:  # untested: the monitored validation score, if the checkpoint has one
        scores = _monitored_score(state)
        split = split or ("val (the run's validation batches)" if scores else None)
    split = split or summary.get("stage")
    info_path = config_path.parent / RUN_INFO
    info = json.loads(info_path.read_text()) if info_path.is_file() else {}
    training = {"command": info.get("command") or f"mapworld fit --config {config_path.name}",
                "commit": info.get("commit", "unknown"), "seed": run_config.get("seed_everything"),
                "mapworld": info.get("mapworld", __version__), "checkpoint": ckpt.name,
                "epoch": state.get("epoch"), "global_step": state.get("global_step"), **(training or {})}
    blobs = {WEIGHTS: safetensors.torch.save(tensors, metadata={"release": name, "class_path": class_path}),
             CONFIG: yaml.safe_dump(run_config, sort_keys=False).encode()}
    created = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    cfg = PretrainedCfg(name, entry, class_path, (), scores, split, _data_summary(run_config), training, created)
    card = card_text(PretrainedCfg(**{**cfg.__dict__, "files": _files(blobs)})).encode()
    blobs[CARD] = card
    cfg = PretrainedCfg(**{**cfg.__dict__, "files": _files(blobs)})
    blobs[MANIFEST] = json.dumps(cfg.manifest(), indent=1).encode()
    _write_folder(Path(to), name, blobs)
    return cfg


def _files(blobs: dict[str, bytes]) -> tuple[ReleaseFile, ...]:
    return tuple(ReleaseFile(n, sha256_of(b), len(b)) for n, b in blobs.items() if n != MANIFEST)


def _write_folder(to: Path, name: str, blobs: dict[str, bytes]) -> None:
    """``to/name`` replaced whole by the files of ``blobs``, then its entry in ``to/index.json``."""
    to.mkdir(parents=True, exist_ok=True)
    tmp, old = to / f".{name}.tmp-{os.getpid()}", to / f".{name}.old-{os.getpid()}"
    tmp.mkdir()
    try:
        for file, data in blobs.items():
            (tmp / file).write_bytes(data)
        with _locked(to):
            index_path = to / INDEX
            index = json.loads(index_path.read_text()) if index_path.is_file() else {"format": INDEX_FORMAT,
                                                                                     "releases": {}}
            if index.get("format") != INDEX_FORMAT:
                raise HubError(f"{index_path}: not a release index (format {index.get('format')!r})")
            if (to / name).exists():
                os.replace(to / name, old)
            os.replace(tmp, to / name)
            index["releases"][name] = json.loads(blobs[MANIFEST])
            index["releases"] = dict(sorted(index["releases"].items()))
            write_atomic(index_path, json.dumps(index, indent=1).encode())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def _rebased(path: str, results: Path, entry: str, seed: int) -> Path:
    """A path a leaderboard record wrote (relative to where it ran) inside ``results``."""
    parts = Path(path).parts
    for i in range(len(parts) - 2):
        if parts[i:i + 3] == ("runs", entry, f"seed_{seed}"):
            return results.joinpath(*parts[i:])
    return Path(path)


def release_leaderboard(results: str | Path, to: str | Path, tag: str | None = None) -> dict:
    """The best trained run (highest PDMS over seeds) of every leaderboard entry as a release in ``to``;
    entries with nothing trained or no checkpoint on this machine are listed with the reason."""
    results = Path(results)
    records = sorted((results / "runs").glob("*/seed_*/record.json"))
    if not records:
        raise HubError(f"{results}: no leaderboard runs (runs/<entry>/seed_<k>/record.json)")
    by_entry: dict[str, list[dict]] = {}
    for path in records:
        record = json.loads(path.read_text())
        by_entry.setdefault(record["entry"], []).append(record)
    released, skipped = [], {}
    for entry, runs in sorted(by_entry.items()):
        done = [r for r in runs if r.get("status") == "done"]
        if not any(r.get("trained") for r in done):
            skipped[entry] = "nothing trained (a reference planner or a given checkpoint)" if done else "no finished run"
            continue
        scored = []
        for r in done:
            ckpt = _rebased(r["ckpt"], results, entry, r["seed"])
            summary = _rebased(r["summary"], results, entry, r["seed"])
            if ckpt.is_file() and summary.is_file():
                scored.append((json.loads(summary.read_text()).get("pdms", float("-inf")), r, ckpt, summary))
        if not scored:
            skipped[entry] = f"no checkpoint on this machine ({_rebased(done[0]['ckpt'], results, entry, done[0]['seed'])})"
            continue
        pdms, record, ckpt, summary = max(scored, key=lambda s: s[0])
        cfg = export_release(ckpt, to, name=f"{entry}.{tag}" if tag else None, metrics=summary,
                             split=record.get("split"),
                             training={"command": f"mapworld leaderboard --config configs/leaderboard.yaml --only "
                                                  f"{entry}  (seed {record['seed']})",
                                       "commit": record.get("commit", "unknown"), "seed": record["seed"]})
        released.append({"name": cfg.name, "seed": record["seed"], "pdms": pdms,
                         "of_seeds": len(done)})
    return {"releases": released, "skipped": skipped, "to": str(to)}
