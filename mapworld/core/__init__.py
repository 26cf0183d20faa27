"""The neutral layer: what the world, the NAVSIM reader, the sensors, the metrics and the models share.

It imports nothing else of mapworld (import-linter checks it, see ``pyproject.toml``):

* :mod:`.ego`: the ego vehicle (nuPlan's Chrysler Pacifica), its state vector and NAVSIM's driving command;
* :mod:`.geometry`: SE(2) transforms, polylines and box geometry;
* :mod:`.timegrid`: the time grid of a sample (10 Hz scene steps, 2 Hz frames, horizons);
* :mod:`.raster`: the BEV and scene raster grids and the one painting convention;
* :mod:`.profiles`: the sensor profiles (rig, feature and BEV target resolutions);
* :mod:`.scene`: the scoring context's conventions (agent classes, the route, the scene grid);
* :mod:`.targets`: the NAVSIM-shaped builders both data sources use (BEV semantic map, agent
  targets, TransFuser's LiDAR histogram).
"""
