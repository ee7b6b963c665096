"""Read and validate the ``--points`` JSON file of known correspondences.

Schema ``shadowpair.points/1`` (documented with an example in the README)::

    {"schema": "shadowpair.points/1",
     "planes": [{"id": "ground",
                 "points": {"a": {"id": [x, y], ...}, "b": {"id": [x, y], ...}},
                 "region": {"a": [[x, y], ...], "b": [[x, y], ...]}}],   # optional
     "objects": [{"id": "box", "plane": "ground",                          # plane optional
                  "vertices": {"a": {"v0": [x, y], ...}, "b": {...}},
                  "base": ["v0", ...],                                     # optional
                  "on_plane": {"v4": "slab", ...},                         # optional
                  "faces": [["v0", "v1", "v2"], ...],                      # optional
                  "solid": false}],                # optional: points that cast nothing here
     "intrinsics": {"a": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "b": ...}} # optional

Every problem is reported as one :class:`InputError` line that names the place in
the file and what was expected. :func:`points_document` writes the same schema.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shadow.homography import collinear_triples
from shadow.scene import Correspondences, Plane, SceneObject

__all__ = ["InputError", "PointsFile", "read_points", "parse_points", "points_document", "SCHEMA"]

SCHEMA = "shadowpair.points/1"
VIEWS = ("a", "b")


class InputError(ValueError):
    """Bad user input; the message is one line naming the problem and what was expected."""


@dataclass(frozen=True)
class PointsFile:
    """The parsed file: correspondences, optional intrinsics (3x3 per view) and warnings."""

    correspondences: Correspondences
    intrinsics: dict[str, np.ndarray] | None
    warnings: tuple[str, ...]


def read_points(path: str | Path) -> PointsFile:
    """Load and validate a points file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"points file '{path}' not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read points file '{path}': {exc}") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"points file '{path}' is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    return parse_points(data)


def _reject_constant(name: str) -> float:
    raise InputError(f"points file holds {name}: expected finite numbers only")


def _expect(cond: bool, where: str, what: str, got: Any) -> None:
    if not cond:
        shown = json.dumps(got)[:60] if not isinstance(got, str) else repr(got)[:60]
        raise InputError(f"{where}: expected {what}, got {shown}")


def _point(value: Any, where: str) -> tuple[float, float]:
    _expect(
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value),
        where,
        "[x, y] numbers",
        value,
    )
    _expect(all(math.isfinite(v) for v in value), where, "finite numbers", value)
    return float(value[0]), float(value[1])


def _point_dict(value: Any, where: str) -> dict[str, tuple[float, float]]:
    _expect(isinstance(value, dict), where, "an object of id -> [x, y]", value)
    return {str(k): _point(v, f"{where}[{json.dumps(k)}]") for k, v in value.items()}


def _per_view(value: Any, where: str) -> dict:
    _expect(isinstance(value, dict) and set(value) <= set(VIEWS), where, 'an object with keys "a" and "b"', value)
    return value


def _polygon(value: Any, where: str) -> np.ndarray:
    _expect(isinstance(value, list) and len(value) >= 3, where, "a polygon of at least 3 [x, y] points", value)
    return np.array([_point(p, f"{where}[{i}]") for i, p in enumerate(value)])


def _record(data: Any, where: str, points_key: str) -> tuple[str, dict[str, dict[str, tuple[float, float]]]]:
    """The id and the per-view point dicts of a plane or object record."""
    _expect(isinstance(data, dict), where, "an object", data)
    for key in ("id", points_key):
        _expect(key in data, where, f'a "{key}" key', sorted(data))
    ident = data["id"]
    _expect(isinstance(ident, str) and ident, f"{where}.id", "a non-empty string", ident)
    views = _per_view(data[points_key], f"{where}.{points_key}")
    return ident, {v: _point_dict(views.get(v, {}), f"{where}.{points_key}.{v}") for v in VIEWS}


