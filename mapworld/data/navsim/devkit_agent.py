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
