"""Scoring reference planners on a split: ``mapworld score --planner human|constant_velocity|pdm_closed``."""

from __future__ import annotations

import torch

from ..data.contract import collate, to_torch
from ..data.world import EmbeddedWorld, WorldConfig
from .openloop import OpenLoopMetrics
from .pdms import V1_KEYS, pdm_closed, pdms

PLANNERS = ("human", "constant_velocity", "pdm_closed")


def reference_plan(name: str, batch: dict) -> torch.Tensor:
    """(B, 8, 3) plans of a reference planner for a collated batch."""
    if name == "human":
        return batch["targets"]["trajectory"].double()
    if name == "constant_velocity":
        v = batch["features"]["ego_status"][:, 4].double()
        t = torch.arange(1, 9, dtype=torch.float64) * 0.5
        zeros = torch.zeros(len(v), 8, dtype=torch.float64)
        return torch.stack([v[:, None] * t[None], zeros, zeros], -1)
    if name == "pdm_closed":
        return pdm_closed(batch["scene"], batch["scene"]["ego_state"].double())[0]
    raise ValueError(f"--planner {name!r}: expected one of {', '.join(PLANNERS)}")


def score_planner(name: str, split: str = "val", n: int = 200, seed: int = 0, batch_size: int = 32) -> dict:
    """Mean v1 PDMS sub-scores and open-loop metrics of a reference planner over the first ``n`` samples."""
    if name not in PLANNERS:
        raise ValueError(f"--planner {name!r}: expected one of {', '.join(PLANNERS)}")
    world = EmbeddedWorld(WorldConfig(seed=seed), "tiny")
    n = min(n, world.config.size(split))
    sums = {k: 0.0 for k in V1_KEYS}
    openloop = OpenLoopMetrics()
    for first in range(0, n, batch_size):
        batch = collate([to_torch(world.sample(split, i)) for i in range(first, min(first + batch_size, n))])
        plan = reference_plan(name, batch)
        for k, v in pdms(plan, batch["scene"]).items():
            sums[k] += float(v.sum())
        openloop.update(plan, batch["targets"]["trajectory"], batch["scene"])
    result = {"planner": name, "split": split, "samples": n}
    result.update({k: round(v / n, 4) for k, v in sums.items()})
    result.update({k: round(float(v), 4) for k, v in openloop.compute().items()})
    return result
