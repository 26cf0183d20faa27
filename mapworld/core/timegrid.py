"""The time grid of a sample: 10 Hz scene steps, NAVSIM's 2 Hz frames, the horizons (docs/contract.md)."""

DT = 0.1  # s between scene steps (10 Hz; the world simulates at this step)
FRAME_INTERVAL_S = 0.5  # s between frames: NAVSIM logs are nuPlan at 2 Hz
FRAME_STEPS = 5  # scene steps per frame
NUM_HISTORY = 4  # frames of features.history: t = -1.5, -1.0, -0.5, 0
NUM_TRAJECTORY = 8  # poses of targets.trajectory: t = 0.5 ... 4.0 s
HORIZON_STEPS = 51  # scene arrays over t = 0 .. 5 s
PAST_STEPS = 16  # scene.ego_past: t = -1.5 .. 0 s
FUTURE_BEV_HORIZONS = (2.0, 4.0)  # s: targets.future_bev_semantic (LAW, WoTE, MAP-World's world model)
