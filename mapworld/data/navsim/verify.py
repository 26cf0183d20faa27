"""``mapworld data verify-navsim DIR``: what in a NAVSIM data root the official devkit would reject.

Each check follows a failure of the unmodified devkit (navsim v1.1 / v2.2 with nuplan-devkit, which
pin numpy 1.23; docs/navsim.md):

- a log pickle that names numpy 2's core (``numpy._core``) fails to load there
  (``navsim/common/dataloader.py`` ``filter_scenes``: ``No module named 'numpy._core'``);
- a map geometry that is invalid in its stored CRS or once reprojected to the ``meta`` table's
  ``projectedCoordSystem`` makes GEOS raise ``TopologyException`` in the scorer
  (``pdm_scorer._calculate_ttc``);
- a scene filter in which no scored token has the scored token of the same log 0.5 s earlier makes
  v2's one-stage scoring fail (``run_pdm_score_one_stage.py`` ``create_scene_aggregators``: ``No
  objects to concatenate``); a token without one gets EC = NaN, NAVSIM's own rule, and is listed.

Problems name the file and the object (layer and fid, token, pickle reference). Nothing is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from .logs import DataRoots, NavsimDataError, load_log, numpy_2_references, read_token_list
from .maps import MAP_LOCATIONS, NuPlanMap, _reproject

EC_GAP_S = 0.55  # run_pdm_score_one_stage.py infer_start_adjacent_mapping: time_gap_threshold


def pickle_problems(logs_root: Path) -> list[str]:
    """Every log pickle under ``logs_root`` (``<split>/<log>.pkl``) that references numpy 2 only."""
    problems = []
    for path in sorted(logs_root.glob("*/*.pkl")):
        refs = numpy_2_references(path.read_bytes())
        if refs:
            problems.append(f"{path}: references {refs[0]!r}, which numpy 1 (navsim pins 1.23) cannot import; "
                            "re-export it with mapworld data export-navsim")
    return problems


def map_problems(maps_root: Path) -> tuple[list[str], int]:
    """(problems, geometries checked): every geometry of every location's map.gpkg, valid as stored and
    once reprojected to its ``projectedCoordSystem`` (as ``GPKGMapsDB.load_vector_layer`` does)."""
    from pyogrio import list_layers, raw

    problems, checked = [], 0
    for location in MAP_LOCATIONS:
        try:
            nuplan_map = NuPlanMap(maps_root, location)
        except NavsimDataError:
            continue  # a root need not hold every location
        for name, _ in list_layers(str(nuplan_map.path)):
            if name == "meta":
                continue
            info, fids, wkb, _ = raw.read(str(nuplan_map.path), layer=name, return_fids=True, read_geometry=True)
            if wkb is None or not len(wkb):
                continue
            stored = shapely.from_wkb(wkb)
            projected = _reproject(stored, info["crs"], nuplan_map.crs) if info["crs"] else stored
            for which, geometry in (("as stored", stored), (f"in {nuplan_map.crs}", projected)):
                for i in np.flatnonzero(~shapely.is_valid(geometry)):
                    problems.append(f"{nuplan_map.path}: layer {name!r} fid {int(fids[i])} is invalid {which} "
                                    f"({shapely.is_valid_reason(geometry[i])})")
            checked += len(stored)
    return problems, checked


def scene_filter_problems(tokens_path: Path, logs_root: Path, roots: DataRoots) -> tuple[list[str], list[str]]:
    """(problems, tokens whose EC is NaN) of a scene filter against the logs under ``logs_root``."""
    log_names, tokens = read_token_list(tokens_path)
    wanted = None if log_names is None else set(log_names)
    where: dict[str, tuple[int, list[dict]]] = {}  # token -> (frame index, its log's frames)
    for path in sorted(logs_root.glob("*/*.pkl")):
        if wanted is not None and path.stem not in wanted:
            continue
        frames = load_log(path, roots, annotated=False)
        for j, frame in enumerate(frames):
            where[str(frame["token"])] = (j, frames)
    problems = [f"{tokens_path}: token {t!r} is in no log under {logs_root}" for t in tokens if t not in where]
    scored, nan_ec = set(tokens), []
    for t in tokens:
        if t not in where:
            continue
        j, frames = where[t]
        previous = frames[j - 1] if j else None
        adjacent = previous is not None and str(previous["token"]) in scored and \
            0 < (frames[j]["timestamp"] - previous["timestamp"]) * 1e-6 < EC_GAP_S
        if not adjacent:
            nan_ec.append(t)
    if tokens and len(nan_ec) == len(tokens):
        problems.append(f"{tokens_path}: no token has the token 0.5 s earlier in its log among the scored ones, so "
                        "navsim v2's one-stage scoring stops ('No objects to concatenate'); add each scene's "
                        "earlier frame to 'tokens' (as mapworld data export-navsim does)")
    return problems, nan_ec


def verify_root(root: str | Path, tokens: str | Path | None = None) -> dict:
    """Every check of the module docstring over a data root laid out as ``export-navsim`` writes it
    (``navsim_logs/<split>/``, ``maps/``, ``tokens.yaml``); ``ok`` is false if any problem was found."""
    root = Path(root)
    if not (root / "navsim_logs").is_dir():
        raise NavsimDataError(f"{root}: no navsim_logs folder (not a NAVSIM data root)")
    roots = DataRoots(root.resolve(), (root / "maps").resolve())
    problems = pickle_problems(root / "navsim_logs")
    geometry, checked = map_problems(root / "maps")
    problems += geometry
    tokens_path = Path(tokens) if tokens else root / "tokens.yaml"
    nan_ec: list[str] = []
    if tokens_path.is_file():
        found, nan_ec = scene_filter_problems(tokens_path, root / "navsim_logs", roots)
        problems += found
    return {"root": str(root), "ok": not problems, "problems": problems, "geometries_checked": checked,
            "scene_filter": str(tokens_path) if tokens_path.is_file() else None, "ec_nan_tokens": len(nan_ec)}
