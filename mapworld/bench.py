"""Benchmarks (not tests): throughput numbers, the last printed line is a JSON object."""

from __future__ import annotations

import json
import statistics
import time

import numpy as np
import torch

from .data.world import EmbeddedWorld, WorldConfig


def _rate(world: EmbeddedWorld, split: str, start: int, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(start, start + n):
        world.sample(split, i)
    return n / (time.perf_counter() - t0)


def bench_data(profile: str = "default", n: int = 200, runs: int = 3, seed: int = 0, sensors: bool = True) -> dict:
    """Samples per second on one core: training samples and evaluation samples (with K_gt and prev).

    Each run draws fresh indices (no run reuses another's samples); the result is the median.
    """
    torch.set_num_threads(1)  # OpenCV runs on one thread already (mapworld.data.world.raster)
    world = EmbeddedWorld(WorldConfig(seed=seed), profile, sensors=sensors)
    world.sample("train", 0)  # imports and caches warm
    train = [_rate(world, "train", 1 + r * n, n) for r in range(runs)]
    n_eval = max(n // 4, 1)
    evals = [_rate(world, "val", r * n_eval, n_eval) for r in range(runs)]
    return {
        "benchmark": "data",
        "profile": profile,
        "sensors": sensors,
        "threads": 1,
        "samples_per_s": round(statistics.median(train), 2),
        "eval_samples_per_s": round(statistics.median(evals), 2),
        "train_runs": [round(x, 2) for x in train],
        "eval_runs": [round(x, 2) for x in evals],
        "samples_per_run": n,
        "eval_samples_per_run": n_eval,
    }


def print_result(result: dict) -> None:
    for k, v in result.items():
        print(f"{k}: {v}")
    print(json.dumps(result))


def bench_cache(directory: str, n: int = 1000, runs: int = 3) -> dict:
    """Samples per second read from a feature cache on one core (shards opened and verified first)."""
    from .data.cache import CachedDataset, CacheSpec, read_index
    from .data.contract import Dims
    from .data.profiles import get_profile

    torch.set_num_threads(1)
    index = read_index(directory)
    spec = CacheSpec(**{**index["spec"], "groups": tuple(index["spec"]["groups"])})
    dataset = CachedDataset(directory, spec, Dims.of(get_profile(spec.profile)))
    n = min(n, len(dataset))
    order = np.random.default_rng(0).permutation(len(dataset))
    dataset.open_shards()  # checksums once, as a training run's first epoch does
    rates = []
    for r in range(runs):
        idx = np.roll(order, r * 7)[:n]
        t0 = time.perf_counter()
        for i in idx:
            dataset[int(i)]
        rates.append(n / (time.perf_counter() - t0))
    return {"benchmark": "cache", "cache": str(directory), "profile": spec.profile, "threads": 1,
            "cache_samples_per_s": round(statistics.median(rates), 1), "runs": [round(x, 1) for x in rates],
            "samples_per_run": n}
