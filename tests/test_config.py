"""Bad configuration fails at construction with a message naming the field and the allowed range."""

import pytest

from mapworld.core.profiles import get_profile
from mapworld.data.datamodule import DrivingDataModule, WorldSource
from mapworld.data.world import EmbeddedWorld, WorldConfig, WorldStats


@pytest.mark.parametrize("kwargs, field", [
    ({"train_size": -1}, "train_size"),
    ({"val_size": 2.5}, "val_size"),
    ({"seed": -3}, "seed"),
    ({"k_gt": 0}, "k_gt"),
    ({"future_bev_horizons": (2.2,)}, "future_bev_horizons"),
    ({"future_bev_horizons": (6.0,)}, "future_bev_horizons"),
    ({"max_agents": 2}, "max_agents"),
    ({"scenario_weights": {"roundabout": 1.0}}, "roundabout"),
    ({"scenario_weights": {"cruise": -1.0}}, "scenario_weights"),
    ({"stats": WorldStats(lanes_per_direction=(0, 0, 0, 0))}, "stats.lanes_per_direction"),
    ({"stats": {"lanes_per_direction": (1, 1, 1)}}, "stats.lanes_per_direction"),
    ({"stats": WorldStats(lane_width=(2.0, 3.0))}, "stats.lane_width"),
    ({"ood_stats": WorldStats(speed_limit=(20.0, 10.0))}, "ood_stats.speed_limit"),
])
def test_invalid_world_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        WorldConfig(**kwargs)


def test_unknown_scenario_lists_the_allowed_types():
    with pytest.raises(ValueError, match="allowed: intersection_turn"):
        WorldConfig(scenario_weights={"roundabout": 1.0})


def test_unknown_profile_and_split():
    with pytest.raises(ValueError, match="profile='huge'"):
        get_profile("huge")
    with pytest.raises(ValueError, match="profile='huge'"):
        WorldSource(profile="huge")
    world = EmbeddedWorld(WorldConfig(val_size=3), "tiny")
    with pytest.raises(ValueError, match="split='dev'"):
        world.sample("dev", 0)
    with pytest.raises(IndexError, match="size 3"):
        world.sample("val", 3)


def test_data_module_rejects_bad_loader_settings():
    with pytest.raises(ValueError, match="batch_size"):
        DrivingDataModule(batch_size=0)
    with pytest.raises(ValueError, match="num_workers"):
        DrivingDataModule(num_workers=-1)


def test_scenario_weights_restrict_the_mix():
    world = EmbeddedWorld(WorldConfig(scenario_weights={"curve": 1.0}, val_size=5), "tiny")
    assert {world.sample("val", i)["meta"]["scenario_type"] for i in range(5)} == {"curve"}
