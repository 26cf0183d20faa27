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
    if name not in PLANNERS:
        raise ValueError(f"--planner {name!r}: expected one of {', '.join(PLANNERS)}")
    dataset = WorldDataset(WorldConfig(seed=seed), "tiny", split)
    n = min(n, len(dataset))
    loader = DataLoader(torch.utils.data.Subset(dataset, range(n)), batch_size=batch_size, collate_fn=collate,
                        num_workers=workers, worker_init_fn=_worker_init if workers else None)
    suite = MetricSuite()
    for batch in loader:
        plan, earlier, closed = reference_plan(name, batch)
        prev = batch["features"].get("prev")
        suite.update(batch, {"trajectory": plan}, None if earlier is None else (earlier, prev["ego_state"]), closed)
    values = suite.write(out or ".", {"planner": name, "split": split}, on_this_rank=out is not None)
    return {"planner": name, "split": split, "samples": n, **{k: _round(v) for k, v in values.items()}}


def _round(v) -> float | None:
    v = float(v)
    return None if math.isnan(v) else round(v, 4)
