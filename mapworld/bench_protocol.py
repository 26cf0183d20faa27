"""``mapworld bench protocol``: what each run of a leaderboard plan costs on this machine, and the total.

Every entry is measured, not assumed, on a small copy of its protocol's data (its own configs and the
generated protocol layer, with the train and validation splits cut to what the measurement needs and read
from caches, as the runs read theirs):

- ``cache_ms_per_sample``: building the caches (training samples; scored scenes), with the runs' 2 workers;
- ``train_samples_per_s``: :func:`mapworld.bench.bench_train` from the cache;
- per scored scene, through the same metric suites the runs use: ``load_ms`` (cached sample and collate),
  ``plan_ms``, ``earlier_ms`` (the plan on the frame 0.5 s earlier, test only), ``val_score_ms`` (PDMS)
  and ``test_score_ms`` (PDMS, EPDMS with PDM-Closed, open loop, multi-modal);
- ``startup_s``: building the command's model and data (once per command);
- ``prepare_ms_per_sample``: the entry's prepare commands (anchors, anchor scores) per training sample, counted
  once per training split with the caches.

A run's projected seconds are then ``startup x commands + epochs x train_samples / train rate + evaluations x
val_scenes x (load + plan + val score) + tests x test scenes x (load + plan + earlier + test score)``, with
``tests`` the best and last checkpoints and every ``also_test`` split (an upper bound: the last one is not
tested again where it is the best). The caches of a data configuration are built once for every entry
and seed that share it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import torch

WARMUP_STEPS = 3


def _layer(path: Path, layer: dict) -> str:
    import yaml

    path.write_text(yaml.safe_dump(layer, sort_keys=True))
    return str(path)


def _source_layer(world: dict, caches: dict) -> dict:
    return {"data": {"init_args": {"source": {"init_args": {"world": world, "cache": caches}}}}}


@contextlib.contextmanager
def _data_cache(directory: Path):
    """``$MAPWORLD_CACHE`` set to ``directory`` meanwhile: the files an entry's prepare commands write (anchors,
    anchor scores) go there, and its model reads them from there."""
    saved = os.environ.get("MAPWORLD_CACHE")
    os.environ["MAPWORLD_CACHE"] = str(directory)
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("MAPWORLD_CACHE", None)
        else:
            os.environ["MAPWORLD_CACHE"] = saved


def measure_run(layers: list[str], protocol, workdir: Path, steps: int = 10, scenes: int = 32,
                trainable: bool = True, prepare=()) -> dict:
    """The per-part costs of one entry (the module docstring), on ``scenes`` validation scenes and
    ``WARMUP_STEPS + steps`` training batches read from caches written under ``workdir``; ``prepare``: the
    entry's prepare commands, run on those training batches' scenes and timed per training sample."""
    from .data.contract import collate
    from .lightning_cli import data_from_configs, lightning_cli
    from .metrics.suite import MetricSuite
    from .protocol import build_caches, cache_folder

    data = data_from_configs(layers)
    splits, batch = data.splits, data.batch_size
    sizes = {f"{splits['val']}_size": scenes}
    if trainable:
        sizes[f"{splits['train']}_size"] = (WARMUP_STEPS + steps) * batch
    small = data_from_configs([*layers, _layer(workdir / "sizes.yaml", _source_layer(sizes, {}))])
    local = dataclasses.replace(protocol, cache_root=str(workdir / "cache"))
    caches = {s: str(cache_folder(local, small.source.cache_spec(s)))
              for s in ([splits["train"]] if trainable else []) + [splits["val"]]}
    layers = [*layers, _layer(workdir / "bench.yaml", _source_layer(sizes, caches))]
    built = {}
    for split, folder in caches.items():  # one split at a time, to time each
        one = data_from_configs(layers)
        one.source.cache = {split: folder}
        t0 = time.perf_counter()
        fresh = build_caches(one)
        built[split] = (time.perf_counter() - t0) * 1000 / one.source.world.size(split) if fresh else None
    out = {"batch_size": batch, "cache_ms_per_sample": {"train": built.get(splits["train"]), "scored": built[splits["val"]]}}
    if prepare:
        from .cli import main

        t0 = time.perf_counter()
        for command in prepare:
            main([*command, *(a for c in layers for a in ("--data", c))])
        out["prepare_ms_per_sample"] = round((time.perf_counter() - t0) * 1000 / small.source.world.size(splits["train"]), 2)
    if trainable:
        from .bench import bench_train

        out["train_samples_per_s"] = bench_train(layers, steps=steps, warmup=WARMUP_STEPS)["train_samples_per_s"]
    t0 = time.perf_counter()
    cli = lightning_cli([a for c in layers for a in ("--config", c)], run=False)
    out["startup_s"] = round(time.perf_counter() - t0, 2)
    model, dataset = cli.model.eval(), cli.datamodule.dataset("val")
    if hasattr(model, "anchor_set"):  # the prepared anchors (a test reads them from its checkpoint)
        model.anchor_set.for_timing(cli.datamodule)
    suites = {"val": MetricSuite(epdms=False), "test": MetricSuite()}
    clock = dict.fromkeys(("load_ms", "plan_ms", "earlier_ms", "val_score_ms", "test_score_ms"), 0.0)

    def timed(key, fn, *args, **kwargs):
        t = time.perf_counter()
        result = fn(*args, **kwargs)
        clock[key] += (time.perf_counter() - t) * 1000
        return result

    with torch.no_grad():
        warm = collate([dataset[i] for i in range(min(batch, len(dataset)))])  # first calls, untimed
        first_plan = model.evaluation_plan(warm)
        MetricSuite().update(warm, first_plan, model.plan_earlier(warm), closed=first_plan.get("pdm_closed"))
        for first in range(0, len(dataset), batch):
            rows = range(first, min(first + batch, len(dataset)))
            b = timed("load_ms", lambda rows=rows: collate([dataset[i] for i in rows]))
            plan = timed("plan_ms", model.evaluation_plan, b)
            earlier = timed("earlier_ms", model.plan_earlier, b)
            timed("val_score_ms", suites["val"].update, b, plan, None, closed=plan.get("pdm_closed"))
            timed("test_score_ms", suites["test"].update, b, plan, earlier, closed=plan.get("pdm_closed"))
    out.update({k: round(v / len(dataset), 2) for k, v in clock.items()})
    return out


def projected_seconds(cost: dict, protocol, tested_scenes: int, commands: int, trainable: bool) -> dict:
    """One run's seconds by part (the module docstring's formula) from :func:`measure_run`'s costs;
    ``tested_scenes``: the scenes of every test the run makes, ``commands`` its fit and tests."""
    scored = cost["load_ms"] + cost["plan_ms"]
    parts = {"startup": cost["startup_s"] * commands,
             "test": tested_scenes * (scored + cost["earlier_ms"] + cost["test_score_ms"]) / 1000}
    if trainable:
        parts["train"] = protocol.samples_seen / cost["train_samples_per_s"]
        parts["validation"] = protocol.evaluations * protocol.val_scenes * (scored + cost["val_score_ms"]) / 1000
    return {k: round(v, 1) for k, v in parts.items()}


def bench_protocol(plans: list[str], seeds: list[int | None] | None = None, steps: int = 10, scenes: int = 32,
                   only: list[str] | None = None) -> dict:
    """Measure every entry of the leaderboard ``plans`` (``only``: just these entries) and project each
    plan's total on this machine; ``seeds``: seeds per learned entry for each plan (None: the plan's own; an
    entry with nothing to train runs once, as in the leaderboard)."""
    from .leaderboard import files_hash, load_plan, machine_name, trains, write_generated_layers
    from .lightning_cli import data_from_configs
    from .protocol import cache_folder

    measured: dict[tuple, dict] = {}
    report = {"benchmark": "protocol", "machine": machine_name(), "steps": steps, "scenes": scenes, "plans": {}}
    caches_counted: set = set()  # cache folders, and (training folder, prepare commands)
    total = 0.0
    with tempfile.TemporaryDirectory(prefix="mapworld-bench-protocol-") as tmp:
        for p, path in enumerate(plans):
            plan = load_plan(path, results=str(Path(tmp) / f"plan_{p}"))
            if plan.protocol is None:
                raise ValueError(f"bench protocol: {path} names no protocol")
            write_generated_layers(plan)
            rows, plan_total = {}, 0.0
            for entry in plan.entries:
                if only and entry.name not in only:
                    continue
                layers, trainable = plan.layers(entry), trains(plan.own_layers(entry)) and not entry.ckpt
                digest = (files_hash(layers), entry.prepare)  # a measurement times its prepare commands too
                if digest not in measured:
                    work = Path(tmp) / f"entry_{len(measured)}"
                    work.mkdir()
                    with _data_cache(Path(tmp) / "data_cache"):  # shared, as ~/.cache/mapworld is by the runs
                        measured[digest] = measure_run(layers, plan.protocol, work, steps, scenes, trainable,
                                                       entry.prepare)
                cost = measured[digest]
                data = data_from_configs(layers)
                size = data.source.world.size
                tests = 2 if trainable else 1  # best and last (an upper bound), or the reference planner's one
                also = sum(size(s) for s in plan.also_test)
                run = projected_seconds(cost, plan.protocol, tests * size(data.splits["test"]) + also,
                                        tests + len(plan.also_test) + (1 if trainable else 0), trainable)
                n = len(plan.seeds_of(entry)) if seeds is None or seeds[p] is None else seeds[p]
                n = n if trainable else 1  # the leaderboard runs a planner with nothing to train once
                # the caches of a data configuration: built once for every entry and seed that reads them
                cache_s = 0.0
                scored = cache_folder(plan.protocol, data.source.cache_spec(data.splits["val"]))
                if scored not in caches_counted:
                    caches_counted.add(scored)
                    scenes_scored = plan.protocol.val_scenes + size(data.splits["test"]) + also
                    cache_s += (cost["cache_ms_per_sample"]["scored"] or 0) * scenes_scored / 1000
                train = cache_folder(plan.protocol, data.source.cache_spec(data.splits["train"]))
                if trainable and train not in caches_counted:
                    caches_counted.add(train)
                    cache_s += (cost["cache_ms_per_sample"]["train"] or 0) * plan.protocol.train_samples / 1000
                if entry.prepare and (train, entry.prepare) not in caches_counted:  # its files: once per training split
                    caches_counted.add((train, entry.prepare))
                    cache_s += cost["prepare_ms_per_sample"] * plan.protocol.train_samples / 1000
                per_run = sum(run.values())
                rows[entry.name] = {**cost, "run_s": run, "run_total_s": round(per_run, 1), "seeds": n,
                                    "caches_s": round(cache_s, 1), "total_s": round(per_run * n + cache_s, 1)}
                plan_total += per_run * n + cache_s
            report["plans"][path] = {"entries": rows, "total_h": round(plan_total / 3600, 2)}
            total += plan_total
    report["total_h"] = round(total / 3600, 2)
    return report
