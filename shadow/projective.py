"""Homogeneous-coordinate helpers for the plane P^2 and space P^3.

Points are ``(x, y)`` pixels with pixel centres at integers. A homogeneous image
point is ``(x, y, 1)``; lines are 3-vectors ``l`` with ``l . x = 0``. Nothing here
divides by a homogeneous ``w`` unless the function says so: epipoles and pencil
points may lie at infinity.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "right_singular",
    "homogeneous",
    "euclidean",
    "line_through",
    "intersect_lines",
    "normalize_line",
    "apply_homography",
    "cofactor4",
    "hartley_normalization",
    "cross_matrix",
    "cross2",
    "signed_area",
    "triangulate_polygon",
    "resampling",
]


def homogeneous(points: np.ndarray) -> np.ndarray:
    """Append w = 1.

    Args:
        points: (..., 2) pixel coordinates.

    Returns:
        (..., 3) homogeneous points.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 2:
        raise ValueError(f"expected (..., 2) points, got shape {points.shape}")
    ones = np.ones(points.shape[:-1] + (1,), dtype=np.float64)
    return np.concatenate([points, ones], axis=-1)


def euclidean(points_h: np.ndarray) -> np.ndarray:
    """Divide by w. Points at infinity give inf/nan: call only on finite points.

    Args:
        points_h: (..., 3) homogeneous points.

    Returns:
        (..., 2) pixel coordinates.
    """
    points_h = np.asarray(points_h, dtype=np.float64)
    return points_h[..., :2] / points_h[..., 2:3]


def line_through(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Line through two homogeneous points (either may be at infinity).

    Args:
        p, q: (..., 3) homogeneous points.

    Returns:
        (..., 3) lines ``p x q``.
    """
    return np.cross(p, q)


def intersect_lines(line: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Meeting point of two lines, homogeneous (at infinity for parallel lines)."""
    return np.cross(line, m)


def normalize_line(line: np.ndarray) -> np.ndarray:
    """Scale lines so that ``(a, b)`` is a unit normal: ``line . x`` is then a distance in pixels."""
    line = np.asarray(line, dtype=np.float64)
    n = np.linalg.norm(line[..., :2], axis=-1, keepdims=True)
    return line / np.where(n > 0, n, 1.0)


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (N, 2) pixels through a 3x3 homography; returns (N, 2) pixels."""
    return euclidean(homogeneous(points) @ np.asarray(H, dtype=np.float64).T)


def _det3(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Determinant of the 3x3 matrix with rows a, b, c (each (..., 3)), written out."""
    return (
        a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
        - a[..., 1] * (b[..., 0] * c[..., 2] - b[..., 2] * c[..., 0])
        + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0])
    )


def cofactor4(a: np.ndarray, b: np.ndarray, c: np.ndarray, slot: int) -> np.ndarray:
    """The 4-vector ``g`` with ``det`` of the rows (a, b, c with ``y`` inserted at ``slot``) ``= g . y``.

    This is the generalised cross product of three points of P^3: for ``slot = 3``
    it is the plane through a, b, c. Laplace expansion along the inserted row:
    ``g_j = (-1)^(slot + j) det(minor of a, b, c without column j)``, with the 3x3
    minors written out (``np.linalg.det`` on stacks of tiny matrices is slower than
    the arithmetic).

    Args:
        a, b, c: (..., 4) homogeneous points of P^3.
        slot: 0..3, the row the free vector ``y`` occupies.

    Returns:
        (..., 4) coefficient vectors.
    """
    a, b, c = np.broadcast_arrays(
        np.asarray(a, np.float64), np.asarray(b, np.float64), np.asarray(c, np.float64)
    )
    out = np.empty(a.shape, dtype=np.float64)
    for col in range(4):
        keep = [k for k in range(4) if k != col]
        out[..., col] = (-1.0) ** (slot + col) * _det3(a[..., keep], b[..., keep], c[..., keep])
    return out


