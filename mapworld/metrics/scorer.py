"""One pass from plans to PDMS (v1), EPDMS (v2) and the mode-weighted PDMS, per scene.

:func:`score_plans` simulates the plan, the logged human trajectory (for v2's human filter)
and, when given, the plan made on the frame 0.5 s earlier (for EC) in one batched call, scores
them against the ``scene`` context and aggregates both versions (``pdms.py``); PDM-Closed
(``pdm_closed.py``) gives each version's EP normaliser, computed here unless passed in.

Bad plans never stop an evaluation: a plan that is not (8, 3), or holds a non-finite
position or heading, is scored 0 on every key with its reason in ``reason``; a ``scene``
without a field the requested metrics need raises :class:`MissingSceneField` naming it.
:class:`DrivingScore` is the torchmetrics wrapper: per-scene ``cat`` states (DDP-safe),
means from :meth:`DrivingScore.compute`, and a per-scene CSV plus JSON summary.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import torch
from torchmetrics import Metric

from ..atomic import atomic_open, write_json
from .comfort import extended_comfort
from .pdm_closed import pdm_closed
from .pdms import (
    V1_KEYS,
    V2_KEYS,
    human_filter,
    sub_scores,
    v1_aggregate,
    v1_multiplier,
    v2_aggregate,
    v2_multiplier,
    v2_progress,
)
from .simulation import simulate

NUM_POSES = 8
# bump when a rule changes scores; summaries and leaderboard records carry it. 2: agreement with the
# official devkit (issue 23): PDM-Closed from the t = 0 observation, the devkit's initial state, EC only
# where the earlier frame is scored, NAVSIM's oncoming area. 3: PDM-Closed's forecast at the logged
# velocity, baseline headings and vertex-cut corridor; exact DAC / DDC edges; connectors in multiple
# lanes; navsim's velocity-fit regulariser; HC without the state at -0.1 s
SCORER_VERSION = 3
MAX_SCORED_MODES = 6
SCORE_KEYS = V1_KEYS + V2_KEYS
PDMS_FIELDS = ("drivable_sd", "lane_id", "connector_bits", "intersection", "route_area_sd", "light_id", "light_red",
               "route", "route_valid", "route_vertex_s", "agent_boxes", "agent_class", "agent_valid", "agent_moving", "agent_velocity",
               "speed_limit", "ego_state")
EPDMS_FIELDS = {"ego_past_states": "history comfort (HC)", "expert_future": "the human filter",
                "prev_scored": "extended comfort (EC)"}


class MissingSceneField(KeyError):
    """A metric needs a ``scene`` field the batch does not carry."""

    def __str__(self) -> str:
        return str(self.args[0])


def require(scene: dict, fields, needed_by: str) -> None:
    for name in fields:
        if name not in scene:
            raise MissingSceneField(f"scene.{name}: missing; {needed_by} needs it")


def check_plans(plans, batch: int, name: str = "plan") -> tuple[torch.Tensor, list[str]]:
    """(B, 8, 3) float64 plans with bad rows zeroed, and a reason per scene ('' when valid).

    ``plans`` is a (B, N, 3) tensor or a sequence of B (N_i, 3) tensors (N may differ).
    """
    rows = list(plans) if not isinstance(plans, torch.Tensor) else list(plans.unbind(0))
    if len(rows) != batch:
        raise ValueError(f"{name}: {len(rows)} plans for {batch} scenes")
    out = torch.zeros(batch, NUM_POSES, 3, dtype=torch.float64)
    reasons = []
    for i, row in enumerate(rows):
        row = torch.as_tensor(row)
        if row.ndim != 2 or row.shape != (NUM_POSES, 3):
            reasons.append(f"{name}: shape {tuple(row.shape)}, expected ({NUM_POSES}, 3)")
            continue
        row = row.double().cpu()
        bad_xy = ~torch.isfinite(row[:, :2]).all(-1)
        if bad_xy.any():
            reasons.append(f"{name}: non-finite position at pose {int(bad_xy.nonzero()[0])}")
            continue
        bad_h = ~torch.isfinite(row[:, 2])
        if bad_h.any():
            reasons.append(f"{name}: non-finite heading at pose {int(bad_h.nonzero()[0])}")
            continue
        out[i] = row
        reasons.append("")
    return out, reasons


def human_plan(scene: dict) -> torch.Tensor:
    """The logged trajectory (B, 8, 3) at 0.5 ... 4 s from ``scene.expert_future`` (10 Hz)."""
    return scene["expert_future"][:, 5:5 * NUM_POSES + 1:5].double()


def _masked_best(s: dict, closed: dict, multiplier) -> torch.Tensor:
    return torch.maximum(s["progress"] * multiplier(s), closed["progress"] * multiplier(closed))


def score_plans(plan, scene: dict, prev_plan=None, prev_state: torch.Tensor | None = None, modes=None,
                mode_probs: torch.Tensor | None = None, closed: dict | None = None, human_penalty_filter: bool = True,
                max_modes: int = MAX_SCORED_MODES, epdms: bool = True, mode_world_ce: torch.Tensor | None = None) -> dict:
    """Per-scene scores (B,) float64 for plans (B, 8, 3) in each sample's frame.

    Returns every key of :data:`SCORE_KEYS`, ``reason`` (list of str), and with ``modes``
    (B, M, 8, 3) also the diagnostics of :data:`MODE_KEYS` (:func:`mode_scores`; ``mode_probs``
    uniform when absent, ``mode_world_ce`` a world model's per-mode cross-entropy).
    ``prev_plan`` (B, 8, 3) is the plan made on the frame 0.5 s earlier, in that frame, and
    ``prev_state`` (B, 11) its initial state (``features.prev.ego_state``); without them, and where
    ``scene.prev_scored`` is False, EC is NaN and EPDMS divides by 14. ``closed`` takes a
    precomputed :func:`pdm_closed` result (NAVSIM's metric cache). ``epdms=False`` computes PDMS
    (v1) alone: no human run, no EC, no v2 keys.
    """
    require(scene, PDMS_FIELDS, "PDMS")
    if epdms:
        require(scene, EPDMS_FIELDS, "EPDMS " + " and ".join(EPDMS_FIELDS.values()))
    b = scene["ego_state"].shape[0]
    plan, reasons = check_plans(plan, b)
    rejected = torch.tensor([bool(r) for r in reasons])  # before earlier-frame reasons join the column
    initial = scene["ego_state"].double()
    if closed is None:
        closed = pdm_closed(scene, initial)
    if not epdms:
        s = sub_scores(simulate(plan, initial), scene)
        out = v1_aggregate(s, _masked_best(s, closed["v1"], v1_multiplier))
        return _finish(out, rejected, reasons, scene, modes, mode_probs, closed, max_modes, mode_world_ce)
    proposals, starts = [plan, human_plan(scene)], [initial, initial]
    if prev_plan is not None:
        if prev_state is None:
            raise ValueError("prev_plan given without prev_state (features.prev.ego_state)")
        prev_plan, prev_reasons = check_plans(prev_plan, b, "earlier-frame plan")
        proposals.append(prev_plan)
        starts.append(prev_state.double())
    states = simulate(torch.cat(proposals), torch.cat(starts)).split(b)
    pair = torch.stack(states[:2], 1).flatten(0, 1)  # plan and human rows of each scene together
    both = sub_scores(pair, scene, scene["ego_past_states"].double().repeat_interleave(2, 0))
    s = {k: v[0::2] for k, v in both.items()}
    human = {k: v[1::2] for k, v in both.items()}  # NAVSIM scores the human without its past: HC unused
    out = v1_aggregate(s, _masked_best(s, closed["v1"], v1_multiplier))
    ep = v2_progress(s, _masked_best(s, closed["v2"], v2_multiplier))
    ec = torch.full((b,), math.nan, dtype=torch.float64)
    if prev_plan is not None:
        ec = torch.as_tensor(extended_comfort(states[0], states[2]), dtype=torch.float64)
        for i, r in enumerate(prev_reasons):
            if r:
                ec[i] = 0.0
                reasons[i] = "; ".join(x for x in (reasons[i], r) if x)
        # navsim pairs a token with its earlier frame only where that frame is scored too; EC is NaN
        # elsewhere (``create_scene_aggregators`` starts the column at NaN)
        ec = torch.where(scene["prev_scored"].reshape(b).cpu(), ec, torch.full_like(ec, math.nan))
    filtered = human_filter(s, human) if human_penalty_filter else s
    out.update(v2_aggregate(filtered, ec=ec, ep=ep))
    return _finish(out, rejected, reasons, scene, modes, mode_probs, closed, max_modes, mode_world_ce)


def _finish(out, rejected, reasons, scene, modes, mode_probs, closed, max_modes, mode_world_ce=None) -> dict:
    """Add the multi-mode diagnostics, zero the scores of rejected plans, attach the reasons."""
    if modes is not None:
        out.update(mode_scores(modes, mode_probs, scene, closed, max_modes, mode_world_ce))
    for k, v in out.items():
        out[k] = torch.where(rejected, torch.zeros_like(v), v)
    out["reason"] = reasons
    return out


def candidate_scores(candidates: torch.Tensor, scene: dict, closed: dict) -> dict[str, torch.Tensor]:
    """PDMS (v1) and its sub-scores (B, M) of M candidate plans (B, M, 8, 3) per scene, with the
    scenes' PDM-Closed result ``closed`` as EP normaliser: one simulation per candidate. Keys:
    ``v1_nc``, ``v1_dac``, ``v1_ep``, ``v1_ttc``, ``v1_c``, ``pdms``; a rejected candidate (bad
    shape or non-finite value) scores 0 on every key."""
    b, m = candidates.shape[:2]
    flat, reasons = check_plans(candidates.double().cpu().reshape(b * m, *candidates.shape[2:]), b * m, "candidate")
    initial = scene["ego_state"].double().repeat_interleave(m, 0)
    s = sub_scores(simulate(flat, initial), scene)
    c1 = {key: closed["v1"][key].repeat_interleave(m, 0) for key in ("progress", "nc", "dac")}
    out = v1_aggregate(s, _masked_best(s, c1, v1_multiplier))
    rejected = torch.tensor([bool(r) for r in reasons])
    return {k: torch.where(rejected, torch.zeros_like(v), v).reshape(b, m) for k, v in out.items()}


MODE_KEYS = ("mm_weighted_pdms", "mm_selected_pdms", "mm_oracle_pdms", "mm_argmax_accuracy", "mm_p_ce_spearman")


def rank_correlation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Spearman's rho per row of (B, M) tensors: the Pearson correlation of the ranks (ties broken by
    order; exact ties among probabilities or cross-entropies do not occur in practice). NaN for M < 2."""
    ranks = [x.double().argsort(-1).argsort(-1).double() for x in (a, b)]
    ra, rb = (r - r.mean(-1, keepdim=True) for r in ranks)
    return (ra * rb).sum(-1) / (ra.square().sum(-1) * rb.square().sum(-1)).sqrt()


def mode_scores(modes: torch.Tensor, probs: torch.Tensor | None, scene: dict, closed: dict,
                max_modes: int = MAX_SCORED_MODES, mode_world_ce: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The multi-mode diagnostics (B,) of :data:`MODE_KEYS` for modes (B, M, 8, 3) with
    probabilities (B, M) (uniform when absent):

    * ``mm_weighted_pdms``: ``sum_m p_m PDMS(mode_m)`` over the ``max_modes`` most probable modes,
      p renormalised; ``mm_selected_pdms``: the PDMS of the most probable mode; ``mm_oracle_pdms``:
      the best PDMS among the scored modes (one simulation per scored mode; PDM-Closed is shared
      with the plan);
    * ``mm_argmax_accuracy``: 1 where the most probable mode is the mode nearest the logged expert
      (mean xy distance over 0.5 ... 4 s of ``scene.expert_future``), over all M modes;
    * ``mm_p_ce_spearman``: with ``mode_world_ce`` (B, M), a world model's cross-entropy per mode
      (MAP-World), Spearman's rho between p_m and -CE_m; NaN otherwise.
    Invalid modes score 0. A single mode has no selection to diagnose: every key is NaN (n/a).
    """
    b, m = modes.shape[:2]
    if m < 2:
        return {key: torch.full((b,), math.nan, dtype=torch.float64) for key in MODE_KEYS}
    if probs is None:
        probs = torch.full((b, m), 1.0 / m, dtype=torch.float64)
    probs, modes = probs.double().cpu(), modes.double().cpu()
    k = min(max_modes, m)
    top_p, top_i = probs.topk(k, dim=1)
    top_p = top_p / top_p.sum(1, keepdim=True).clamp(min=1e-12)
    picked = torch.gather(modes, 1, top_i[..., None, None].expand(-1, -1, *modes.shape[2:]))
    pdms = candidate_scores(picked, scene, closed)["pdms"]
    expert = human_plan(scene).cpu()[:, None, :, :2]
    nearest = torch.linalg.vector_norm(modes[..., :2] - expert, dim=-1).mean(-1).argmin(-1)
    spearman = torch.full((b,), math.nan, dtype=torch.float64)
    if mode_world_ce is not None:
        spearman = rank_correlation(probs, -mode_world_ce.double().cpu())
    return {"mm_weighted_pdms": (pdms * top_p).sum(1), "mm_selected_pdms": pdms[:, 0],
            "mm_oracle_pdms": pdms.amax(1), "mm_argmax_accuracy": (top_i[:, 0] == nearest).double(),
            "mm_p_ce_spearman": spearman}


# -- torchmetrics wrapper and export ------------------------------------------------------------

TEXT_BYTES = {"token": 64, "scenario_type": 64, "reason": 160}


def encode_text(values: list[str], width: int) -> torch.Tensor:
    """Strings as (N, width) uint8 rows (utf-8, zero padded), so they travel in ``cat`` states."""
    out = torch.zeros(len(values), width, dtype=torch.uint8)
    for i, v in enumerate(values):
        raw = v.encode()[:width]
        out[i, :len(raw)] = torch.tensor(list(raw), dtype=torch.uint8)
    return out


def decode_text(rows: torch.Tensor) -> list[str]:
    return [bytes(r[r > 0].tolist()).decode(errors="replace") for r in rows]


class DrivingScore(Metric):
    """PDMS, EPDMS (and the mode-weighted PDMS when modes are given) over scenes.

    Per-scene values are ``cat`` states, so :meth:`compute` and :meth:`rows` see every
    process's scenes under DDP. Means: EC over the scenes that have it (NaN elsewhere);
    ``invalid`` is the share of scenes whose plan was rejected (scored 0).
    """

    full_state_update = False
    higher_is_better = True

    def __init__(self, human_penalty_filter: bool = True, max_modes: int = MAX_SCORED_MODES, epdms: bool = True,
                 **kwargs):
        super().__init__(**kwargs)
        # not ``self.epdms``: that name is the state of the per-scene EPDMS values below
        self.human_penalty_filter, self.with_epdms = human_penalty_filter, epdms
        self.max_modes = max_modes
        for key in SCORE_KEYS + MODE_KEYS:
            self.add_state(key, default=[], dist_reduce_fx="cat")
        for key in TEXT_BYTES:
            self.add_state(key, default=[], dist_reduce_fx="cat")

    def update(self, plan, scene: dict, meta: dict | None = None, prev_plan=None,
               prev_state: torch.Tensor | None = None, modes=None, mode_probs=None,
               closed: dict | None = None, mode_world_ce: torch.Tensor | None = None) -> dict:
        """Score one batch; returns its per-scene result (as :func:`score_plans`)."""
        r = score_plans(plan, scene, prev_plan, prev_state, modes, mode_probs, closed, self.human_penalty_filter,
                        self.max_modes, self.with_epdms, mode_world_ce)
        b = len(r["reason"])
        for key in SCORE_KEYS + MODE_KEYS:  # v2 keys are NaN with epdms=False, mode keys n/a (NaN) without modes
            getattr(self, key).append(r.get(key, torch.full((b,), math.nan, dtype=torch.float64)).to(self.device))
        meta = meta or {}
        texts = {"token": meta.get("token", [""] * b), "scenario_type": meta.get("scenario_type", [""] * b),
                 "reason": r["reason"]}
        for key, width in TEXT_BYTES.items():
            getattr(self, key).append(encode_text(list(texts[key]), width).to(self.device))
        return r

    def _values(self, key: str) -> torch.Tensor:
        v = getattr(self, key)
        if isinstance(v, list):
            return torch.cat(v) if v else torch.zeros(0, dtype=torch.float64)
        return v

    def compute(self) -> dict[str, torch.Tensor]:
        return self._means()

    def _means(self) -> dict[str, torch.Tensor]:
        out = {}
        for key in SCORE_KEYS + MODE_KEYS:
            v = self._values(key).double()
            present = v[~torch.isnan(v)]
            if len(present) or key in SCORE_KEYS:
                out[key] = present.mean() if len(present) else torch.tensor(math.nan, dtype=torch.float64)
        reasons = self._values("reason")
        out["invalid"] = (reasons[:, 0] > 0).double().mean() if len(reasons) else torch.tensor(0.0)
        return out

    def rows(self) -> list[dict]:
        """One dict per scene: token, scenario_type, every score key, reason (this process's view
        after ``sync``; call inside ``sync_context`` under DDP, as :meth:`write` does)."""
        cols = {key: self._values(key).double().tolist() for key in SCORE_KEYS + MODE_KEYS}
        text = {key: decode_text(self._values(key)) for key in TEXT_BYTES}
        n = len(text["token"])
        keys = SCORE_KEYS + tuple(k for k in MODE_KEYS if any(not math.isnan(x) for x in cols[k]))
        return [{"token": text["token"][i], "scenario_type": text["scenario_type"][i],
                 **{k: cols[k][i] for k in keys}, "reason": text["reason"][i]} for i in range(n)]

    def results(self) -> tuple[list[dict], dict[str, float]]:
        """Per-scene rows and means over every process (the states are gathered once, here;
        under DDP every process must call it)."""
        with self.sync_context(should_sync=True, should_unsync=True):
            return self.rows(), {k: float(v) for k, v in self._means().items()}

    def write(self, directory: str | Path, extra: dict | None = None,
              on_this_rank: bool = True) -> tuple[Path, Path] | None:
        """``per_scene.csv`` (one row per token) and ``summary.json`` in ``directory``, atomically,
        where ``on_this_rank`` (every process calls it under DDP, see :meth:`results`)."""
        rows, summary = self.results()
        if not on_this_rank:
            return None
        return write_results(rows, {**summary, **(extra or {}), "scenes": len(rows)}, directory)


def write_results(rows: list[dict], summary: dict, directory: str | Path) -> tuple[Path, Path]:
    """Write per-scene rows as CSV and the summary (with :data:`SCORER_VERSION`) as JSON; neither file is
    ever half-written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = directory / "per_scene.csv", directory / "summary.json"
    fields = list(rows[0]) if rows else ["token", "scenario_type", *SCORE_KEYS, "reason"]

    with atomic_open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: (round(v, 6) if isinstance(v, float) and not math.isnan(v) else
                            ("" if isinstance(v, float) else v)) for k, v in r.items()})
    write_json(json_path, _finite({**summary, "scorer_version": SCORER_VERSION}), indent=2, sort_keys=True)
    return csv_path, json_path


def _finite(summary: dict) -> dict:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()}