def _parse_plane(data: Any, n: int) -> Plane:
    where = f"planes[{n}]"
    pid, pts = _record(data, where, "points")
    shared = [k for k in pts["a"] if k in pts["b"]]
    if len(shared) < 4:
        raise InputError(
            f"plane '{pid}': {len(shared)} reference point ids shared by views a and b "
            f"(a has {len(pts['a'])}, b has {len(pts['b'])}); need at least 4"
        )
    pa = np.array([pts["a"][k] for k in shared])
    pb = np.array([pts["b"][k] for k in shared])
    if len(shared) == 4:
        for view, p in (("a", pa), ("b", pb)):
            if triples := collinear_triples(p):
                names = ", ".join(shared[i] for i in triples[0])
                raise InputError(f"plane '{pid}': reference points {names} are collinear in view {view}; "
                                 "4 points need no 3 on a line")
    regions = {v: None for v in VIEWS}
    if "region" in data:
        rv = _per_view(data["region"], f"{where}.region")
        regions = {v: (_polygon(rv[v], f"{where}.region.{v}") if v in rv else None) for v in VIEWS}
    return Plane(pid, tuple(shared), pa, pb, regions["a"], regions["b"])


def _parse_object(data: Any, n: int, plane_ids: list[str]) -> SceneObject:
    where = f"objects[{n}]"
    oid, verts = _record(data, where, "vertices")
    plane_name = data.get("plane", plane_ids[0])
    _expect(plane_name in plane_ids, f"{where}.plane", f"one of the plane ids {plane_ids}", plane_name)
    ids = list(dict.fromkeys([*verts["a"], *verts["b"]]))
    _expect(len(ids) >= 3, f"{where}.vertices", "at least 3 vertices", ids)
    base = data.get("base", [])
    _expect(isinstance(base, list) and all(b in ids for b in base), f"{where}.base", "a list of vertex ids", base)
    nan = (math.nan, math.nan)
    x_a = np.array([verts["a"].get(i, nan) for i in ids])
    x_b = np.array([verts["b"].get(i, nan) for i in ids])
    faces = _parse_faces(data.get("faces", []), f"{where}.faces", ids)
    on_plane = _parse_on_plane(data.get("on_plane", {}), f"{where}.on_plane", ids, base, plane_ids, plane_name)
    solid = data.get("solid", True)
    _expect(isinstance(solid, bool), f"{where}.solid", "true or false", solid)
    return SceneObject(oid, plane_ids.index(plane_name), tuple(ids), x_a, x_b, np.array([i in base for i in ids]), faces,
                       on_plane, solid)


def _parse_on_plane(value: Any, where: str, ids: list[str], base: list[str], plane_ids: list[str],
                    own_plane: str) -> np.ndarray | None:
    """``{vertex id: plane id}`` of vertices (not base ones) that lie in another receiving plane than the
    object's own (a vertex in that one is a base point): (V,) plane indices, -1 elsewhere, or None when empty."""
    _expect(isinstance(value, dict), where, "an object of vertex id: plane id", value)
    if not value:
        return None
    out = np.full(len(ids), -1, dtype=np.int64)
    for vid, pid in value.items():
        _expect(vid in ids and vid not in base, f"{where}.{vid}", "a known vertex id that is not a base point", vid)
        _expect(pid in plane_ids and pid != own_plane, f"{where}.{vid}",
                f"one of the plane ids {[p for p in plane_ids if p != own_plane]} (a vertex in the object's own "
                f"plane {own_plane!r} is a base point: list it in base)", pid)
        out[ids.index(vid)] = plane_ids.index(pid)
    return out


def _parse_faces(value: Any, where: str, ids: list[str]) -> tuple[tuple[int, ...], ...]:
    _expect(isinstance(value, list), where, "a list of faces (lists of vertex ids)", value)
    faces = []
    for i, face in enumerate(value):
        _expect(
            isinstance(face, list) and len(face) >= 3 and all(v in ids for v in face),
            f"{where}[{i}]",
            "a list of at least 3 known vertex ids",
            face,
        )
        faces.append(tuple(ids.index(v) for v in face))
    return tuple(faces)


