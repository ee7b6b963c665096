"""Objects across views: pairing silhouettes, the epipole from them, and matched vertices.

* :func:`pair_objects`: an object of A and one of B are the same if the plane
  homography carries A's silhouette onto B's (they share at least the contact with
  the plane).
* :func:`epipole_from_silhouettes`: the two epipolar planes that touch an object
  image, in B, to two lines through the epipole ``e_b`` that touch both ``S_B`` and
  ``H S_A`` (``H`` maps A's epipolar lines to B's, and ``H S_A`` is the region of the
  plane that the object hides from A). They are the two outer common tangents of the
  convex hulls (Hartley & Zisserman §11.9 on epipolar tangency); every object gives
  two lines, and ``e_b`` is their least-squares meet. No point matches are needed,
  so it works on untextured objects where descriptors find nothing.
* :func:`match_vertices`: each silhouette vertex or interior corner of A is searched
  along its epipolar line in B by colour NCC over the object pixels of A's patch
  (the background behind a silhouette vertex changes between views), refined to
  sub-pixel by a parabola, and kept if the search from B comes back to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shadow.failure import Failed
from shadow.projective import homogeneous


__all__ = [
    "VertexOptions",
    "VertexMatches",
    "pair_objects",
    "common_tangents",
    "epipole_from_silhouettes",
    "match_vertices",
    "transfer",
    "mask_hull",
]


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


@dataclass(frozen=True)
class SilhouetteEpipole:
    """The epipole in B from silhouette tangents.

    Attributes:
        e_b: (3,) unit homogeneous epipole.
        lines: (L, 3) the tangent lines used.
        residuals_px: (L,) how far each tangent strays from the line to ``e_b``,
            100 px along it from the silhouette.
    """

    e_b: np.ndarray
    lines: np.ndarray
    residuals_px: np.ndarray


def epipole_from_silhouettes(labels_a: np.ndarray, labels_b: np.ndarray, pairs: list[tuple[int, int]],
                             H_ab: np.ndarray) -> SilhouetteEpipole | Failed:
    """The epipole ``e_b`` as the meet of the objects' outer common tangents (module docstring)."""
    lines, anchors = [], []
    for ia, ib in pairs:
        P = _hull(transfer(H_ab, mask_hull(labels_a == ia)))
        Q = mask_hull(labels_b == ib)
        t = common_tangents(P, Q)
        if isinstance(t, Failed):
            continue
        lines.append(t)
        anchors += [Q.mean(axis=0)] * 2
    if not lines:
        return Failed(f"no object gives epipolar tangents ({len(pairs)} objects seen in both views)")
    L = np.concatenate(lines)
    e = np.linalg.svd(L)[2][-1]
    e = e / np.linalg.norm(e)
    anchors = np.array(anchors)
    foot = anchors - (np.sum(L[:, :2] * anchors, axis=1) + L[:, 2])[:, None] * L[:, :2]
    along = foot + 100.0 * np.stack([-L[:, 1], L[:, 0]], axis=1)
    to_e = np.cross(homogeneous(foot), e)
    residuals = np.abs(np.sum(to_e * homogeneous(along), axis=1)) / np.maximum(np.linalg.norm(to_e[:, :2], axis=1), 1e-12)
    return SilhouetteEpipole(e, L, np.asarray(residuals, float))


@dataclass(frozen=True)
class VertexOptions:
    """Epipolar search of object vertices.

    Attributes:
        patch_radius: NCC patch half-size (>= 2).
        step_px: search step along the epipolar line (> 0).
        min_ncc: a match scores at least this, in (0, 1).
        back_px: the reverse search must return within this of the start (> 0).
        snap_px: a match this close to a detected vertex or corner of B moves onto it (>= 0).
        max_parallax_px: search at most this far along the line from ``H x_a`` (> 0).
    """

    patch_radius: int = 7
    step_px: float = 0.5
    min_ncc: float = 0.8
    back_px: float = 2.0
    snap_px: float = 1.5
    max_parallax_px: float = 400.0

    def __post_init__(self) -> None:
        if not isinstance(self.patch_radius, int) or self.patch_radius < 2:
            raise ValueError(f"patch_radius {self.patch_radius!r} must be an int >= 2")
        if not self.step_px > 0 or not self.back_px > 0 or not self.max_parallax_px > 0 or not self.snap_px >= 0:
            raise ValueError("step_px, back_px and max_parallax_px must be > 0, snap_px >= 0")
        if not 0 < self.min_ncc < 1:
            raise ValueError(f"min_ncc {self.min_ncc!r} must be in (0, 1)")


@dataclass(frozen=True)
class VertexMatches:
    """Matched object points.

    Attributes:
        x_a, x_b: (N, 2) pixels in A and B.
        score: (N,) NCC.
    """

    x_a: np.ndarray
    x_b: np.ndarray
    score: np.ndarray


