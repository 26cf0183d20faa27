"""Scoring reference planners on a split of the embedded world: ``mapworld score --planner NAME``.

The plans come from :mod:`mapworld.metrics.reference`; this module builds the data and writes the
per-scene CSV and summary of the metric suite.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from .data.contract import collate
from .data.datamodule import WorldDataset, _worker_init
from .data.world import WorldConfig
from .metrics.reference import PLANNERS, reference_plan
from .metrics.suite import MetricSuite


def score_planner(name: str, split: str = "val", n: int = 200, seed: int = 0, batch_size: int = 32,
                  out: str | Path | None = None, workers: int = 1) -> dict:
    """Mean PDMS / EPDMS sub-scores, open-loop and multi-modal metrics of a reference planner over
    the first ``n`` samples; with ``out``, per-scene CSV and JSON summary written there."""
    return score_planners([name], split, n, seed, batch_size, None if out is None else {name: out}, workers)[name]


def score_planners(names: list[str], split: str = "val", n: int = 200, seed: int = 0, batch_size: int = 32,
                   outs: dict[str, str | Path] | None = None, workers: int = 1) -> dict[str, dict]:
    """:func:`score_planner` of each of ``names`` in one pass over the data (each sample is drawn once);
    ``outs``: the folder of each planner's per-scene CSV and summary, where wanted."""
    for name in names:
        if name not in PLANNERS:
            raise ValueError(f"--planner {name!r}: expected one of {', '.join(PLANNERS)}")
    outs = outs or {}
    dataset = WorldDataset(WorldConfig(seed=seed), "tiny", split)
    n = min(n, len(dataset))
    loader = DataLoader(torch.utils.data.Subset(dataset, range(n)), batch_size=batch_size, collate_fn=collate,
                        num_workers=workers, worker_init_fn=_worker_init if workers else None)
    suites = {name: MetricSuite() for name in names}
    for batch in loader:
        prev = batch["features"].get("prev")
        for name, suite in suites.items():
            plan, earlier, closed = reference_plan(name, batch)
            suite.update(batch, {"trajectory": plan}, None if earlier is None else (earlier, prev["ego_state"]), closed)
    results = {}
    for name, suite in suites.items():
        out = outs.get(name)
        values = suite.write(out or ".", {"planner": name, "split": split}, on_this_rank=out is not None)
        results[name] = {"planner": name, "split": split, "samples": n, **{k: _round(v) for k, v in values.items()}}
    return results


def _round(v) -> float | None:
    v = float(v)
    return None if math.isnan(v) else round(v, 4)
