"""The logged expert, the alternative futures and the scenario mix over 1 000 val samples."""

from collections import Counter

import numpy as np
import pytest

from mapworld.data.world import SCENARIO_TYPES
from mapworld.data.world.traffic import K_NOW
from mapworld.scoring import score_planners

pytestmark = [pytest.mark.xdist_group("val_corpus"), pytest.mark.slow]  # one worker computes the 1 000-sample corpus


def test_logged_expert_is_collision_free_drivable_and_comfortable(val_corpus):
    overlap = [c["index"] for c in val_corpus if c["logged"][0]]
    off = [c["index"] for c in val_corpus if not c["logged"][1]]
    rough = [c["index"] for c in val_corpus if not c["logged"][2]]
    assert len(val_corpus) == 1000
    assert overlap == [], f"logged expert overlaps an agent in val samples {overlap[:10]}"
    assert off == [], f"logged expert leaves the drivable area in val samples {off[:10]}"
    assert rough == [], f"logged expert breaks NAVSIM comfort bounds in val samples {rough[:10]}"


def test_alternative_futures_pass_the_same_checks(val_corpus):
    bad = [(c["index"], k) for c in val_corpus for k, (hit, drivable, comfy) in enumerate(c["alts"])
           if hit or not drivable or not comfy]
    assert all(len(c["alts"]) == 6 for c in val_corpus)
    assert bad == [], f"alternative futures failing checks: {bad[:10]}"


def test_alternative_futures_differ_from_the_logged_one(val_corpus):
    spread = np.array([c["alt_spread_4s"] for c in val_corpus])
    frac = float((spread >= 3.0).mean())
    assert frac >= 0.30, f"only {frac:.1%} of val scenes have an alternative >= 3 m from the logged one at 4 s"


def test_alternatives_share_the_observed_history_exactly(tiny_world):
    for index in range(12):
        plan, sim, roll, agents, ego, _ = tiny_world.draw("val", index)
        alts = tiny_world.alternatives("val", index, plan, sim, roll, agents, ego)
        for a in alts:
            assert np.array_equal(a[: K_NOW + 1], ego[: K_NOW + 1]), f"val[{index}]: alternative changes the past"


def test_scenario_mix(val_corpus):
    counts = Counter(c["scenario_type"] for c in val_corpus)
    n = len(val_corpus)
    for t in SCENARIO_TYPES:
        assert counts[t] / n >= 0.05, f"{t}: {counts[t] / n:.1%} of samples, expected >= 5%"
    with_event = [c for c in val_corpus if any(c["events"].values())]
    assert len(with_event) / n >= 0.40, f"only {len(with_event) / n:.1%} of samples have a turn, stop/start or lane change"


@pytest.mark.parametrize("scenario, event", [("intersection_turn", "turn"), ("lane_change", "lane_change"),
                                              ("overtake_static", "lane_change"), ("stop_and_go", "stop_start"),
                                              ("red_light", "stop_start")])
def test_scenarios_contain_their_event(val_corpus, scenario, event):
    of_type = [c for c in val_corpus if c["scenario_type"] == scenario]
    frac = np.mean([c["events"][event] for c in of_type])
    assert frac >= 0.6, f"{scenario}: only {frac:.0%} of samples contain a {event}"


def test_reference_planners_separate():
    """PDMS v1 on the first 100 val samples: the logged expert high, constant velocity low (on NAVSIM's
    navtest 0.94 and 0.21; here about 0.96 and 0.51, docs/world.md)."""
    scores = score_planners(["human", "constant_velocity"], "val", 100, workers=2)
    human, cv = scores["human"], scores["constant_velocity"]
    assert human["pdms"] >= 0.90 and human["v1_dac"] >= 0.97 and human["v1_ttc"] >= 0.93, human
    assert cv["pdms"] <= 0.62, cv
