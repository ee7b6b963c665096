"""Receiving planes as occluders: a wall shades the floor behind it.

A plane's region is a piece of an opaque surface, so a light ray from a point of
another plane crosses it only where the point lies behind that plane and the light in
front of it (docs/geometry.md §5). The piece of plane j that a view knows is its
region in the own view plus the other view's region carried over by plane j's
homography; both are polygons of plane j, so each lifts exactly onto it as
``(x, y, 1, v_j . x)`` and is shaded like an object's faces (the union of the occluded
intervals is exact, so the two pieces may overlap).

The parts of a wall that can hide a plane point P from a light ``L(mu)`` lie on the
segment ``P L(mu)``, which the own view sees between P's pixel and the own epipole.
The pieces are therefore clipped to the box holding the image and the epipole
(bounded, so no vertex goes to infinity at the plane's horizon).

A plane without a region (the whole image, as the automatic run gives the base plane)
has no known extent and occludes nothing. Nor does the top of a platform, a plane that
some object's vertices lie in (``SceneObject.on_plane``): the object's faces are that
extent, fitted to its corners, and they cast its shadow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import ViewFrame, lift_plane_points
from .projective import cross2, homogeneous, triangulate_polygon
from .scene import Correspondences, LiftedObject, ViewGeometry
from .trajectory import clip_polygon

__all__ = ["PlaneOccluder", "plane_occluders", "clip_polygon_to_box"]

# How far beyond the image, in image sizes, a piece of a plane is kept (an epipole
# farther out is a nearly parallel light direction; the box stops there).
BOX_REACH = 8.0
# Triangles thinner than this area (px^2) are dropped: they come from collinear or
# repeated vertices and hide nothing.
MIN_TRIANGLE_AREA = 1e-6


@dataclass(frozen=True)
class PlaneOccluder:
    """Plane ``plane``'s known extent in the own view's frame, as triangles lying in it."""

    plane: int
    lifted: LiftedObject


def _box(frame: ViewFrame, shape: tuple[int, int]) -> tuple[float, float, float, float]:
    """``x0, y0, x1, y1``: the image, grown to hold the own epipole, at most BOX_REACH images out
    (an epipole at infinity grows it that far both ways along its direction)."""
    h, w = shape
    x0, y0, x1, y1 = -0.5, -0.5, w - 0.5, h - 0.5
    reach_x, reach_y = BOX_REACH * w, BOX_REACH * h
    e = np.asarray(frame.e_own, dtype=np.float64)
    if abs(e[2]) > 1e-9 * np.linalg.norm(e[:2]):
        ex, ey = e[0] / e[2], e[1] / e[2]
        x0, x1 = min(x0, ex), max(x1, ex)
        y0, y1 = min(y0, ey), max(y1, ey)
    else:
        d = e[:2] / np.linalg.norm(e[:2])
        if abs(d[0]) > 1e-3:
            x0, x1 = x0 - reach_x, x1 + reach_x
        if abs(d[1]) > 1e-3:
            y0, y1 = y0 - reach_y, y1 + reach_y
    return max(x0, -reach_x), max(y0, -reach_y), min(x1, w + reach_x), min(y1, h + reach_y)


def clip_polygon_to_box(points_h: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """Clip a polygon given by homogeneous vertices (M, 3) to an axis-aligned box: (K, 2).

    Sutherland-Hodgman (:func:`shadow.trajectory.clip_polygon`) against ``x >= x0 w``,
    ``x <= x1 w``, ``y >= y0 w`` and ``y <= y1 w``, linear in the homogeneous coordinates. So the clip is exact across
    the line at infinity: vertices with ``w <= 0`` (beyond a plane's horizon, or behind
    the camera) are cut away, as those four constraints together force ``w >= 0``.
    Vertices must be scaled so that ``w > 0`` where the polygon is visible.
    """
    x0, y0, x1, y1 = box
    poly = np.asarray(points_h, dtype=np.float64).reshape(-1, 3)
    for c in (np.array([1.0, 0.0, -x0]), np.array([-1.0, 0.0, x1]), np.array([0.0, 1.0, -y0]), np.array([0.0, -1.0, y1])):
        if not len(poly):
            break
        poly = clip_polygon(poly, c)
    if len(poly) < 3:
        return np.zeros((0, 2))
    return poly[:, :2] / poly[:, 2:3]


def _simplified(poly: np.ndarray) -> np.ndarray:
    """Drop repeated and collinear vertices (a clipped polygon has both)."""
    pts = [p for i, p in enumerate(poly) if i == 0 or np.abs(p - poly[i - 1]).max() > 1e-9]
    if len(pts) > 1 and np.abs(pts[0] - pts[-1]).max() <= 1e-9:
        pts.pop()
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        for i in range(len(pts)):
            a, b, c = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
            if abs(cross2(b - a, c - a)) <= 1e-9 * max(1.0, float(np.abs(c - a).max()) ** 2):
                pts.pop(i)
                changed = True
                break
    return np.array(pts) if len(pts) >= 3 else np.zeros((0, 2))


def _pieces(geom: ViewGeometry, corr: Correspondences, j: int, box) -> list[np.ndarray]:
    """Plane j's known polygons in own-view pixels, clipped to ``box``."""
    plane = corr.planes[j]
    out = []
    if plane.region_a is not None:
        out.append(clip_polygon_to_box(homogeneous(np.asarray(plane.region_a, float)), box))
    if plane.region_b is not None:
        # Oriented H (own -> other): points in front of both views keep w > 0 under its inverse.
        back = homogeneous(np.asarray(plane.region_b, float)) @ np.linalg.inv(geom.homographies[j]).T
        out.append(clip_polygon_to_box(back, box))
    return [p for p in (_simplified(q) for q in out if len(q)) if len(p)]


def plane_occluders(geom: ViewGeometry, corr: Correspondences, shape: tuple[int, int]) -> list[PlaneOccluder]:
    """Every plane with a region and no object on top of it, as triangles lying in it in the own view's
    frame (view A of ``corr``)."""
    frame = geom.frame
    box = _box(frame, shape)
    topped = {int(j) for o in corr.objects if o.on_plane is not None for j in np.asarray(o.on_plane) if j >= 0}
    out = []
    for j, plane in enumerate(corr.planes):
        if j in topped:
            continue
        points, tris, offset = [], [], 0
        for poly in _pieces(geom, corr, j, box):
            t = triangulate_polygon(poly)
            t = t[np.abs(_areas(poly, t)) > MIN_TRIANGLE_AREA]
            points.append(lift_plane_points(frame, j, poly))
            tris.append(t + offset)
            offset += len(poly)
        if offset and sum(len(t) for t in tris):
            lifted = LiftedObject(f"plane:{plane.id}", np.concatenate(points), np.concatenate(tris), convex=False)
            out.append(PlaneOccluder(j, lifted))
    return out


def _areas(poly: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = poly[tris[:, 0]], poly[tris[:, 1]], poly[tris[:, 2]]
    return 0.5 * cross2(b - a, c - a)
