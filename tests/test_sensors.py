"""Sensor geometry (LiDAR cells, camera pixels, light colours), determinism, profiles, bad input."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from helpers import digest

from mapworld.core.profiles import CameraConfig, LidarConfig, SensorProfile, get_profile
from mapworld.core.targets import lidar_histogram
from mapworld.data.contract import Dims, validate
from mapworld.data.sensors import Prisms, Structures, cast, scene_prisms, views
from mapworld.data.sensors.camera import render_view
from mapworld.data.world import EmbeddedWorld, WorldConfig

EXACT = LidarConfig(beams=64, azimuth_steps=2048, dropout=0.0, range_noise=0.0)
NO_STRUCTURES = Structures(np.zeros((0, 5)), np.zeros(0), np.zeros(0), np.zeros((0, 3), np.uint8),
                           np.zeros(0, np.int64), [])


def _box(x, y, length=4.0, width=2.0, top=1.5, colour=(255, 0, 255), heading=0.0):
    return Prisms.boxes(np.array([[x, y, heading, length, width]]), 0.0, top, colour, 0)


def _cells(x0, x1, y0, y1, ppm=4.0):
    """Histogram cells (ix, iy) an axis-aligned footprint touches."""
    ix = range(int(np.floor((x0 + 32) * ppm)), int(np.floor((x1 + 32) * ppm)) + 1)
    iy = range(int(np.floor((y0 + 32) * ppm)), int(np.floor((y1 + 32) * ppm)) + 1)
    return {(i, j) for i in ix for j in iy}


def test_box_appears_in_the_lidar_cells_it_covers_and_nowhere_else():
    box = _box(10.05, 3.05)
    points = cast(box, EXACT, np.random.default_rng(0))
    hist = lidar_histogram(points, 4.0)[0]
    hit = {tuple(c) for c in np.argwhere(hist > 0)}
    assert hit, "the box is not seen"
    assert hit <= _cells(8.05, 12.05, 2.05, 4.05), f"cells outside the box: {sorted(hit - _cells(8.05, 12.05, 2.05, 4.05))}"
    above = points[2] > 0.2
    assert (points[2, above] <= 1.5 + 1e-6).all() and points.shape[0] == 6
    # the near faces are hit: x = 8.05 (front face) and y = 2.05 (its right side, seen from the sensor)
    xs, ys = points[0, above], points[1, above]
    assert np.isclose(xs.min(), 8.05, atol=1e-3) and np.isclose(ys.min(), 2.05, atol=1e-3)


def test_empty_road_gives_ground_only():
    empty = scene_prisms(np.zeros((0, 5)), np.zeros(0, np.int64), np.zeros(0, bool), NO_STRUCTURES,
                         np.zeros(1, np.int8), np.zeros(3))
    points = cast(empty, LidarConfig(), np.random.default_rng(1))
    assert points.shape[1] > 1000
    assert (np.abs(points[2]) < 0.2).all()
    assert lidar_histogram(points, 1.0).sum() == 0


def _render(prisms, profile_name="paper"):
    profile = get_profile(profile_name)
    out = {}
    for v in views(profile):
        ground = np.zeros((10, 10, 3), np.uint8)
        A = np.eye(3)
        out[v.config.name] = (v, render_view(v, ground, A, prisms))
    return out


def _pixel_of(view, point):
    pc = view.to_camera(np.asarray(point, float))
    u, v = view.project(pc)
    return int(round(v)), int(round(u))


def test_box_projects_to_its_pixel_in_the_right_camera():
    box = _box(15.0, 0.0, colour=(255, 0, 255))
    images = _render(box)
    view, img = images["cam_f0"]
    r, c = _pixel_of(view, [13.0, 0.0, 0.75])  # centre of the face towards the camera
    red, green, blue = img[r, c].astype(int)
    assert red > green + 80 and blue > green + 80, f"F0 pixel {r, c} is {img[r, c]}, expected magenta"
    for other in ("cam_l0", "cam_r0"):
        assert not ((images[other][1][..., 0] > 200) & (images[other][1][..., 1] < 60)).any()
    left = _box(6.0, 9.0, colour=(0, 255, 255))  # 56 deg to the left
    view, img = _render(left)["cam_l0"]
    r, c = _pixel_of(view, [6.0, 8.0, 0.75])
    g, b, rr = int(img[r, c, 1]), int(img[r, c, 2]), int(img[r, c, 0])
    assert g > rr + 80 and b > rr + 80, f"L0 pixel {r, c} is {img[r, c]}, expected cyan"


def test_near_box_hides_a_far_one():
    near, far = _box(12.0, 0.0, colour=(255, 0, 0)), _box(30.0, 0.0, length=4, width=6, top=4, colour=(0, 0, 255))
    view, img = _render(Prisms.concat([far, near]))["cam_f0"]
    r, c = _pixel_of(view, [10.0, 0.0, 0.7])
    assert img[r, c, 0] > 120 and img[r, c, 2] < 60


@pytest.mark.parametrize("state, channel", [(2, 0), (0, 1)])
def test_traffic_light_renders_its_state(state, channel):
    lights = [(np.array([18.0, -3.0]), np.pi, 1)]  # facing the ego
    st = Structures(np.zeros((0, 5)), np.zeros(0), np.zeros(0), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64),
                    lights)
    prisms = scene_prisms(np.zeros((0, 5)), np.zeros(0, np.int64), np.zeros(0, bool), st,
                          np.array([0, state], np.int8), np.zeros(3))
    view, img = _render(prisms)["cam_f0"]
    z = {2: 3.12, 0: 2.57}[state]
    r, c = _pixel_of(view, [17.8, -3.0, z])
    px = img[r - 1:r + 2, c - 1:c + 2].reshape(-1, 3).astype(int)
    lit = px[:, channel] - np.delete(px, channel, axis=1).max(1)
    assert lit.max() > 120, f"lamp pixels {px.tolist()} do not show state {state}"


def test_sensor_samples_follow_the_contract_and_are_deterministic():
    config = WorldConfig(val_size=4, train_size=4)
    world = EmbeddedWorld(config, "tiny", sensors=True, future_sensors=True)
    sample = world.sample("val", 2)
    dims = Dims.of(world.profile)
    validate(sample, dims, evaluation=True, sensors=True, future_sensors=True)
    f = sample["features"]
    assert f["camera"].shape == (3, 32, 128) and f["lidar"].shape == (1, 32, 32)
    assert f["prev"]["camera"].shape == (3, 32, 128) and f["future_lidar"].shape == (1, 32, 32)
    assert 0.0 <= f["camera"].min() and f["camera"].max() <= 1.0 and f["camera"].std() > 0.05
    assert not np.array_equal(f["camera"], f["prev"]["camera"])
    again = EmbeddedWorld(config, "tiny", sensors=True, future_sensors=True).sample("val", 2)
    assert digest(sample) == digest(again)
    code = ("import sys; sys.path.insert(0, 'tests'); from helpers import digest; "
            "from mapworld.data.world import EmbeddedWorld, WorldConfig; "
            "print(digest(EmbeddedWorld(WorldConfig(val_size=4, train_size=4), 'tiny', sensors=True, "
            "future_sensors=True).sample('val', 2)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == digest(sample)


def test_real_scene_lidar_sees_agents_above_the_split_height():
    world = EmbeddedWorld(WorldConfig(val_size=3), "default", sensors=True)
    sample = world.sample("val", 0)
    assert sample["features"]["lidar"].sum() > 5


def test_bad_sensor_configs_name_the_problem():
    with pytest.raises(ValueError, match="casts no rays"):
        LidarConfig(beams=0).validate()
    with pytest.raises(ValueError, match="fov_down"):
        LidarConfig(fov_down=20.0, fov_up=10.0).validate()
    with pytest.raises(ValueError, match="camera cam_f0: pitch=0.6 .* horizon"):
        CameraConfig("cam_f0", 1.6, 0.0, 1.6, 0.0, pitch=0.6).validate()
    base = get_profile("tiny")
    with pytest.raises(ValueError, match="not 4:1"):
        dataclasses.replace(base, camera_width=100)
    with pytest.raises(ValueError, match="casts no rays"):
        dataclasses.replace(base, lidar=LidarConfig(azimuth_steps=0))
    assert isinstance(base, SensorProfile)
