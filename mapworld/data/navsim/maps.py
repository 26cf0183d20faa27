"""nuPlan map GeoPackages read without nuplan-devkit (pyogrio + shapely + pyproj: ``pip install mapworld[navsim]``).

Layout, layer names and columns as nuplan-devkit v1.2 reads them
(motional/nuplan-devkit@ce3c323, ``nuplan/database/maps_db/gpkg_mapsdb.py``
``GPKGMapsDB.load_vector_layer`` / ``_get_gpkg_file_path``, ``nuplan/common/maps/nuplan_map/nuplan_map.py``
``NuPlanMap._vector_layer_mapping`` / ``get_proximal_map_objects``):

- ``$NUPLAN_MAPS_ROOT/nuplan-maps-v1.0.json`` maps a location to ``{"version": ...}``; the map is
  ``<location>/<version>/map.gpkg``.
- The attribute table ``meta`` (columns ``key``, ``value``) holds ``projectedCoordSystem``; every
  layer is reprojected from its stored CRS to it (UTM metres), as the devkit's ``to_crs``.
- Object ids are the GeoPackage feature ids as strings (the devkit's ``fid`` column);
  ``*_fid`` reference columns are integers.
- A proximal query keeps the objects whose geometry intersects the axis-aligned square of
  half-side ``radius`` around the point (``get_proximal_map_objects``); lane connectors are
  queried by their ``lane_connectors`` line, their polygon is the row of
  ``gen_lane_connectors_scaled_width_polygons`` with that ``lane_connector_fid``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import shapely

from .logs import MAPS_ROOT_ENV, NavsimDataError

MAP_VERSION = "nuplan-maps-v1.0"
# navsim/common/dataclasses.py Scene._build_map_api asserts map_location in these (nuplan MAP_LOCATIONS)
MAP_LOCATIONS = ("sg-one-north", "us-ma-boston", "us-nv-las-vegas-strip", "us-pa-pittsburgh-hazelwood")

# SemanticMapLayer -> GeoPackage layer (nuplan_map.py NuPlanMap._vector_layer_mapping)
LANE = "lanes_polygons"
LANE_CONNECTOR = "lane_connectors"
LANE_CONNECTOR_POLYGON = "gen_lane_connectors_scaled_width_polygons"  # nuplan_map._LANE_CONNECTOR_POLYGON_LAYER
ROADBLOCK = "lane_groups_polygons"
ROADBLOCK_CONNECTOR = "lane_group_connectors"
INTERSECTION = "intersections"
WALKWAYS = "walkways"
CROSSWALK = "crosswalks"
CARPARK_AREA = "carpark_areas"
GENERIC_DRIVABLE_AREA = "generic_drivable_areas"
STOP_LINE = "stop_polygons"
BASELINE_PATHS = "baseline_paths"

# Columns read per layer, with where the devkit reads them (motional/nuplan-devkit@ce3c323, files under
# nuplan/common/maps/nuplan_map/); a layer without one of them is refused, naming layer and column.
LAYER_COLUMNS = {
    LANE: {"lane_group_fid": "lane.py NuPlanLane.get_roadblock_id", "speed_limit_mps": "lane.py speed_limit_mps"},
    LANE_CONNECTOR: {"exit_lane_fid": "lane_connector.py incoming_edges (the lane it leaves)",
                     "entry_lane_fid": "lane_connector.py outgoing_edges (the lane it enters)",
                     "lane_group_connector_fid": "lane_connector.py get_roadblock_id"},
    LANE_CONNECTOR_POLYGON: {"lane_connector_fid": "lane_connector.py polygon"},
    BASELINE_PATHS: {"lane_fid": "lane.py baseline_path", "lane_connector_fid": "lane_connector.py baseline_path"},
}

# The nuPlan GeoPackage schema as written by :func:`write_map` (every layer, even an empty one, as nuPlan's
# map files hold them all): geometry type and the typed columns (nuplan_map.py / map_api.py NuPlanMapWrapper).
SCHEMA = {
    LANE: ("Polygon", {"lane_fid": "int", "lane_group_fid": "int", "lane_index": "int", "speed_limit_mps": "float",
                       "left_boundary_fid": "int", "right_boundary_fid": "int"}),
    BASELINE_PATHS: ("LineString", {"lane_fid": "int", "lane_connector_fid": "int"}),
    LANE_CONNECTOR: ("LineString", {"exit_lane_fid": "int", "entry_lane_fid": "int", "lane_group_connector_fid": "int",
                                    "speed_limit_mps": "float", "traffic_light_stop_line_fids": "str"}),
    LANE_CONNECTOR_POLYGON: ("Polygon", {"lane_connector_fid": "int", "left_boundary_fid": "int",
                                         "right_boundary_fid": "int"}),
    ROADBLOCK: ("Polygon", {}),
    ROADBLOCK_CONNECTOR: ("Polygon", {"from_lane_group_fid": "int", "to_lane_group_fid": "int",
                                      "intersection_fid": "int"}),
    "road_segments": ("Polygon", {}),
    INTERSECTION: ("Polygon", {}),
    WALKWAYS: ("Polygon", {}),
    CROSSWALK: ("Polygon", {}),
    CARPARK_AREA: ("Polygon", {}),
    GENERIC_DRIVABLE_AREA: ("Polygon", {}),
    STOP_LINE: ("Polygon", {"stop_polygon_type_fid": "int"}),
    "boundaries": ("LineString", {}),
}

# DAC's drivable area as navsim's scorer builds it: PDMDrivableMap.from_simulation queries ROADBLOCK and
# ROADBLOCK_CONNECTOR but keeps as polygons the roadblocks, INTERSECTION and CARPARK_AREA only (a roadblock
# connector enters through its lane connectors, which DAC does not count), navsim@0a380a9
# .../pdm_planner/observation/pdm_occupancy_map.py. The devkit's own DRIVABLE_AREA adds road_segments and
# generic_drivable_areas (nuplan_map.py _initialize_drivable_area).
DRIVABLE_LAYERS = (ROADBLOCK, INTERSECTION, CARPARK_AREA)


@dataclass
class Layer:
    """One vector layer in projected metres: ids (feature ids as str), geometries, columns, an R-tree."""

    name: str
    ids: np.ndarray
    geometry: np.ndarray
    columns: dict[str, np.ndarray]
    tree: shapely.STRtree = field(init=False, repr=False)
    index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.tree = shapely.STRtree(self.geometry)
        self.index = {fid: i for i, fid in enumerate(self.ids)}

    def __len__(self) -> int:
        return len(self.ids)

    def column(self, name: str, where: str) -> np.ndarray:
        if name not in self.columns:
            raise NavsimDataError(f"{where}: layer {self.name!r} has no column {name!r}")
        return self.columns[name]

    def proximal(self, x: float, y: float, radius: float) -> np.ndarray:
        """Row indices whose geometry intersects the square [x - r, x + r] x [y - r, y + r], sorted."""
        return np.sort(self.tree.query(shapely.box(x - radius, y - radius, x + radius, y + radius),
                                       predicate="intersects"))


def _reference_ids(values: np.ndarray) -> np.ndarray:
    """An integer ``*_fid`` column as the str ids it refers to ('' where null)."""
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = "" if v is None or (isinstance(v, float) and np.isnan(v)) else str(int(v))
    return out


class NuPlanMap:
    """One location's map.gpkg; layers are loaded on first use and kept."""

    def __init__(self, maps_root: Path, location: str):
        if location not in MAP_LOCATIONS:
            raise NavsimDataError(f"map_location {location!r}: not a nuPlan map location "
                                  f"(expected one of {', '.join(MAP_LOCATIONS)})")
        versions = Path(maps_root) / f"{MAP_VERSION}.json"
        try:
            meta = json.loads(versions.read_text())
        except FileNotFoundError:
            raise NavsimDataError(f"{versions}: map version file not found ({MAPS_ROOT_ENV}={maps_root})") from None
        if location not in meta or "version" not in meta[location]:
            raise NavsimDataError(f"{versions}: no version for map location {location!r}")
        self.location = location
        self.path = Path(maps_root) / location / str(meta[location]["version"]) / "map.gpkg"
        if not self.path.is_file():
            raise NavsimDataError(f"{self.path}: map of {location!r} not found")
        self.crs = self._projected_crs()
        self._layers: dict[str, Layer] = {}

    def _read(self, layer: str, **kwargs):
        from pyogrio import raw
        from pyogrio.errors import DataLayerError

        try:
            return raw.read(str(self.path), layer=layer, return_fids=True, **kwargs)
        except DataLayerError:
            raise NavsimDataError(f"{self.path}: no layer {layer!r}") from None

    def _projected_crs(self) -> str:
        _, _, _, fields = self._read("meta", read_geometry=False)
        keys, values = (list(f) for f in fields[:2])
        if "projectedCoordSystem" not in keys:
            raise NavsimDataError(f"{self.path}: the meta table has no 'projectedCoordSystem' row")
        return str(values[keys.index("projectedCoordSystem")])

    def layer(self, name: str) -> Layer:
        if name not in self._layers:
            info, fids, wkb, fields = self._read(name)
            geometry = shapely.from_wkb(wkb) if wkb is not None else np.array([], dtype=object)
            if info["crs"] is not None and len(geometry):
                geometry = _reproject(geometry, info["crs"], self.crs)
            columns = {}
            for col, dtype, values in zip(info["fields"], info["dtypes"], fields, strict=True):
                columns[col] = _reference_ids(values) if col.endswith("_fid") and dtype != "object" else values
            for col in LAYER_COLUMNS.get(name, {}):
                if col not in columns:
                    raise NavsimDataError(f"{self.path}: layer {name!r} lacks column {col!r} "
                                          f"(nuplan-devkit reads it in {LAYER_COLUMNS[name][col]})")
            self._layers[name] = Layer(name, np.array([str(int(f)) for f in fids], dtype=object), geometry, columns)
        return self._layers[name]


