"""Sensor profiles: the resolutions of sensor features and BEV targets.

The ``scene`` scoring context never depends on the profile (see docs/contract.md).
Camera and LiDAR sizes join these profiles with the sensors.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorProfile:
    name: str
    bev_height: int  # rows: forward 0 .. bev_height * bev_resolution metres
    bev_width: int  # columns: lateral -W/2 .. +W/2 cells, left positive
    bev_resolution: float  # metres per cell

    @property
    def bev_extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres, ego frame."""
        half = self.bev_width * self.bev_resolution / 2
        return 0.0, self.bev_height * self.bev_resolution, -half, half


PROFILES = {
    # NAVSIM TransFuser: BEV semantic 128 x 256 at 0.25 m (forward 32 m, +-32 m lateral)
    "paper": SensorProfile("paper", 128, 256, 0.25),
    # same 32 m x 64 m area at half the resolution, for CPU training
    "default": SensorProfile("default", 64, 128, 0.5),
    # tests only
    "tiny": SensorProfile("tiny", 32, 64, 1.0),
}


def get_profile(name: str) -> SensorProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"profile={name!r}: unknown sensor profile; expected one of {', '.join(PROFILES)}") from None
