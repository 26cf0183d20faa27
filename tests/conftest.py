import multiprocessing as mp
import os
import shutil
import sys

import numpy as np
import pytest
import torch
from filelock import FileLock

sys.path.insert(0, os.path.dirname(__file__))

if os.environ.get("PYTEST_XDIST_WORKER"):
    # pytest-xdist runs one worker per core (pyproject's addopts): one intra-op thread each, and the
    # processes a test starts inherit it, so the workers do not oversubscribe the cores
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)

import helpers  # noqa: E402

from mapworld.data.world import EmbeddedWorld, WorldConfig  # noqa: E402
from mapworld.data.world.report import sample_events  # noqa: E402

CORPUS_SIZE = 1000


def pytest_collection_modifyitems(items):
    """The longest tests (marked ``slow``) first, so that pytest-xdist's workers end together instead of
    one of them starting a minutes-long test when the other has nothing left."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def _summarise(index: int) -> dict:
    world = _summarise.world
    s = world.sample("val", index)
    sc = s["scene"]
    past, fut = sc["ego_past"], sc["expert_future"]
    alts = sc["alt_futures"]
    return {
        "index": index,
        "scenario_type": s["meta"]["scenario_type"],
        "logged": (helpers.overlaps_any_agent(fut, sc), helpers.corners_drivable(fut, sc),
                   helpers.comfortable(past, fut)),
        "alts": [(helpers.overlaps_any_agent(a, sc), helpers.corners_drivable(a, sc), helpers.comfortable(past, a))
                 for a in alts],
        "alt_spread_4s": float(max(np.hypot(*(a[40, :2] - fut[40, :2])) for a in alts)),
        "events": sample_events(s["scene"]),
        "speed": float(s["features"]["ego_status"][4]),
    }


def _init():
    _summarise.world = EmbeddedWorld(WorldConfig(), "tiny")


@pytest.fixture(scope="session")
def val_corpus():
    """Summaries of the first 1 000 val samples, computed from the samples' own arrays."""
    with mp.get_context("fork").Pool(2, initializer=_init) as pool:
        return pool.map(_summarise, range(CORPUS_SIZE), chunksize=25)


@pytest.fixture(scope="session")
def tiny_world():
    return EmbeddedWorld(WorldConfig(train_size=64, val_size=32, test_size=16, ood_size=16), "tiny")


@pytest.fixture(scope="session", autouse=True)
def data_cache(tmp_path_factory):
    """The data cache directory of the whole session (never the user's ~/.cache), holding the anchor
    files of configs/data/world_tiny.yaml's training split (DiffusionDrive's, WoTE's with its anchor
    scores), built by the real commands."""
    from mapworld.cli import main

    root = tmp_path_factory.mktemp("mapworld_cache")
    previous = os.environ.get("MAPWORLD_CACHE")
    # built once per run: under pytest-xdist the first worker builds the files in the run's shared
    # temporary folder and every worker copies them into a cache of its own
    run_temp = tmp_path_factory.getbasetemp()
    shared = (run_temp.parent if os.environ.get("PYTEST_XDIST_WORKER") else run_temp) / "shared_anchor_files"
    with FileLock(str(shared) + ".lock"):
        if not (shared / "complete").is_file():
            os.environ["MAPWORLD_CACHE"] = str(shared)
            tiny = os.path.join(os.path.dirname(__file__), "..", "configs", "data", "world_tiny.yaml")
            main(["anchors", "--k", "20", "--dims", "xy", "--data", tiny, "--workers", "1"])
            main(["anchors", "--k", "64", "--dims", "xyh", "--data", tiny, "--workers", "1"])
            main(["anchor-scores", "--k", "64", "--data", tiny, "--workers", "2"])
            (shared / "complete").touch()
    shutil.copytree(shared, root, dirs_exist_ok=True, ignore=shutil.ignore_patterns("complete"))
    os.environ["MAPWORLD_CACHE"] = str(root)
    yield root
    if previous is None:
        os.environ.pop("MAPWORLD_CACHE", None)
    else:
        os.environ["MAPWORLD_CACHE"] = previous