def hartley_normalization(points: np.ndarray) -> np.ndarray:
    """Similarity T moving the centroid to 0 and the mean distance to sqrt(2) (Hartley 1997).

    Args:
        points: (N, 2) pixels.

    Returns:
        (3, 3) matrix acting on homogeneous points.
    """
    points = np.asarray(points, dtype=np.float64)
    centre = points.mean(axis=0)
    spread = np.sqrt(((points - centre) ** 2).sum(axis=1)).mean()
    scale = np.sqrt(2.0) / spread if spread > 0 else 1.0
    return np.array(
        [[scale, 0.0, -scale * centre[0]], [0.0, scale, -scale * centre[1]], [0.0, 0.0, 1.0]]
    )


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """``[v]_x``, the 3x3 matrix with ``[v]_x w = v x w``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the cross product of (..., 2) vectors: ``a_x b_y - a_y b_x``."""
    a, b = np.asarray(a), np.asarray(b)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def signed_area(poly: np.ndarray) -> float:
    """Signed area of an (N, 2) polygon (shoelace), positive when its corners turn with
    ``cross2 > 0`` (:func:`triangulate_polygon`'s orientation)."""
    P = np.asarray(poly, float).reshape(-1, 2)
    return 0.5 * float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))


def triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """(V - 2, 3) vertex indices of triangles covering the simple polygon ``poly`` exactly.

    Ear clipping (Meisters 1975). Written here because nothing in the stack triangulates
    a non-convex polygon with its own edges kept (``scipy.spatial.Delaunay`` and
    ``cv2.Subdiv2D`` triangulate the points' hull and would bridge the outline's notches).
    A polygon that is not simple (a self-touching outline, which ``cv2.approxPolyDP`` can
    produce) may get triangles that overlap or leave it; a light leak or a spurious
    patch of shadow there, never a crash.
    """
    P = np.asarray(poly, float).reshape(-1, 2)
    if signed_area(P) < 0:
        order = list(range(len(P)))[::-1]
    else:
        order = list(range(len(P)))
    tris = []
    while len(order) > 3:
        n = len(order)
        for i in range(n):
            a, b, c = order[i - 1], order[i], order[(i + 1) % n]
            if cross2(P[b] - P[a], P[c] - P[b]) <= 0:
                continue  # reflex (or flat) corner: not an ear
            others = [j for j in order if j not in (a, b, c)]
            if others and _inside_triangle(P[others], P[a], P[b], P[c]).any():
                continue
            tris.append((a, b, c))
            del order[i]
            break
        else:
            break  # no ear: not a simple polygon
    if len(order) == 3 and cross2(P[order[1]] - P[order[0]], P[order[2]] - P[order[1]]) > 0:
        tris.append(tuple(order))
    return np.array(tris, np.int64).reshape(-1, 3)


def _inside_triangle(pts: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N,) bool: points inside or on the counter-clockwise triangle abc."""
    def side(p, q):
        return (q[0] - p[0]) * (pts[:, 1] - p[1]) - (q[1] - p[1]) * (pts[:, 0] - p[0])
    return (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)


def right_singular(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values and right singular vectors ``(s, vt)`` of ``a`` (..., M, N), with ``vt`` (..., N, N).

    ``np.linalg.svd``'s default also builds the full (M, M) left factor, which for a
    tall least-squares system (a homography from a thousand matches: M = 2000) costs
    far more than the answer (BENCHMARKS.md §7e: 404 ms against 1 ms thin). The thin
    factorisation gives the same ``vt`` when M >= N; for fewer rows than columns the
    full one is needed, since the null vectors are then the rows thin SVD leaves out.
    """
    a = np.asarray(a)
    _, s, vt = np.linalg.svd(a, full_matrices=a.shape[-2] < a.shape[-1])
    return s, vt


def resampling(scale: float) -> np.ndarray:
    """(3, 3) the map from an image's pixels to those of its copy resized by ``scale``,
    pixel centres at integers: ``x' = scale (x + 0.5) - 0.5``."""
    return np.array([[scale, 0.0, 0.5 * scale - 0.5], [0.0, scale, 0.5 * scale - 0.5], [0.0, 0.0, 1.0]])
