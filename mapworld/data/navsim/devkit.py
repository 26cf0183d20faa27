"""The cross-check against the official NAVSIM scorer: the same tokens and plans scored by navsim
v1.1 and v2.2 (run unmodified in the user's devkit environment) and by mapworld's suite through
:class:`~mapworld.data.navsim.source.NavsimSource`, agreement per token and per sub-score.

The devkit side runs navsim's own scripts: ``run_metric_caching.py``, then ``run_pdm_score.py``
(v1.1) or ``run_pdm_score_one_stage.py`` (v2.2) with :mod:`devkit_agent`'s agent playing back the
plans. The checkouts are verified against the pins the agreement was measured with (git blob
hashes of the scorer's files), the environment against the versions that import on Python 3.11.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

PINS = {
    "navsim_v1": ("navsim v1.1", "0811876c", {
        "navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py": "4d4cf9e2f3672599d9e14f9a5ee43d954bb1cad6",
        "navsim/evaluate/pdm_score.py": "95143430e46c34b9ebabf5242adf5f055a13d485",
        "navsim/planning/simulation/planner/pdm_planner/scoring/pdm_comfort_metrics.py":
            "18a7eb256c772c1aeec8c3ef0e643d6e05807b7d"}),
    "navsim_v2": ("navsim v2.2", "0a380a90", {
        "navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py": "5ce7408180bce59ec21ba4cf4d0255b9145abb2d",
        "navsim/evaluate/pdm_score.py": "51ce6f73e9d3fb21ee76e70821a712374a06f436",
        "navsim/planning/simulation/planner/pdm_planner/scoring/pdm_comfort_metrics.py":
            "082e43746d697fce3bed5f2565a6d827e954169f"}),
    "nuplan": ("nuplan-devkit", "e9241677", {
        "nuplan/common/actor_state/ego_state.py": "e8d6c32f9ff4e35ed9c1ab4d36fff472ffdbe886",
        "nuplan/common/maps/nuplan_map/nuplan_map.py": "9ffea89d90090e898382dcd0af4573334f462db8"}),
}
# what the environment must import (hydra-core 1.2.0 fails on Python 3.11; opencv-python 4.9.0.80
# declares numpy >= 1.23.5 there; a torchvision that does not match torch breaks pytorch_lightning)
ENVIRONMENT = {"numpy": "1.23.", "hydra": "1.3.2"}
PROPOSALS = ("human", "constant_velocity", "lateral_shift", "stop")
V1_COLUMNS = {"v1_nc": "no_at_fault_collisions", "v1_dac": "drivable_area_compliance", "v1_ep": "ego_progress",
              "v1_ttc": "time_to_collision_within_bound", "v1_c": "comfort", "pdms": "score"}
V2_COLUMNS = {"v2_nc": "no_at_fault_collisions", "v2_dac": "drivable_area_compliance",
              "v2_ddc": "driving_direction_compliance", "v2_tlc": "traffic_light_compliance", "v2_ep": "ego_progress",
              "v2_ttc": "time_to_collision_within_bound", "v2_lk": "lane_keeping", "v2_hc": "history_comfort",
              "v2_ec": "two_frame_extended_comfort", "epdms": "score"}
TOLERANCE = 0.01


class DevkitError(RuntimeError):
    """The devkit installation or its run cannot give a comparable score."""


def git_blob_sha(path: Path) -> str:
    """The git object id of a file's content (``git hash-object``)."""
    data = Path(path).read_bytes()
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def check_checkout(kind: str, directory: str | Path) -> Path:
    """``directory`` as a checkout of the pinned ``kind`` (a key of :data:`PINS`), else :class:`DevkitError`."""
    name, commit, files = PINS[kind]
    root = Path(directory)
    for rel, sha in files.items():
        path = root / rel
        if not path.is_file():
            raise DevkitError(f"--{kind.replace('_', '-')} {root}: {rel} not found; expected a checkout of {name} "
                              f"(commit {commit})")
        if git_blob_sha(path) != sha:
            raise DevkitError(f"--{kind.replace('_', '-')} {root}: {rel} is not {name}'s (commit {commit}); the "
                              "cross-check is validated against that commit only (docs/navsim.md)")
    return root