def _parse_intrinsics(value: Any) -> dict[str, np.ndarray]:
    views = _per_view(value, "intrinsics")
    out = {}
    for v in VIEWS:
        _expect(v in views, "intrinsics", f'a matrix for view "{v}"', sorted(views))
        K = np.array(views[v], dtype=object)
        ok = K.shape == (3, 3) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in K.ravel())
        _expect(ok, f"intrinsics.{v}", "a 3x3 matrix of numbers", views[v])
        K = K.astype(np.float64)
        _expect(np.isfinite(K).all() and abs(np.linalg.det(K)) > 0, f"intrinsics.{v}", "an invertible finite matrix", views[v])
        out[v] = K
    return out


def parse_points(data: Any) -> PointsFile:
    """Validate a decoded points JSON document."""
    _expect(isinstance(data, dict), "points file", "a JSON object", data)
    schema = data.get("schema", SCHEMA)
    _expect(schema == SCHEMA, "schema", f'"{SCHEMA}"', schema)
    _expect(isinstance(data.get("planes"), list) and data["planes"], "planes", "a non-empty list", data.get("planes"))
    _expect(isinstance(data.get("objects"), list) and data["objects"], "objects", "a non-empty list", data.get("objects"))
    planes = tuple(_parse_plane(p, i) for i, p in enumerate(data["planes"]))
    plane_ids = [p.id for p in planes]
    _expect(len(set(plane_ids)) == len(plane_ids), "planes", "distinct plane ids", plane_ids)
    objects = tuple(_parse_object(o, i, plane_ids) for i, o in enumerate(data["objects"]))
    intrinsics = _parse_intrinsics(data["intrinsics"]) if "intrinsics" in data else None
    return PointsFile(Correspondences(planes, objects), intrinsics, tuple(_unshared_warnings(data)))


def _unshared_warnings(data: dict) -> list[str]:
    out = []
    for plane in data["planes"]:
        pts = plane["points"]
        a, b = set(pts.get("a", {})), set(pts.get("b", {}))
        if a ^ b:
            out.append(f"plane '{plane['id']}': {len(a ^ b)} reference points are given in one view only and are not used")
    return out


def points_document(corr: Correspondences, intrinsics: Mapping[str, np.ndarray] | None = None) -> dict:
    """The ``--points`` JSON document of some correspondences (schema ``shadowpair.points/1``).

    Args:
        corr: the correspondences; points that are not finite (unseen in a view) are left out.
        intrinsics: optional 3x3 ``K`` per view, keyed ``"a"`` and ``"b"`` (as
            :attr:`PointsFile.intrinsics`), written as the ``intrinsics`` record.

    :func:`parse_points` reads the document back to the same correspondences.
    """

    def pts(ids, xy):
        return {i: [float(x), float(y)] for i, (x, y) in zip(ids, xy) if np.isfinite([x, y]).all()}

    doc: dict[str, Any] = {"schema": SCHEMA, "planes": [], "objects": []}
    for p in corr.planes:
        plane = {"id": p.id, "points": {"a": pts(p.point_ids, p.points_a), "b": pts(p.point_ids, p.points_b)}}
        if p.region_a is not None and p.region_b is not None:
            plane["region"] = {"a": p.region_a.tolist(), "b": p.region_b.tolist()}
        doc["planes"].append(plane)
    for o in corr.objects:
        record = {
            "id": o.id,
            "plane": corr.planes[o.plane].id,
            "vertices": {"a": pts(o.vertex_ids, o.x_a), "b": pts(o.vertex_ids, o.x_b)},
            "base": [v for v, b in zip(o.vertex_ids, o.base) if b],
            "faces": [[o.vertex_ids[i] for i in f] for f in o.faces],
        }
        if o.on_plane is not None and (on := {v: corr.planes[k].id for v, k, b in zip(o.vertex_ids, o.on_plane, o.base)
                                              if k >= 0 and not b}):
            record["on_plane"] = on
        if not o.solid:
            record["solid"] = False
        doc["objects"].append(record)
    if intrinsics is not None:
        doc["intrinsics"] = {v: np.asarray(intrinsics[v], dtype=np.float64).tolist() for v in VIEWS}
    return doc
