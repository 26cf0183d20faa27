"""The whole metric suite over one evaluation: PDMS / EPDMS, open-loop, multi-modal.

One object, used by ``mapworld score`` and by every PlannerModule's validate / test, so the
two can never disagree on how a planner's output is scored.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .multimodal import MultiModalMetrics
from .openloop import OpenLoopMetrics
from .scorer import MAX_SCORED_MODES, DrivingScore, write_results


class MetricSuite(torch.nn.Module):
    """``update(batch, output, earlier)`` per batch; ``compute()`` and ``write(dir)`` at the end."""

    def __init__(self, human_penalty_filter: bool = True, max_modes: int = MAX_SCORED_MODES, epdms: bool = True):
        super().__init__()
        self.scores = DrivingScore(human_penalty_filter=human_penalty_filter, max_modes=max_modes, epdms=epdms)
        self.openloop = OpenLoopMetrics()
        self.multimodal = MultiModalMetrics()

    def update(self, batch: dict, output: dict, earlier: tuple[torch.Tensor, torch.Tensor] | None = None,
               closed: dict | None = None) -> None:
        """``output``: a planner's (``trajectory``, optional ``modes`` / ``mode_probs`` / ``mode_world_ce``,
        see :func:`~mapworld.metrics.scorer.mode_scores`); ``earlier``:
        (plan, initial state) on the frame 0.5 s earlier, for EC; ``closed``: a PDM-Closed result
        already computed for these scenes."""
        plan, modes, probs = output["trajectory"], output.get("modes"), output.get("mode_probs")
        self.scores.update(plan, batch["scene"], batch["meta"], prev_plan=None if earlier is None else earlier[0],
                           prev_state=None if earlier is None else earlier[1], modes=modes, mode_probs=probs,
                           closed=closed, mode_world_ce=output.get("mode_world_ce"))
        self.openloop.update(plan, batch["targets"]["trajectory"], batch["scene"], modes=modes)
        if "alt_trajectories" in batch["targets"]:
            self.multimodal.update(plan[:, None] if modes is None else modes, batch["targets"]["trajectory"],
                                   batch["targets"]["alt_trajectories"], None if modes is None else probs)

    def write(self, directory: str | Path, extra: dict | None = None, on_this_rank: bool = True) -> dict[str, float]:
        """Every aggregate (over all processes), with the per-scene CSV and a JSON summary of every
        aggregate (PDMS, EPDMS, open-loop, multi-modal) written where
        ``on_this_rank``. Call it on every process under DDP: the states are gathered."""
        rows, values = self.scores.results()
        self.last_rows = rows  # the per-scene rows of this evaluation (the training BEV images quote them)
        values.update({k: float(v) for k, v in self.openloop.compute().items()})
        if self.multimodal.scenes > 0:
            values.update({k: float(v) for k, v in self.multimodal.compute().items()})
        if on_this_rank:
            write_results(rows, {**values, **(extra or {}), "scenes": len(rows)}, directory)
        return values

    def reset(self) -> None:
        for metric in (self.scores, self.openloop, self.multimodal):
            metric.reset()
