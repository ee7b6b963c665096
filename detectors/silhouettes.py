"""Objects across views: pairing silhouettes, their hulls, and common tangents.

* :func:`pair_objects`: an object of A and one of B are the same if the plane
  homography carries A's silhouette onto B's (they share at least the contact with
  the plane).
* :func:`mask_hull`, :func:`common_tangents`: convex outlines and the outer common
  tangents of two of them. The epipole from the tangents alone (the meet of the
  common tangents of ``S_B`` and ``H S_A``) was measured 2-48 degrees off on the
  bundled scenes, because the lower tangent passes through a contact point that both
  share, and an epipolar NCC search of silhouette vertices found nothing on uniform
  faces (BENCHMARKS.md §7); both were removed. Epipolar tangency now checks the
  face-corner epipole instead (:func:`detectors.faces.tangent_residual_px`).
"""

from __future__ import annotations

import cv2
import numpy as np

from shadow.failure import Failed
from shadow.projective import homogeneous


__all__ = ["pair_objects", "common_tangents", "transfer", "mask_hull"]


def transfer(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, 2) points mapped by the homography ``H``."""
    m = homogeneous(np.asarray(xy, float).reshape(-1, 2)) @ np.asarray(H, float).T
    return m[:, :2] / m[:, 2:3]


def pair_objects(labels_a: np.ndarray, labels_b: np.ndarray, H_ab: np.ndarray,
                 min_overlap: float = 0.1) -> list[tuple[int, int]]:
    """Mutually best (label in A, label in B) pairs by overlap of ``H S_A`` with ``S_B``.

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
    overlap = np.zeros((na + 1, nb + 1))
    np.add.at(overlap, (warped.ravel(), labels_b.ravel()), 1)
    overlap = overlap[1:, 1:]
    area_a = np.bincount(labels_a.ravel(), minlength=na + 1)[1:]
    area_b = np.bincount(labels_b.ravel(), minlength=nb + 1)[1:]
    frac = overlap / np.maximum(np.minimum.outer(area_a, area_b), 1)
    pairs = []
    for i in range(na):
        j = int(np.argmax(frac[i]))
        if frac[i, j] >= min_overlap and int(np.argmax(frac[:, j])) == i:
            pairs.append((i + 1, j + 1))
    return pairs


def _hull(xy: np.ndarray) -> np.ndarray:
    return cv2.convexHull(np.asarray(xy, np.float32).reshape(-1, 1, 2)).reshape(-1, 2).astype(np.float64)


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