def _reproject(geometry: np.ndarray, source: str, target: str) -> np.ndarray:
    from pyproj import CRS, Transformer

    if CRS.from_user_input(source) == CRS.from_user_input(target):
        return geometry
    transformer = Transformer.from_crs(source, target, always_xy=True)
    return shapely.transform(geometry, lambda xy: np.stack(transformer.transform(xy[:, 0], xy[:, 1]), axis=1))


@lru_cache(maxsize=8)
def open_map(maps_root: str, location: str) -> NuPlanMap:
    return NuPlanMap(Path(maps_root), location)


REPAIR_WIDTH = 5e-8  # m: the outward buffer that closes a repaired polygon's pinches
REPAIR_AREA_TOLERANCE = 1e-4  # m^2: the most a repair may change a polygon's area


def _polygonal(geometry):
    """The polygons of ``shapely.make_valid``'s answer (it may add the lines of collapsed parts)."""
    if geometry.geom_type == "GeometryCollection":
        return shapely.union_all([g for g in geometry.geoms if g.geom_type in ("Polygon", "MultiPolygon")])
    return geometry


def stored_geometry(geometry, to_stored, to_projected, where: str):
    """``geometry`` (projected metres) in the stored CRS, such that it is valid there and again once the
    devkit reprojects it to the projected CRS (``GPKGMapsDB.load_vector_layer`` ``to_crs``), the copy
    NAVSIM's scorer intersects (GEOS raises ``TopologyException`` on an invalid one).

    Polygons unioned from touching lanes can touch themselves at a point; moved to UTM coordinates
    (4.7e6 m) or through WGS84 and back, rounding turns the touch into a crossing. Such a polygon is
    repaired in metres: ``shapely.make_valid``, then an outward mitred buffer of ``REPAIR_WIDTH``
    that closes the pinches, so that the next rounding cannot reopen them. A repair that changes the
    area by more than ``REPAIR_AREA_TOLERANCE`` or leaves the geometry invalid raises, naming ``where``."""

    def there_and_back(g):
        stored = shapely.transform(g, lambda xy: np.stack(to_stored.transform(xy[:, 0], xy[:, 1]), axis=1))
        back = shapely.transform(stored, lambda xy: np.stack(to_projected.transform(xy[:, 0], xy[:, 1]), axis=1))
        return stored, back

    stored, back = there_and_back(geometry)
    if geometry.is_valid and stored.is_valid and back.is_valid:
        return stored
    if geometry.geom_type not in ("Polygon", "MultiPolygon"):
        raise ValueError(f"{where}: invalid {geometry.geom_type} ({shapely.is_valid_reason(geometry)})")
    repaired = _polygonal(shapely.make_valid(geometry)).buffer(REPAIR_WIDTH, join_style="mitre", mitre_limit=10.0)
    stored, back = there_and_back(repaired)
    change = abs(back.area - geometry.area)
    if not (stored.is_valid and back.is_valid) or change > REPAIR_AREA_TOLERANCE:
        raise ValueError(f"{where}: invalid polygon ({shapely.is_valid_reason(geometry)}) that a repair does not "
                         f"fix within {REPAIR_AREA_TOLERANCE:g} m^2 (area change {change:.2g} m^2)")
    return stored


