"""Objects across views: pairing silhouettes, their hulls, and common tangents.

* :func:`pair_objects`: an object of A and one of B are the same if the plane
  homography carries A's silhouette onto B's (they share at least the contact with
  the plane).
* :func:`pair_by_matches`: the same from the descriptor matches that join them, for
  objects whose silhouettes the plane does not carry onto each other (a tall object's
  mask that misses its foot in one view moves by its parallax).
* :func:`mask_hull`, :func:`common_tangents`: convex outlines and the outer common
  tangents of two of them. The meet of the common tangents of ``S_B`` and ``H S_A`` is
  no epipole: the lower tangent passes through a contact point that both share, and on
  the bundled scenes the meet is 2-48 degrees off (BENCHMARKS.md §7); an epipolar NCC
  search of silhouette vertices finds nothing on uniform faces. Epipolar tangency
  checks the face-corner epipole (:func:`detectors.faces.tangent_residual_px`).
"""

from __future__ import annotations

import cv2
import numpy as np

from shadow.failure import Failed
from shadow.projective import homogeneous, signed_area

__all__ = ["pair_objects", "pair_by_matches", "common_tangents", "transfer", "mask_hull", "fill_convex", "largest_component",
           "outline_on_lines", "outline_polygons", "values_at"]


def transfer(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, 2) points mapped by the homography ``H``."""
    m = homogeneous(np.asarray(xy, float).reshape(-1, 2)) @ np.asarray(H, float).T
    return m[:, :2] / m[:, 2:3]


def pair_objects(labels_a: np.ndarray, labels_b: np.ndarray, H_ab: np.ndarray,
                 min_overlap: float = 0.1) -> list[tuple[int, int]]:
    """Mutually best (label in A, label in B) pairs by the IoU of ``H S_A`` with ``S_B``.

    Args:
        labels_a, labels_b: (H, W) int object labels (0: none).
        H_ab: (3, 3) homography of the plane the objects stand on.
        min_overlap: the overlap must cover this fraction of the smaller of the two.
    """
    h, w = labels_b.shape
    warped = cv2.warpPerspective(labels_a.astype(np.int32).astype(np.float32), np.linalg.inv(H_ab), (w, h),
                                 flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP).astype(np.int64)
    na, nb = int(labels_a.max()), int(labels_b.max())
    if na == 0 or nb == 0:
        return []
    cells = warped.ravel() * (nb + 1) + labels_b.ravel().astype(np.int64)
    overlap = np.bincount(cells, minlength=(na + 1) * (nb + 1)).reshape(na + 1, nb + 1)[1:, 1:].astype(np.float64)
    area_a = np.bincount(labels_a.ravel(), minlength=na + 1)[1:]
    area_b = np.bincount(labels_b.ravel(), minlength=nb + 1)[1:]
    frac = overlap / np.maximum(np.minimum.outer(area_a, area_b), 1)
    # best by IoU (in B's pixels): a small object inside a large one's transfer overlaps it
    # entirely, but is not it
    area_warped = np.bincount(warped.ravel(), minlength=na + 1)[1:na + 1]
    iou = overlap / np.maximum(np.add.outer(area_warped, area_b) - overlap, 1)
    pairs = []
    for i in range(na):
        j = int(np.argmax(iou[i]))
        if frac[i, j] >= min_overlap and int(np.argmax(iou[:, j])) == i:
            pairs.append((i + 1, j + 1))
    return pairs


def values_at(values: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) ``values`` (an (H, W) image: a mask, labels) at the pixels nearest the (N, 2)
    points ``xy``; zero (False) off the image or at NaN."""
    h, w = values.shape
    xy = np.asarray(xy, float).reshape(-1, 2)
    out = np.zeros(len(xy), values.dtype)
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(xy), axis=1)
        xi, yi = np.rint(np.where(ok[:, None], xy, -1.0)).astype(np.int64).T
        ok &= (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out[ok] = values[yi[ok], xi[ok]]
    return out


def pair_by_matches(labels_a: np.ndarray, labels_b: np.ndarray, x_a: np.ndarray, x_b: np.ndarray,
                    min_matches: int) -> list[tuple[int, int]]:
    """Mutually best (label in A, label in B) pairs by the number of matches that join them.

    A match joins the labels under its two ends; a pair is kept when it has the most
    matches of both its labels' and at least ``min_matches``. Wrong matches spread over
    many pairs, so a few of them do not make a pair where a true object's right ones are
    about half (``detectors.epipole.region_matches``).

    Args:
        labels_a, labels_b: (H, W) int object labels (0: none) of the labels that may pair.
        x_a, x_b: (N, 2) matched points of A and B.
        min_matches: the fewest matches that pair two labels (>= 1).
    """
    na, nb = int(labels_a.max()), int(labels_b.max())
    if na == 0 or nb == 0 or not len(x_a):
        return []
    ia, ib = values_at(labels_a, x_a), values_at(labels_b, x_b)
    both = (ia > 0) & (ib > 0)
    counts = np.bincount(ia[both] * (nb + 1) + ib[both], minlength=(na + 1) * (nb + 1)).reshape(na + 1, nb + 1)
    counts[0, :], counts[:, 0] = 0, 0
    pairs = []
    for i in range(1, na + 1):
        j = int(np.argmax(counts[i]))
        if counts[i, j] >= max(min_matches, 1) and int(np.argmax(counts[:, j])) == i:
            pairs.append((i, j))
    return pairs


def _hull(xy: np.ndarray) -> np.ndarray:
    return cv2.convexHull(np.asarray(xy, np.float32).reshape(-1, 1, 2)).reshape(-1, 2).astype(np.float64)


def fill_convex(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the mask's convex hull, rasterised (``cv2.convexHull`` + ``cv2.fillPoly``).

    The hull of the pixels is that of their outer contours (``cv2.findContours``): every
    hull vertex is a pixel on an outer contour, and the points ``CHAIN_APPROX_SIMPLE``
    drops lie between two it keeps, on a straight run. So the hull is taken over a few
    hundred points instead of every pixel (6 ms a call on the full-size Playtable).
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros(mask.shape, np.uint8)
    if not contours:
        return out > 0
    hull = cv2.convexHull(np.concatenate(contours).reshape(-1, 2))
    cv2.fillPoly(out, [hull], 1)
    return out > 0


def largest_component(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the largest 8-connected component of ``mask`` (all False for an empty mask)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n < 2:
        return np.zeros(mask.shape, bool)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def mask_hull(mask: np.ndarray) -> np.ndarray:
    """(K, 2) convex hull of a bool mask's pixel squares (corners at +-0.5)."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    corners = np.concatenate([pts + d for d in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))])
    return _hull(corners)


def common_tangents(P: np.ndarray, Q: np.ndarray, tol_px: float = 0.5) -> np.ndarray | Failed:
    """The two outer common tangent lines of two overlapping convex polygons.

    Args:
        P, Q: (N, 2), (M, 2) convex polygon vertices.
        tol_px: a vertex may cross a tangent by this much.

    Returns:
        (2, 3) lines (unit normals) or :class:`Failed` (one polygon inside the other).
    """
    pts = np.concatenate([P, Q])
    i, j = np.meshgrid(np.arange(len(P)), np.arange(len(Q)), indexing="ij")
    p, q = P[i.ravel()], Q[j.ravel()]
    far = np.linalg.norm(p - q, axis=1) > 2.0
    p, q = p[far], q[far]
    lines = np.cross(homogeneous(p), homogeneous(q))
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    side = lines @ homogeneous(pts).T
    support = (side >= -tol_px).all(axis=1) | (side <= tol_px).all(axis=1)
    if support.sum() < 2:
        return Failed("no common tangent: one silhouette lies inside the other")
    lines, length = lines[support], np.linalg.norm(p - q, axis=1)[support]
    lines *= np.sign(lines @ homogeneous(pts.mean(axis=0, keepdims=True)).T)  # centroid on the + side
    angles = np.arctan2(lines[:, 1], lines[:, 0])
    first = int(np.argmax(length))
    apart = np.abs(np.angle(np.exp(1j * (angles - angles[first])))) > np.radians(0.5)
    if not apart.any():
        return Failed("the silhouettes have only one common tangent")
    second = int(np.flatnonzero(apart)[np.argmax(length[apart])])
    return lines[[first, second]]


def outline_on_lines(polygons, lines: np.ndarray, near: np.ndarray, reach_px: float) -> np.ndarray:
    """(N, 2) for each line, the crossing of the closed ``polygons``' outlines nearest ``near``.

    Guided matching of silhouette vertices: a silhouette vertex of one view lies, in
    the other view, on its epipolar line (``lines``, (N, 3) homogeneous), near where an
    approximate homography of the object puts it (``near``, (N, 2)); the other view's
    outline crosses that line there. Where no crossing lies within ``reach_px`` of
    ``near``, the result is ``near`` itself. ``polygons``: one (V, 2) array or a list of them.
    """
    if isinstance(polygons, np.ndarray):
        polygons = [polygons]
    P = np.concatenate([np.asarray(q, float).reshape(-1, 2) for q in polygons])
    Q = np.concatenate([np.roll(np.asarray(q, float).reshape(-1, 2), -1, axis=0) for q in polygons])
    lines = np.asarray(lines, float).reshape(-1, 3)
    out = np.asarray(near, float).reshape(-1, 2).copy()
    sp = homogeneous(P) @ lines.T           # (V, N) signed side of each vertex, per line
    sq = homogeneous(Q) @ lines.T
    cross = (sp * sq) <= 0
    t = np.divide(sp, sp - sq, out=np.zeros_like(sp), where=cross & (sp != sq))
    pts = P[:, None, :] + t[..., None] * (Q - P)[:, None, :]          # (V, N, 2)
    dist = np.where(cross, np.linalg.norm(pts - out[None], axis=2), np.inf)
    best = np.argmin(dist, axis=0)
    n = np.arange(len(out))
    ok = dist[best, n] <= reach_px
    out[ok] = pts[best[ok], n[ok]]
    return out


def outline_polygons(mask: np.ndarray, tol_px: float, min_area: float = 0.0) -> list[np.ndarray]:
    """Per region of ``mask`` of at least ``min_area`` px, largest first, its outer outline as
    (V, 2) vertices simplified to ``tol_px`` (``cv2.approxPolyDP``) and ordered to a positive
    signed area (``shadow.projective.triangulate_polygon``'s convention)."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in sorted(contours, key=cv2.contourArea, reverse=True):
        if cv2.contourArea(c) < max(min_area, 1.0):
            break
        poly = cv2.approxPolyDP(c, tol_px, True).reshape(-1, 2).astype(np.float64)
        if len(poly) >= 3:
            out.append(poly if signed_area(poly) > 0 else poly[::-1].copy())
    return out
