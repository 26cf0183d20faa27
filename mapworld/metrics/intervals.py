"""Bootstrap intervals over scenes: the statistics the leaderboard and the benchmarks quote.

Percentile intervals (Efron and Tibshirani 1993, ch. 13) of a mean, and of a mean paired difference over
the same scenes, with the two-sided bootstrap p-value of no difference.
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP = 10_000


def bootstrap_mean(values: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP) -> tuple[float, float]:
    """The 2.5 and 97.5 percentiles of the mean of ``values`` resampled with replacement ``n`` times."""
    index = rng.integers(0, len(values), (n, len(values)))
    means = values[index].mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def paired_bootstrap(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP) -> dict:
    """Mean of a - b over paired scenes, its 95 % bootstrap interval and the two-sided bootstrap
    p-value of no difference (twice the share of resampled means on the far side of 0)."""
    d = a - b
    index = rng.integers(0, len(d), (n, len(d)))
    means = d[index].mean(1)
    p = 2 * min((means <= 0).mean(), (means >= 0).mean())
    return {"mean_difference": float(d.mean()), "ci95": [float(np.percentile(means, 2.5)),
                                                         float(np.percentile(means, 97.5))],
            "p_value": float(min(1.0, p)), "scenes": int(len(d))}


def paired_bootstrap_over_seeds(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP) -> dict:
    """:func:`paired_bootstrap` of the seed-averaged difference when the seeds vary too: ``a`` (seeds_a,
    scenes) and ``b`` (seeds_b, scenes) hold per-scene scores of each training seed on the same scenes.
    Each resample draws each side's seeds and the scenes with replacement (a two-stage bootstrap,
    Davison and Hinkley 1997, section 3.8), so the interval carries the spread between training runs, which
    a scene-only bootstrap of seed means ignores."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scenes = a.shape[1]
    means = np.empty(n)
    for i in range(n):
        sa = rng.integers(0, len(a), len(a))
        sb = rng.integers(0, len(b), len(b))
        t = rng.integers(0, scenes, scenes)
        means[i] = a[sa][:, t].mean() - b[sb][:, t].mean()
    p = 2 * min((means <= 0).mean(), (means >= 0).mean())
    return {"mean_difference": float(a.mean() - b.mean()), "ci95": [float(np.percentile(means, 2.5)),
                                                                   float(np.percentile(means, 97.5))],
            "p_value": float(min(1.0, p)), "scenes": int(scenes), "seeds": [int(len(a)), int(len(b))]}