def check_environment(python: str) -> dict:
    """The versions the devkit interpreter imports, refused unless they match :data:`ENVIRONMENT`."""
    probe = "import json, numpy, hydra, shapely, cv2; print(json.dumps({'numpy': numpy.__version__, " \
            "'hydra': hydra.__version__, 'shapely': shapely.__version__, 'opencv': cv2.__version__}))"
    try:
        out = subprocess.run([python, "-c", probe], capture_output=True, text=True, timeout=300)
    except OSError as err:
        raise DevkitError(f"--python {python}: cannot run ({err})") from None
    if out.returncode:
        raise DevkitError(f"--python {python}: numpy, hydra-core, shapely and opencv-python must import: "
                          f"{out.stderr.strip().splitlines()[-1] if out.stderr.strip() else 'failed'}")
    found = json.loads(out.stdout.strip().splitlines()[-1])
    for package, prefix in ENVIRONMENT.items():
        if not found[package].startswith(prefix):
            raise DevkitError(f"--python {python}: {package} {found[package]}, the devkit pins {prefix}x "
                              f"(numpy 1.23 for navsim and nuplan; hydra-core 1.3.2 on Python 3.11)")
    return found


def proposals_of(sample: dict) -> dict[str, np.ndarray]:
    """The plans (8, 3) compared, in the token's ego frame: the logged human; constant velocity as
    navsim's ``ConstantVelocityAgent`` (speed = |ego velocity|, straight ahead); the human shifted
    to the left by 1.5 m, ramped in over 2 s; a stop at the current pose."""
    human = np.asarray(sample["targets"]["trajectory"], np.float64)
    t = 0.5 * np.arange(1, 9)
    speed = float(np.hypot(*np.asarray(sample["features"]["ego_status"])[4:6]))
    cv = np.stack([t * speed, np.zeros(8), np.zeros(8)], -1)
    shifted = human.copy()
    shifted[:, 1] += 1.5 * np.minimum(t / 2.0, 1.0)
    return {"human": human, "constant_velocity": cv, "lateral_shift": shifted, "stop": np.zeros((8, 3))}


def our_scores(root: Path, split: str, tokens_yaml: Path, batch_size: int = 32) -> tuple[dict, dict]:
    """Our suite's per-token scores {proposal: {token: {key: value}}} of every token of ``tokens_yaml``
    and the plans {token: {proposal: (8, 3)}}; EC pairs a token with its earlier frame's plan."""
    from ...metrics.scorer import SCORE_KEYS, score_plans
    from ..contract import collate
    from .source import NavsimSource

    source = NavsimSource({split: {"logs": split, "tokens": str(tokens_yaml)}}, profile="tiny",
                          sensors=False, data_root=str(root), maps_root=str(root / "maps"))
    dataset = source.dataset(split)
    refs = source.scenes(split)
    index = {(r.log, r.current): i for i, r in enumerate(refs)}
    plans = {}
    for i in range(len(refs)):
        plans[refs[i].token] = proposals_of(dataset.sample(i))
    out: dict[str, dict] = {p: {} for p in PROPOSALS}
    for start in range(0, len(refs), batch_size):
        ids = range(start, min(start + batch_size, len(refs)))
        batch = collate([dataset[i] for i in ids])
        earlier = [index.get((refs[i].log, refs[i].current - 1), i) for i in ids]  # unpaired: EC is NaN anyway
        for name in PROPOSALS:
            plan = torch.as_tensor(np.stack([plans[refs[i].token][name] for i in ids]))
            prev = torch.as_tensor(np.stack([plans[refs[j].token][name] for j in earlier]))
            r = score_plans(plan, batch["scene"], prev_plan=prev, prev_state=batch["features"]["prev"]["ego_state"])
            for row, i in enumerate(ids):
                out[name][refs[i].token] = {k: float(r[k][row]) for k in SCORE_KEYS}
    return out, plans


