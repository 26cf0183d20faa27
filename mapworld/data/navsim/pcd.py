"""The binary PCD files of NAVSIM's ``MergedPointCloud`` folders, read and written without the devkit.

The layout follows nuplan-devkit's ``PointCloud`` (motional/nuplan-devkit@02c24404,
``nuplan/database/utils/pointclouds/pointcloud.py``: ``parse_header``, ``parse_points``,
``np_type``, ``to_pcd_bin2``): ASCII header lines (``#`` comments skipped) up to ``DATA``,
every ``COUNT`` 1, ``DATA binary``, then ``POINTS`` packed records whose field types are
``TYPE`` I / U / F of ``SIZE`` bytes, little-endian. NAVSIM loads the six fields
``x y z intensity ring lidar_info`` as a float32 (6, N) array in the ego (rear-axle) frame
(navsim ``LidarIndex``; ../shared/reference/navsim-data-and-metrics.md, section 5).
Trailing bytes after the records are ignored, as the devkit does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import write_atomic

POINT_FIELDS = ("x", "y", "z", "intensity", "ring", "lidar_info")
_KINDS = {"I": "i", "U": "u", "F": "f"}
_HEADER_KEYS = ("version", "fields", "size", "type", "count", "width", "height", "viewpoint", "points", "data")


class PCDError(ValueError):
    """A point-cloud file that is not the binary PCD NAVSIM writes; the message names the file."""


def _header(stream, name: str) -> dict[str, list[str]]:
    header: dict[str, list[str]] = {}
    while True:
        raw = stream.readline()
        if not raw:
            raise PCDError(f"{name}: header ends before its DATA line")
        line = raw.decode("ascii", errors="replace").strip()
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.lower()] = values
        if key.lower() == "data":
            return header


def _dtype(header: dict[str, list[str]], name: str) -> np.dtype:
    missing = [k for k in _HEADER_KEYS if k not in header]
    if missing:
        raise PCDError(f"{name}: header lacks {missing[0].upper()}")
    fields, sizes, types, counts = header["fields"], header["size"], header["type"], header["count"]
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise PCDError(f"{name}: FIELDS, SIZE, TYPE and COUNT have {len(fields)}, {len(sizes)}, {len(types)}, "
                       f"{len(counts)} entries")
    if any(c != "1" for c in counts):
        raise PCDError(f"{name}: COUNT {' '.join(counts)}; only COUNT 1 is supported")
    if header["data"] != ["binary"]:
        raise PCDError(f"{name}: DATA {' '.join(header['data'])}; only DATA binary is supported")
    try:
        return np.dtype([(f, f"<{_KINDS[t]}{int(s)}") for f, t, s in zip(fields, types, sizes, strict=True)])
    except (KeyError, TypeError, ValueError):
        raise PCDError(f"{name}: TYPE {' '.join(types)} / SIZE {' '.join(sizes)} is not a numeric field layout") \
            from None


def read_pcd(path: str | Path) -> np.ndarray:
    """The (6, N) float32 cloud of ``path``, rows :data:`POINT_FIELDS`."""
    path = Path(path)
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: point cloud not found") from None
    with stream:
        header = _header(stream, str(path))
        dtype = _dtype(header, str(path))
        absent = [f for f in POINT_FIELDS if f not in dtype.names]
        if absent:
            raise PCDError(f"{path}: FIELDS {' '.join(dtype.names)} lack {absent[0]!r}")
        try:
            count = int(header["points"][0])
        except (IndexError, ValueError):
            raise PCDError(f"{path}: POINTS {' '.join(header['points'])} is not a count") from None
        payload = stream.read(dtype.itemsize * count)
    if len(payload) != dtype.itemsize * count:
        raise PCDError(f"{path}: {count} points need {dtype.itemsize * count} bytes, the file holds {len(payload)}")
    records = np.frombuffer(payload, dtype)
    return np.stack([records[f].astype(np.float32) for f in POINT_FIELDS])


def write_pcd(path: str | Path, points: np.ndarray) -> None:
    """Write a (6, N) cloud as binary PCD with float32 fields :data:`POINT_FIELDS` (atomically)."""
    points = np.asarray(points, np.float32)
    if points.ndim != 2 or points.shape[0] != len(POINT_FIELDS):
        raise ValueError(f"{path}: expected a (6, N) cloud, got shape {points.shape}")
    n = points.shape[1]
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(POINT_FIELDS)}\n"
              f"SIZE {' '.join(['4'] * 6)}\nTYPE {' '.join(['F'] * 6)}\nCOUNT {' '.join(['1'] * 6)}\n"
              f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n")
    write_atomic(path, header.encode("ascii") + np.ascontiguousarray(points.T).astype("<f4").tobytes())
