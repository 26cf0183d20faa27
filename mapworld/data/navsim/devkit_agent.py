"""A navsim agent that plays back the plans ``mapworld bench navsim-official`` wrote, so navsim's own
scoring scripts score them unmodified.

This file runs inside the user's navsim + nuplan-devkit environment (numpy 1.23, navsim v1.1 or
v2.2), not in mapworld's: it imports navsim and numpy only. The bench copies it into its work
folder and names it as the agent (``agent=mapworld_proposals``).
"""

import numpy as np
import torch
from navsim.agents.abstract_agent import AbstractAgent
from navsim.common.dataclasses import SensorConfig, Trajectory
from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling


class ProposalAgent(AbstractAgent):
    """Returns, for each scene's initial token, the plan (8, 3) stored under ``proposal`` in the
    ``proposals`` npz (arrays ``tokens`` and one (N, 8, 3) array per proposal, rear-axle poses in
    the token's ego frame at 0.5 ... 4 s)."""

    requires_scene = True

    def __init__(self, proposals: str, proposal: str):
        torch.nn.Module.__init__(self)  # navsim v1.1 and v2.2 differ in AbstractAgent's arguments
        self.requires_scene = True
        self._trajectory_sampling = TrajectorySampling(time_horizon=4, interval_length=0.5)
        data = np.load(proposals)
        self._proposal = proposal
        self._plans = dict(zip(data["tokens"].tolist(), data[proposal], strict=True))

    def name(self) -> str:
        return f"mapworld_{self._proposal}"

    def initialize(self) -> None:
        pass

    def get_sensor_config(self) -> SensorConfig:
        return SensorConfig.build_no_sensors()

    def compute_trajectory(self, agent_input, scene=None) -> Trajectory:
        token = scene.scene_metadata.initial_token
        return Trajectory(np.asarray(self._plans[token], dtype=np.float32), self._trajectory_sampling)


def _transfuser_sensors() -> SensorConfig:
    """The current frame's sensors TransFuser's feature builder reads (the export writes only these)."""
    off = dict.fromkeys(("cam_l1", "cam_l2", "cam_r1", "cam_r2", "cam_b0"), False)
    return SensorConfig(cam_f0=[3], cam_l0=[3], cam_r0=[3], lidar_pc=[3], **off)


def transfuser_targets(data_root: str, split: str, tokens_file: str, out: str, sensors: str = "0") -> None:
    """navsim's own ``TransfuserTargetBuilder`` (default ``TransfuserConfig``) on the scenes of ``tokens_file``
    (one token per line), and with ``sensors`` = "1" its ``TransfuserFeatureBuilder`` on the current
    frame's cameras and LiDAR; saved to ``out`` (npz: ``tokens`` and each target / feature stacked)."""
    from pathlib import Path

    from navsim.agents.transfuser.transfuser_config import TransfuserConfig
    from navsim.agents.transfuser.transfuser_features import TransfuserFeatureBuilder, TransfuserTargetBuilder
    from navsim.common.dataclasses import SceneFilter
    from navsim.common.dataloader import SceneLoader

    tokens = Path(tokens_file).read_text().split()
    with_sensors = sensors == "1"
    scene_filter = SceneFilter(num_history_frames=4, num_future_frames=10, frame_interval=1, has_route=True,
                               max_scenes=None, log_names=None, tokens=tokens)
    loader = SceneLoader(data_path=Path(data_root) / "navsim_logs" / split,
                         original_sensor_path=Path(data_root) / "sensor_blobs" / split if with_sensors else None,
                         scene_filter=scene_filter,
                         sensor_config=_transfuser_sensors() if with_sensors else SensorConfig.build_no_sensors())
    config = TransfuserConfig()
    builder = TransfuserTargetBuilder(TrajectorySampling(time_horizon=4, interval_length=0.5), config)
    results = []
    for t in tokens:
        r = builder.compute_targets(loader.get_scene_from_token(t))
        if with_sensors:
            r.update(TransfuserFeatureBuilder(config).compute_features(loader.get_agent_input_from_token(t)))
        results.append(r)
    np.savez(out, tokens=np.array(tokens), **{k: np.stack([r[k].numpy() for r in results]) for k in results[0]})


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["targets"]:
        transfuser_targets(*sys.argv[2:7])