def world_scores(seed: int, split: str, tokens: list[str], plans: dict, earlier: dict[str, str],
                 batch_size: int = 32) -> dict:
    """The same plans scored on the embedded world's own samples (``WorldSource``'s scene, not the export
    read back): {proposal: {token: {key: value}}} for the world samples 0 .. of ``split`` (seed ``seed``,
    as ``mapworld data export-navsim --seed`` drew them), the export's ``tokens`` in order; each sample's
    expert future must equal the export's read back (within 0.01 m)."""
    from ...metrics.scorer import SCORE_KEYS, score_plans
    from ..contract import collate, to_torch
    from ..world import EmbeddedWorld, WorldConfig

    world = EmbeddedWorld(WorldConfig(seed=seed), "tiny")
    out: dict[str, dict] = {p: {} for p in PROPOSALS}
    for start in range(0, len(tokens), batch_size):
        ids = range(start, min(start + batch_size, len(tokens)))
        samples = [world.sample(split, i) for i in ids]
        for i, s in zip(ids, samples, strict=True):  # tokens change with the world version, the scenes need not
            gap = float(np.abs(np.asarray(s["targets"]["trajectory"], np.float64) - plans[tokens[i]]["human"]).max())
            if gap > 0.01:
                raise DevkitError(f"world sample {split} {i} (seed {seed}) is not the export's token {tokens[i]} (their "
                                  f"expert futures differ by {gap:.2f}): --world-seed is not the export's --seed")
        batch = collate([to_torch({k: s[k] for k in ("features", "scene")}) for s in samples])
        for name in PROPOSALS:
            plan = torch.as_tensor(np.stack([plans[tokens[i]][name] for i in ids]))
            prev = torch.as_tensor(np.stack([plans[earlier[tokens[i]]][name] for i in ids]))
            r = score_plans(plan, batch["scene"], prev_plan=prev, prev_state=batch["features"]["prev"]["ego_state"])
            for row, i in enumerate(ids):
                out[name][tokens[i]] = {k: float(r[k][row]) for k in SCORE_KEYS}
    return out


def _write_configs(work: Path, tokens_yaml: Path, split: str, proposals_npz: Path) -> None:
    split_dir, agent_dir = work / "config" / "train_test_split", work / "config" / "agent"
    split_dir.mkdir(parents=True, exist_ok=True)
    agent_dir.mkdir(parents=True, exist_ok=True)
    body = [line for line in tokens_yaml.read_text().splitlines() if not line.startswith("#")]
    (split_dir / "mapworld_export.yaml").write_text(f"data_split: {split}\nscene_filter:\n"
                                                     + "\n".join("  " + line for line in body) + "\n")
    (agent_dir / "mapworld_proposals.yaml").write_text(
        f"_target_: devkit_agent.ProposalAgent\n_convert_: 'all'\nproposals: {proposals_npz}\nproposal: human\n")
    (work / "agent").mkdir(exist_ok=True)
    shutil.copy(Path(__file__).with_name("devkit_agent.py"), work / "agent" / "devkit_agent.py")


def _run(cmd: list[str], env: dict, log: Path, what: str) -> None:
    with open(log, "w") as f:
        done = subprocess.run(cmd, env=env, stdout=f, stderr=subprocess.STDOUT)
    if done.returncode:
        tail = log.read_text().strip().splitlines()[-5:]
        raise DevkitError(f"{what} failed (rc {done.returncode}, log {log}):\n" + "\n".join(tail))


def official_scores(version: int, python: str, navsim: Path, nuplan: Path, root: Path, split: str, work: Path,
                    echo=print) -> dict:
    """navsim's per-token scores {proposal: {token: {column: value}}} from its own scripts."""
    exp = work / f"v{version}"
    exp.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OPENSCENE_DATA_ROOT": str(root), "NUPLAN_MAPS_ROOT": str(root / "maps"),
           "NUPLAN_MAP_VERSION": "nuplan-maps-v1.0", "NAVSIM_EXP_ROOT": str(exp), "NAVSIM_DEVKIT_ROOT": str(navsim),
           "PYTHONPATH": os.pathsep.join([str(work / "agent"), str(navsim), str(nuplan)])}
    scripts = navsim / "navsim" / "planning" / "script"
    common = ["train_test_split=mapworld_export", "worker=sequential",
              f"hydra.searchpath=[pkg://navsim.planning.script.config.common,file://{work / 'config'}]"]
    if not (exp / "metric_cache").is_dir():
        echo(f"v{version}: metric caching")
        _run([python, str(scripts / "run_metric_caching.py"), *common], env, exp / "metric_caching.log",
             f"navsim v{version} metric caching")
    score_script = scripts / ("run_pdm_score.py" if version == 1 else "run_pdm_score_one_stage.py")
    out = {}
    for name in PROPOSALS:
        target = exp / name
        if not list(target.glob("*/*.csv")):
            echo(f"v{version}: scoring {name}")
            _run([python, str(score_script), *common, "agent=mapworld_proposals", f"agent.proposal={name}",
                  f"experiment_name={name}"], env, exp / f"score_{name}.log", f"navsim v{version} scoring {name}")
        [table] = sorted(target.glob("*/*.csv"))[-1:]
        with open(table) as f:
            out[name] = {row["token"]: row for row in csv.DictReader(f) if row["token"] != "average_all_frames"}
    return out


