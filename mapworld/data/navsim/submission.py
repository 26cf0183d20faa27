"""NAVSIM leaderboard submissions: ``submission.pkl`` in the layout navsim's own script writes.

navsim@0811876 (v1.1) ``navsim/planning/script/run_create_submission_pickle.py`` pickles a dict
``{"team_name", "authors", "email", "institution", "country / region", "predictions": [{token:
Trajectory}]}`` (the key really is ``"country / region"``), where ``Trajectory`` is
``navsim.common.dataclasses.Trajectory`` (``poses`` (8, 3) float32 in the current rear-axle
frame, ``trajectory_sampling``) and the sampling is nuplan-devkit's
``nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling`` (``num_poses``,
``time_horizon``, ``interval_length``; motional/nuplan-devkit@ce3c323). Both are plain dataclasses
that pickle as a class reference plus their ``__dict__``, and unpickling calls no ``__init__``.

Neither package can be installed here, so this module writes that exact pickled layout itself:
class references by module path and name, then the attribute dicts (all three sampling fields
filled, as the scorer reads ``time_horizon`` and ``interval_length``). The file is therefore
ready to upload, with no converter step. Arrays are pickled under numpy 1's
``numpy.core.multiarray._reconstruct`` name, which numpy 2 still resolves, because nuplan-devkit
pins numpy 1.23 and cannot load numpy 2's ``numpy._core`` references.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...atomic import atomic_open

TRAJECTORY_CLASS = ("navsim.common.dataclasses", "Trajectory")
SAMPLING_CLASS = ("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling")
RECONSTRUCT = ("numpy.core.multiarray", "_reconstruct")
METADATA_KEYS = ("team_name", "authors", "email", "institution", "country / region")
NUM_POSES, INTERVAL = 8, 0.5


@dataclass(frozen=True)
class _Global:
    """A class or function referenced by module and name only (pickle's reduce wants a callable)."""

    module: str
    name: str

    def __call__(self, *args):
        raise TypeError(f"{self.module}.{self.name} is only a name in a pickle")


@dataclass(frozen=True)
class _Sampling:
    num_poses: int = NUM_POSES
    time_horizon: float = NUM_POSES * INTERVAL
    interval_length: float = INTERVAL


@dataclass(frozen=True)
class _Trajectory:
    poses: np.ndarray
    trajectory_sampling: _Sampling


class _SubmissionPickler(pickle._Pickler):
    """The pure-Python pickler with three additions: a ``_Global`` is written as a class reference
    by name (no import), the two dataclass stand-ins as NEWOBJ + BUILD of navsim's / nuplan's
    classes, and ndarrays under numpy 1's reconstructor name."""

    dispatch = pickle._Pickler.dispatch.copy()

    def save_named_global(self, obj: _Global) -> None:
        self.save(obj.module)
        self.save(obj.name)
        self.write(pickle.STACK_GLOBAL)
        self.memoize(obj)

    def save_stand_in(self, obj) -> None:
        cls = _Global(*(TRAJECTORY_CLASS if isinstance(obj, _Trajectory) else SAMPLING_CLASS))
        self.save(cls)
        self.save(())
        self.write(pickle.NEWOBJ)
        self.memoize(obj)
        self.save(dict(obj.__dict__))
        self.write(pickle.BUILD)

    dispatch[_Global] = save_named_global
    dispatch[_Trajectory] = save_stand_in
    dispatch[_Sampling] = save_stand_in

    def reducer_override(self, obj):
        if type(obj) is np.ndarray:
            _, args, state = obj.__reduce__()
            return _Global(*RECONSTRUCT), args, state
        return NotImplemented


def submission(predictions: dict[str, np.ndarray], metadata: dict[str, str]) -> dict:
    """The submission dict (with stand-ins for navsim's classes) from token -> (8, 3) poses."""
    missing = [k for k in METADATA_KEYS if not str(metadata.get(k) or "").strip()]
    if missing:
        raise ValueError(f"submission: {missing[0]!r} is required by NAVSIM's leaderboard")
    sampling = _Sampling()
    out = {}
    for token, poses in predictions.items():
        poses = np.asarray(poses, np.float32)
        if poses.shape != (NUM_POSES, 3) or not np.isfinite(poses).all():
            raise ValueError(f"submission: token {token}: expected finite poses of shape (8, 3), got {poses.shape}")
        out[str(token)] = _Trajectory(np.ascontiguousarray(poses), sampling)
    return {**{k: str(metadata[k]) for k in METADATA_KEYS}, "predictions": [out]}


def write_submission(path: str | Path, predictions: dict[str, np.ndarray], metadata: dict[str, str]) -> Path:
    """Write ``submission.pkl`` atomically (a temporary file renamed into place)."""
    payload = submission(predictions, metadata)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        _SubmissionPickler(f, protocol=4).dump(payload)
    return path


def predict_submission(model, dataset, batch_size: int = 16) -> dict[str, np.ndarray]:
    """token -> plan (8, 3) for every sample of ``dataset`` (logs without annotations suffice)."""
    import torch

    from ..contract import collate

    model.eval()
    out: dict[str, np.ndarray] = {}
    with torch.no_grad():
        for start in range(0, len(dataset), batch_size):
            batch = collate([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
            plans = model.plan(batch)["trajectory"].float().cpu().numpy()
            for token, plan in zip(batch["meta"]["token"], plans, strict=True):
                out[token] = plan
    return out
