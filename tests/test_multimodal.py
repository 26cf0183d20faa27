"""Multi-modal metrics against the true distribution of futures: known answers and DDP-safe states."""

import math

import pytest
import torch

from mapworld.metrics.multimodal import MultiModalMetrics, scene_metrics, true_futures


def _line(lateral: float, speed: float = 10.0) -> torch.Tensor:
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    return torch.stack([speed * t, torch.full_like(t, lateral), torch.zeros_like(t)], -1)


def test_modes_covering_every_true_future():
    futures = torch.stack([_line(0.0), _line(3.5), _line(-3.5)])[None]  # logged + 2 alternatives
    modes = torch.stack([_line(0.0), _line(3.5), _line(-3.5)])[None]
    probs = torch.tensor([[0.5, 0.25, 0.25]], dtype=torch.float64)
    v = scene_metrics(modes, futures, probs)
    assert v["mm_coverage"].item() == 1.0 and v["mm_min_ade_true"].item() == pytest.approx(0.0)
    assert v["mm_nll"].item() == pytest.approx(-(math.log(0.5) + 2 * math.log(0.25)) / 3)
    # Brier per true future: (1 - p_hit)^2 + sum of the other p^2
    brier = ((0.5**2 + 0.25**2 + 0.25**2) + (0.5**2 + 0.75**2 + 0.25**2) * 2) / 3
    assert v["mm_brier"].item() == pytest.approx(brier)
    assert v["mm_diversity"].item() == pytest.approx((3.5 + 3.5 + 7.0) / 3)
    assert v["mm_collapse"].item() == 0.0


def test_collapsed_modes_miss_the_alternatives():
    futures = torch.stack([_line(0.0), _line(3.5), _line(-3.5)])[None]
    modes = torch.stack([_line(0.0), _line(0.3), _line(-0.3)])[None]
    v = scene_metrics(modes, futures)
    assert v["mm_coverage"].item() == pytest.approx(1 / 3) and v["mm_collapse"].item() == 1.0
    assert v["mm_min_ade_true"].item() == pytest.approx(2 * 3.2 / 3)
    assert v["mm_nll"].item() == pytest.approx(math.log(3))


def test_metric_states_merge_like_ddp():
    trajectory = torch.stack([_line(0.0), _line(1.0)])
    alternatives = torch.stack([torch.stack([_line(2.0), _line(-2.0)]), torch.stack([_line(4.0), _line(1.0)])])
    modes = torch.stack([torch.stack([_line(0.0), _line(2.0)]), torch.stack([_line(1.0), _line(1.5)])])
    whole, a, b = MultiModalMetrics(), MultiModalMetrics(), MultiModalMetrics()
    whole.update(modes, trajectory, alternatives)
    a.update(modes[:1], trajectory[:1], alternatives[:1])
    b.update(modes[1:], trajectory[1:], alternatives[1:])
    a.merge_state(b)
    for key, value in whole.compute().items():
        assert torch.allclose(value, a.compute()[key]), key
    assert true_futures(trajectory, alternatives).shape == (2, 3, 8, 3)