def _sample(image: np.ndarray, centres: np.ndarray, r: int) -> np.ndarray:
    """(N, (2r+1)^2, C) float32 bilinear patches around (N, 2) points."""
    offs = np.arange(-r, r + 1, dtype=np.float32)
    gx, gy = np.meshgrid(offs, offs)
    mx = (centres[:, 0, None] + gx.ravel()[None]).astype(np.float32)
    my = (centres[:, 1, None] + gy.ravel()[None]).astype(np.float32)
    img = image.astype(np.float32)
    vals = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return vals.reshape(len(centres), -1, img.shape[2] if img.ndim == 3 else 1)


def _weighted_ncc(ref: np.ndarray, weights: np.ndarray, cands: np.ndarray) -> np.ndarray:
    """NCC of one (P, C) patch with (N, P, C) patches over the pixels with weight 1."""
    w = weights[None, :, None]
    n = max(weights.sum(), 1.0)
    a = ref[None] - (ref[None] * w).sum(axis=1, keepdims=True) / n
    b = cands - (cands * w).sum(axis=1, keepdims=True) / n
    num = (a * b * w).sum(axis=(1, 2))
    den = np.sqrt((a * a * w).sum(axis=(1, 2)) * (b * b * w).sum(axis=(1, 2)))
    return num / np.maximum(den, 1e-6)


def _line_samples(origin: np.ndarray, towards: np.ndarray, step: float, reach: float,
                  bounds: tuple[float, float, float, float]) -> np.ndarray:
    """Points ``origin + t d`` for t in [-reach, reach] (d the unit direction to ``towards``) inside bounds."""
    d = towards - origin
    d = d / max(np.linalg.norm(d), 1e-12)
    t = np.arange(-reach, reach + step, step)
    pts = origin[None] + t[:, None] * d[None]
    x0, y0, x1, y1 = bounds
    keep = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    return pts[keep]


def _search(img_a, mask_a, img_b, mask_b, x, H, e, options: VertexOptions):
    """Best match of A's point x along its epipolar line in B: (point, score) or None."""
    r = options.patch_radius
    ref = _sample(img_a, x[None], r)[0]
    weights = _sample(mask_a.astype(np.float32), x[None], r)[0, :, 0] > 0.5
    if weights.sum() < (2 * r + 1) ** 2 // 4:
        return None
    origin = transfer(H, x[None])[0]
    towards = e[:2] / e[2] if abs(e[2]) > 1e-9 * np.linalg.norm(e) else origin + e[:2]
    if np.linalg.norm(towards - origin) < 1e-6:
        return None
    ys, xs = np.nonzero(mask_b)
    bounds = (xs.min() - r, ys.min() - r, xs.max() + r, ys.max() + r)
    pts = _line_samples(origin, towards, options.step_px, options.max_parallax_px, bounds)
    if len(pts) < 3:
        return None
    score = _weighted_ncc(ref, weights.astype(np.float32), _sample(img_b, pts, r))
    k = int(np.argmax(score))
    best = pts[k]
    if 0 < k < len(pts) - 1:  # parabola through the peak and its neighbours
        s0, s1, s2 = score[k - 1], score[k], score[k + 1]
        den = s0 - 2 * s1 + s2
        if den < 0:
            best = best + np.clip(0.5 * (s0 - s2) / den, -0.5, 0.5) * (pts[k + 1] - pts[k])
    return best, float(score[k])


def match_vertices(img_a: np.ndarray, img_b: np.ndarray, mask_a: np.ndarray, mask_b: np.ndarray,
                   points_a: np.ndarray, snap_b: np.ndarray, H_ab: np.ndarray, e_b: np.ndarray,
                   options: VertexOptions = VertexOptions()) -> VertexMatches:
    """Match A's object points along their epipolar lines in B (module docstring).

    Args:
        img_a, img_b: uint8 images.
        mask_a, mask_b: (H, W) bool silhouettes of the same object.
        points_a: (N, 2) candidate vertices in A (silhouette vertices, corners).
        snap_b: (M, 2) detected vertices and corners of B's object.
        H_ab: (3, 3) the object's plane homography; e_b: (3,) epipole in B.
    """
    H_ba = np.linalg.inv(H_ab)
    e_a = H_ba @ e_b
    xa, xb, sc = [], [], []
    for x in np.asarray(points_a, float).reshape(-1, 2):
        hit = _search(img_a, mask_a, img_b, mask_b, x, H_ab, e_b, options)
        if hit is None or hit[1] < options.min_ncc:
            continue
        y = hit[0]
        if len(snap_b):
            d = np.linalg.norm(snap_b - y, axis=1)
            if d.min() <= options.snap_px:
                y = snap_b[int(np.argmin(d))]
        back = _search(img_b, mask_b, img_a, mask_a, y, H_ba, e_a, options)
        if back is None or np.linalg.norm(back[0] - x) > options.back_px:
            continue
        xa.append(x)
        xb.append(y)
        sc.append(hit[1])
    z = np.zeros((0, 2))
    return VertexMatches(np.array(xa).reshape(-1, 2) if xa else z, np.array(xb).reshape(-1, 2) if xb else z.copy(),
                         np.array(sc))

