"""Platforms: a plane found inside another one is the top of a solid standing on it.

A slab or a low table on the floor shows its top as a plane of its own. Two things
follow, and the automatic run needs both, or the platform casts no shadow and its plane
covers the whole image:

* **The top plane is bounded.** Two planes meet in a line, and the homology between
  them (``H_j^-1 H_i``, in A) has that line as its axis. On one side of the axis plane
  i is nearer the cameras, and on the other side plane j is. A room's floor and wall
  meet inside the image, and a z-buffer over the two unbounded planes shows each where
  it is seen. A platform's top is parallel to the floor, or nearly so, and the axis
  lies beyond the image (:func:`axis_misses_image`). One of the two is then nearer
  at every pixel; the top is the nearer when it is raised, not sunk (a pit), which
  :func:`parallax_side` tells. The top then needs its region (:func:`plane_region`),
  its image polygon in both views.
* **The platform is an object.** Its top corners are the region polygon's vertices,
  and B's are exact through the top's homology. Its base points are where its outline
  meets the supporting plane: the silhouette is the top region and the untextured side
  faces beside it (:func:`platform_silhouette`), and its base points come from
  ``pipeline.auto.silhouette_base_points``, keeping only those that lie outside the
  top polygon in both views (:func:`outside_top`).
"""

from __future__ import annotations

import cv2
import numpy as np

from detectors.corners import Polygon, fit_polygon
from detectors.regions import closed
from detectors.silhouettes import fill_convex, transfer

__all__ = ["homology_axis", "axis_misses_image", "plane_region", "touches_border", "parallax_side", "plane_around",
           "platform_silhouette", "outside_top", "top_polygon"]

# Confirmed pixels of a platform's top lie in strands (the plane test needs texture); closing
# with this ellipse joins them into its region.
REGION_CLOSE_PX = 15
# A side face is untextured: its grey window's standard deviation is below this (8-bit levels;
# twice the plane test's ``min_texture``, which the sides fail).
SIDE_TEXTURE = 8.0
# A base point lies at least this far outside the top polygon (px): a silhouette vertex on the
# top's outline is a top corner whose transfer fell on the other outline by chance.
BASE_OUTSIDE_PX = 3.0
# The top region's outline is recut by colour within this (px) before its polygon is fitted:
# on slab, 3 / 5 / 7 px gave MAE 0.068 / 0.052 / 0.061 in A (BENCHMARKS.md §7b).
TOP_RECUT_PX = 5
# The top polygon fits the region to this (px), with at most this many vertices.
TOP_TOL_PX = 3.0
TOP_MAX_VERTICES = 12


def homology_axis(H_i: np.ndarray, H_j: np.ndarray) -> np.ndarray:
    """(3,) the line of A where planes i and j meet: the axis of the homology ``G = H_j^-1 H_i``.

    ``G`` fixes every point of the line, so as a line map ``G^T a = mu a``; ``mu`` is the
    eigenvalue of ``G`` that differs from the other two, which are equal up to noise.
    """
    G = np.linalg.solve(H_j, H_i)
    values, vectors = np.linalg.eig(G.T)
    apart = [min(abs(values[k] - values[m]) for m in range(3) if m != k) for k in range(3)]
    return np.real(vectors[:, int(np.argmax(apart))])


def axis_misses_image(line: np.ndarray, shape: tuple[int, int]) -> bool:
    """Is the line outside the image rectangle (all four corners on one side)?"""
    h, w = shape
    corners = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1], [-0.5, h - 0.5, 1]])
    side = corners @ line
    return bool((side > 0).all() or (side < 0).all())


def _largest(mask: np.ndarray) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n < 2:
        return np.zeros(mask.shape, bool)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def plane_region(confirmed_labels: np.ndarray, k: int) -> np.ndarray:
    """(H, W) bool: plane ``k``'s region, the convex hull of its largest confirmed area.

    Single confirmed pixels elsewhere (the plane's homography agrees with the floor's
    texture by chance) are opened away first; the strands left are closed into areas,
    and the largest is filled to its convex hull.
    """
    mine = cv2.morphologyEx((confirmed_labels == k).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    region = _largest(closed(mine, REGION_CLOSE_PX))  # strands joined, then the largest
    return fill_convex(region) if region.any() else region  # the hull has no holes to fill


def touches_border(mask: np.ndarray) -> bool:
    """Does the mask reach the image's edge?"""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def parallax_side(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """(N,) +1 / -1: on which side of the plane of ``H_ab`` each point pair lies.

    A point's B image and the plane's transfer of its A image lie on one epipolar line,
    which starts at the epipole (camera A's centre). Along the 3D ray from camera A, a
    point between the camera and the plane comes before the plane's point, so its B
    image lies between the epipole and the transfer; a point beyond the plane lies
    past the transfer. The sign of ``(x_b - H x_a) . (e_b - H x_a)`` therefore tells
    the two sides apart. Which sign is "above" depends on the rig (an epipole behind
    camera B flips it), so callers compare signs with points known to be above.
    """
    t = transfer(H_ab, x_a)
    towards = np.asarray(e_b[:2], float)[None] - e_b[2] * t  # e_b - t, up to e_b's scale
    return np.sign(((x_b - t) * towards).sum(axis=1))


def plane_around(region: np.ndarray, confirmed_labels: np.ndarray, ring_px: int = 9) -> int:
    """The commonest confirmed plane label in a ``ring_px`` ring around ``region`` (-1: none)."""
    ring = (cv2.dilate(region.astype(np.uint8), np.ones((2 * ring_px + 1,) * 2, np.uint8)) > 0) & ~region
    labels = confirmed_labels[ring & (confirmed_labels >= 0)].astype(np.int64)
    return int(np.bincount(labels).argmax()) if len(labels) else -1


def platform_silhouette(region: np.ndarray, undecided: np.ndarray, texture: np.ndarray) -> np.ndarray:
    """(H, W) bool: the platform seen in one view: its top ``region`` and the side faces beside it.

    A side face is neither confirmed by a plane nor unexplained (uniform, it agrees under
    any warp), and it is untextured: the ``undecided`` pixels with ``texture`` (the grey
    window's standard deviation) under :data:`SIDE_TEXTURE`, opened, in the components
    that touch the region. The union is filled to its convex hull.
    """
    side = undecided & (texture < SIDE_TEXTURE)
    side = cv2.morphologyEx(side.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8)) > 0
    _, lab = cv2.connectedComponents(side.astype(np.uint8))
    ring = cv2.dilate(region.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    touching = np.unique(lab[ring & side])
    return fill_convex(region | np.isin(lab, touching[touching > 0]))


def top_polygon(region: np.ndarray) -> Polygon | None:
    """The top region's polygon (:func:`detectors.corners.fit_polygon`), or None if none fits."""
    poly = fit_polygon(region, TOP_TOL_PX, max_vertices=TOP_MAX_VERTICES)
    return poly if isinstance(poly, Polygon) else None


def outside_top(points: np.ndarray, top: np.ndarray) -> np.ndarray:
    """(N,) bool: points at least :data:`BASE_OUTSIDE_PX` outside the (V, 2) top polygon."""
    contour = np.asarray(top, np.float32).reshape(-1, 1, 2)
    signed = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), True) for x, y in points])
    return signed <= -BASE_OUTSIDE_PX if len(points) else np.zeros(0, bool)