def write_map(maps_root: Path, location: str, version: str, layers: dict[str, dict], projected_crs: str,
              stored_crs: str = "EPSG:4326") -> Path:
    """Write ``<maps_root>/<location>/<version>/map.gpkg`` in the nuPlan schema and record the version
    in ``nuplan-maps-v1.0.json`` (merged with what is there).

    ``layers`` maps a layer of :data:`SCHEMA` to ``{"fid": ints, "geometry": shapely geometries in
    projected_crs metres, <column>: values (None: NULL), ...}``; the schema's other layers are written
    empty. Geometries are stored in ``stored_crs`` (the devkit reprojects every layer to the ``meta``
    table's ``projectedCoordSystem``), each valid there and after that reprojection
    (:func:`stored_geometry`). The file is written under a temporary name and renamed.
    """
    from pyogrio import raw
    from pyproj import Transformer

    if location not in MAP_LOCATIONS:
        raise ValueError(f"location {location!r}: the devkit only opens {', '.join(MAP_LOCATIONS)}")
    unknown = sorted(set(layers) - set(SCHEMA))
    if unknown:
        raise ValueError(f"layer {unknown[0]!r}: not a layer of the nuPlan schema (maps.SCHEMA)")
    folder = Path(maps_root) / location / version
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "map.partial.gpkg"
    tmp.unlink(missing_ok=True)
    to_stored = Transformer.from_crs(projected_crs, stored_crs, always_xy=True)
    to_projected = Transformer.from_crs(stored_crs, projected_crs, always_xy=True)
    meta = {"key": np.array(["projectedCoordSystem"], dtype=object), "value": np.array([projected_crs], dtype=object)}
    raw.write(str(tmp), None, list(meta.values()), list(meta), layer="meta", driver="GPKG")
    for name, (kind, column_types) in SCHEMA.items():
        table = layers.get(name, {})
        fids = list(table.get("fid", []))
        geometry = list(table.get("geometry", []))
        if len(geometry) != len(fids):
            raise ValueError(f"layer {name!r}: {len(fids)} fids but {len(geometry)} geometries")
        fields, masks = {"fid": np.asarray(fids, dtype=np.int64)}, [np.zeros(len(fids), bool)]
        for key, kind_of in column_types.items():
            values = list(table.get(key, [None] * len(fids)))
            null = np.array([v is None for v in values], bool)
            if kind_of == "str":
                fields[key] = np.array(["" if v is None else str(v) for v in values], dtype=object)
            else:
                dtype = np.int64 if kind_of == "int" else np.float64
                fields[key] = np.array([0 if v is None else v for v in values], dtype=dtype)
            masks.append(null)
        moved = np.array([stored_geometry(g, to_stored, to_projected, f"{location} layer {name!r} fid {fid}")
                          for g, fid in zip(geometry, fids, strict=True)], dtype=object)
        wkb = np.array([shapely.to_wkb(g) for g in moved], dtype=object)
        if len(moved) and any(g.geom_type not in (kind, "Multi" + kind) for g in moved):
            raise ValueError(f"layer {name!r}: geometries must be {kind}s")
        raw.write(str(tmp), wkb, list(fields.values()), list(fields),
                  field_mask=masks if any(m.any() for m in masks) else None, layer=name, driver="GPKG",
                  geometry_type="Unknown" if any(g.geom_type.startswith("Multi") for g in moved) else kind,
                  crs=stored_crs, append=True)
    tmp.replace(folder / "map.gpkg")
    versions = Path(maps_root) / f"{MAP_VERSION}.json"
    meta = json.loads(versions.read_text()) if versions.is_file() else {}
    meta[location] = {"version": version, "layers": meta.get(location, {}).get("layers", {})}
    versions.write_text(json.dumps(meta, indent=1, sort_keys=True))
    return folder / "map.gpkg"