def compare_transfuser_targets(python: str, navsim: str, nuplan: str, data_root: str, maps_root: str, split: str,
                               work: str, n: int | None = None, tokens: str | None = None) -> dict:
    """TransFuser's targets (paper profile) built by our NAVSIM source and by navsim v2.2's own
    ``TransfuserTargetBuilder`` on the same scenes: pixel-exact BEV semantic maps, agent states, trajectory."""
    from .source import NavsimSource

    navsim, nuplan = check_checkout("navsim_v2", navsim).resolve(), check_checkout("nuplan", nuplan).resolve()
    check_environment(python)
    work = Path(work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    split_spec = {"logs": split, "tokens": tokens} if tokens else {"logs": split}
    sensors = (Path(data_root) / "sensor_blobs" / split).is_dir()
    source = NavsimSource({split: split_spec}, profile="paper", sensors=sensors, data_root=data_root,
                          maps_root=maps_root)
    dataset = source.dataset(split)
    count = len(dataset) if n is None else min(n, len(dataset))
    ours = [dataset.sample(i) for i in range(count)]
    (work / "target_tokens.txt").write_text("\n".join(s["meta"]["token"] for s in ours) + "\n")
    shutil.copy(Path(__file__).with_name("devkit_agent.py"), work / "devkit_agent.py")
    env = {**os.environ, "OPENSCENE_DATA_ROOT": str(Path(data_root).resolve()),
           "NUPLAN_MAPS_ROOT": str(Path(maps_root).resolve()), "NUPLAN_MAP_VERSION": "nuplan-maps-v1.0",
           "PYTHONPATH": os.pathsep.join([str(navsim), str(nuplan)])}
    _run([python, str(work / "devkit_agent.py"), "targets", str(Path(data_root).resolve()), split,
          str(work / "target_tokens.txt"), str(work / "navsim_targets.npz"), "1" if sensors else "0"], env,
         work / "targets.log", "navsim TransfuserTargetBuilder")
    theirs = np.load(work / "navsim_targets.npz")
    bev = np.array([(s["targets"]["bev_semantic"] != theirs["bev_semantic_map"][i].astype(np.int64)).sum()
                    for i, s in enumerate(ours)])
    labels = np.array([(s["targets"]["agent_labels"] == theirs["agent_labels"][i]).all() for i, s in enumerate(ours)])
    states = max(float(np.abs(s["targets"]["agent_states"] - theirs["agent_states"][i]).max()) for i, s in enumerate(ours))
    trajectory = max(float(np.abs(s["targets"]["trajectory"] - theirs["trajectory"][i]).max()) for i, s in enumerate(ours))
    result = {"scenes": count, "bev_semantic_exact_scenes": int((bev == 0).sum()),
              "bev_semantic_pixels_differing": int(bev.sum()), "agent_labels_equal_scenes": int(labels.sum()),
              "agent_states_max_abs": states, "trajectory_max_abs": trajectory, "sensors": sensors}
    if sensors:  # TransfuserFeatureBuilder: camera_feature, lidar_feature, status_feature
        for ours_key, theirs_key in (("camera", "camera_feature"), ("lidar", "lidar_feature"),
                                     ("ego_status", "status_feature")):
            result[f"{ours_key}_max_abs"] = max(float(np.abs(np.asarray(s["features"][ours_key]) - theirs[theirs_key][i]).max())
                                                for i, s in enumerate(ours))
    return result


def _value(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def agreement(ours: dict, official: dict, columns: dict[str, str], tokens: list[str]) -> dict:
    """Per sub-score: the share of tokens within :data:`TOLERANCE` (NaN on both sides agrees), the
    largest difference and both averages (NaN skipped, as navsim's average row)."""
    result = {}
    for key, column in columns.items():
        a = np.array([ours[t][key] for t in tokens])
        b = np.array([_value(official[t].get(column)) for t in tokens])
        same = (np.abs(a - b) <= TOLERANCE) | (np.isnan(a) & np.isnan(b))
        diff = np.where(np.isnan(a) | np.isnan(b), np.where(np.isnan(a) & np.isnan(b), 0.0, 1.0), np.abs(a - b))
        result[key] = {"within_0p01": float(same.mean()), "max_abs": float(diff.max()),
                       "ours": float(np.nanmean(a)) if np.isfinite(a).any() else math.nan,
                       "official": float(np.nanmean(b)) if np.isfinite(b).any() else math.nan}
    return result


def cross_check(root: str, python: str, navsim_v1: str, navsim_v2: str, nuplan: str, work: str,
                split: str = "val", echo=print, world_seed: int | None = None) -> dict:
    """Score every token of an export (``mapworld data export-navsim``) with navsim v1.1, v2.2 and our
    suite; compares the tokens whose earlier frame is scored too (the exported world scenes). With
    ``world_seed`` (the export's ``--seed``) also our suite on the world's own samples against the export
    read back (``world_vs_navsim``: the share of PDMS / EPDMS within 0.01 per proposal)."""
    root, work = Path(root).resolve(), Path(work).resolve()
    tokens_yaml = root / "tokens.yaml"
    if not tokens_yaml.is_file():
        raise DevkitError(f"--root {root}: no tokens.yaml (write one with mapworld data export-navsim)")
    checkouts = {k: check_checkout(k, d) for k, d in (("navsim_v1", navsim_v1), ("navsim_v2", navsim_v2),
                                                      ("nuplan", nuplan))}
    environment = check_environment(python)
    work.mkdir(parents=True, exist_ok=True)
    echo("mapworld: scoring the export")
    ours, plans = our_scores(root, split, tokens_yaml)
    tokens = list(plans)
    npz = work / "proposals.npz"
    np.savez(npz, tokens=np.array(tokens), **{p: np.stack([plans[t][p] for t in tokens]) for p in PROPOSALS})
    _write_configs(work, tokens_yaml, split, npz)
    official = {1: official_scores(1, python, checkouts["navsim_v1"].resolve(), checkouts["nuplan"].resolve(), root,
                                   split, work, echo),
                2: official_scores(2, python, checkouts["navsim_v2"].resolve(), checkouts["nuplan"].resolve(), root,
                                   split, work, echo)}
    paired = [t for t in tokens if not math.isnan(ours["human"][t]["v2_ec"])]
    missing = [t for v in (1, 2) for p in PROPOSALS for t in paired if t not in official[v][p]]
    if missing:
        raise DevkitError(f"navsim gave no score for token {missing[0]} ({len(missing)} (token, proposal) pairs)")
    result = {"n": len(paired), "root": str(root), "environment": environment, "proposals": {}}
    rows = []
    for name in PROPOSALS:
        v1 = agreement(ours[name], official[1][name], V1_COLUMNS, paired)
        v2 = agreement(ours[name], official[2][name], V2_COLUMNS, paired)
        result["proposals"][name] = {
            "v1_within_0p01": v1["pdms"]["within_0p01"], "v2_within_0p01": v2["epdms"]["within_0p01"],
            "v1_max_abs": v1["pdms"]["max_abs"], "v2_max_abs": v2["epdms"]["max_abs"],
            "v1_ours": v1["pdms"]["ours"], "v1_official": v1["pdms"]["official"],
            "v2_ours": v2["epdms"]["ours"], "v2_official": v2["epdms"]["official"],
            "sub_scores": {**v1, **v2}}
        for t in paired:
            row = {"proposal": name, "token": t}
            for version, columns in ((1, V1_COLUMNS), (2, V2_COLUMNS)):
                for key, column in columns.items():
                    row[f"{key}_ours"] = ours[name][t][key]
                    row[f"{key}_official"] = _value(official[version][name][t].get(column))
            rows.append(row)
    with open(work / "per_token.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    result["per_token"] = str(work / "per_token.csv")
    if world_seed is not None:
        echo("mapworld: scoring the world's own samples")
        index = {t: i for i, t in enumerate(tokens)}
        earlier = {}
        for t in paired:  # the filter lists the world samples, then each one's earlier frame in the same order
            earlier[t] = tokens[index[t] + len(paired)]
        world = world_scores(world_seed, split, paired, plans, earlier)
        result["world_vs_navsim"] = {
            name: {key: float(np.mean([abs(world[name][t][key] - ours[name][t][key]) <= TOLERANCE for t in paired]))
                   for key in ("pdms", "epdms")} for name in PROPOSALS}
    for name, r in result["proposals"].items():
        echo(f"{name}: " + ", ".join(f"{k} {v['within_0p01']:.3f}" for k, v in r["sub_scores"].items()))
    sys.stdout.flush()
    return result
