"""Plane homographies from point correspondences (Hartley & Zisserman, Alg. 4.2).

Robust fitting with outliers (USAC/MAGSAC) lives in ``detectors``; this module is
the exact, normalised DLT on inlier correspondences, and the checks that tell a
degenerate point set from a good one.
"""

from __future__ import annotations

import itertools

import numpy as np

from .failure import Failed
from .projective import hartley_normalization, homogeneous, right_singular

__all__ = [
    "fit_homography",
    "collinear_triples",
    "orient_homography",
    "transfer_error",
    "height_ratio_from_intrinsics",
    "focal_from_square",
    "focal_from_squares",
]

# A reference point closer than this (px) to the line through two others counts as
# collinear with them: a 4-point homography through such a triple is ill-posed.
COLLINEAR_TOLERANCE_PX = 1.0


def _triangle_height(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
    """Smallest height of triangle pqr in pixels (0 for collinear points)."""
    area2 = abs((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    longest = max(np.linalg.norm(q - p), np.linalg.norm(r - q), np.linalg.norm(p - r))
    return area2 / longest if longest > 0 else 0.0


def collinear_triples(points: np.ndarray, tol_px: float = COLLINEAR_TOLERANCE_PX) -> list[tuple[int, int, int]]:
    """Index triples of (N, 2) points that lie within ``tol_px`` of one line."""
    points = np.asarray(points, dtype=np.float64)
    return [
        (i, j, k)
        for i, j, k in itertools.combinations(range(len(points)), 3)
        if _triangle_height(points[i], points[j], points[k]) < tol_px
    ]


def _spread_subset(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to k well-spread points (greedy farthest-point sampling)."""
    chosen = [int(np.argmin(points[:, 0] + points[:, 1]))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < min(k, len(points)):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.array(chosen)


def _has_general_quadruple(points: np.ndarray, tol_px: float) -> bool:
    """True if some 4 of the points have no 3 collinear (a homography needs that).

    Large sets are first thinned to 12 well-spread points: a general quadruple
    among them is enough, and 495 quadruples are cheap to check.
    """
    points = points[_spread_subset(points, 12)]
    for quad in itertools.combinations(range(len(points)), 4):
        sub = points[list(quad)]
        if all(_triangle_height(*sub[list(t)]) >= tol_px for t in itertools.combinations(range(4), 3)):
            return True
    return False


def fit_homography(src: np.ndarray, dst: np.ndarray, tol_px: float = COLLINEAR_TOLERANCE_PX) -> np.ndarray | Failed:
    """Normalised DLT homography ``H`` with ``dst ~ H src``.

    Args:
        src: (N, 2) pixels in the source view, N >= 4.
        dst: (N, 2) matching pixels in the destination view.
        tol_px: collinearity tolerance for the degeneracy check.

    Returns:
        (3, 3) homography scaled to unit Frobenius norm and oriented so that
        ``(H src~)_w > 0`` (see :func:`orient_homography`), or :class:`Failed`.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2:
        raise ValueError(f"expected two (N, 2) arrays of equal shape, got {src.shape} and {dst.shape}")
    if len(src) < 4:
        return Failed(f"{len(src)} correspondences, a homography needs at least 4")
    for name, pts in (("source", src), ("destination", dst)):
        if not _has_general_quadruple(pts, tol_px):
            return Failed(f"{name} points are degenerate: no 4 of them with no 3 collinear")
    t_src, t_dst = hartley_normalization(src), hartley_normalization(dst)
    a = homogeneous(src) @ t_src.T
    b = homogeneous(dst) @ t_dst.T
    zeros = np.zeros_like(a)
    rows_u = np.concatenate([zeros, -b[:, 2:3] * a, b[:, 1:2] * a], axis=1)
    rows_v = np.concatenate([b[:, 2:3] * a, zeros, -b[:, 0:1] * a], axis=1)
    s, vt = right_singular(np.concatenate([rows_u, rows_v], axis=0))
    if s[7] < 1e-10 * s[0]:
        return Failed("correspondences leave the homography underdetermined")
    h = np.linalg.inv(t_dst) @ vt[-1].reshape(3, 3) @ t_src
    return orient_homography(h / np.linalg.norm(h), src)


def orient_homography(H: np.ndarray, src: np.ndarray) -> np.ndarray:
    """Flip the sign of ``H`` so that it maps visible plane points to positive w.

    Visible points lie in front of both cameras, so the exact (metric) homography
    maps ``(x, y, 1)`` to a positive multiple of ``(x', y', 1)``. Oriented projective
    geometry downstream (which side of a plane a point is on) relies on this.

    Args:
        H: (3, 3) homography, src -> dst.
        src: (N, 2) source pixels known to lie on the plane.
    """
    w = homogeneous(np.asarray(src, dtype=np.float64)) @ np.asarray(H)[2]
    return -H if np.median(w) < 0 else H


def transfer_error(H: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Per-point transfer error ``|H src - dst|`` in destination pixels, (N,)."""
    mapped = homogeneous(src) @ np.asarray(H).T
    return np.linalg.norm(mapped[:, :2] / mapped[:, 2:3] - dst, axis=1)


def _transfer_jacobian(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(M, 2, 9): derivative of the transfer of points x (M, 2) by H with respect to H's entries."""
    xt = homogeneous(x)
    w = xt @ H[2]
    u, v = (xt @ H[0]) / w, (xt @ H[1]) / w
    J = np.zeros((len(x), 2, 9))
    J[:, 0, 0:3] = xt / w[:, None]
    J[:, 0, 6:9] = -(u / w)[:, None] * xt
    J[:, 1, 3:6] = xt / w[:, None]
    J[:, 1, 6:9] = -(v / w)[:, None] * xt
    return J


def transfer_leverage(H: np.ndarray, src: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Leverage of query points in the transfer by a homography fitted to ``src``, (M,).

    First order, a point transferred by the least-squares ``H`` varies by ``lev``
    times the variance of one measured point, per coordinate: the regression's
    prediction interval widens by ``sqrt(1 + lev)`` (H&Z §5.2.6 for the covariance of
    ``H``). Small inside a well-spread set of points, large where the transfer
    extrapolates or the points are nearly degenerate. Computed in Hartley-normalised
    coordinates, to which it is invariant.
    """
    src, query = np.asarray(src, dtype=np.float64), np.asarray(query, dtype=np.float64)
    T = hartley_normalization(src)
    Hn = np.asarray(H) @ np.linalg.inv(T)
    Hn = Hn / np.linalg.norm(Hn)
    J = _transfer_jacobian(Hn, _apply_similarity(T, src))
    A = np.einsum("mki,mkj->ij", J, J)
    Jq = _transfer_jacobian(Hn, _apply_similarity(T, query))
    return np.einsum("mki,ij,mkj->m", Jq, np.linalg.pinv(A, rcond=1e-12), Jq) / 2.0


def _apply_similarity(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = homogeneous(x) @ T.T
    return y[:, :2] / y[:, 2:3]


def height_ratio_from_intrinsics(H_ab: np.ndarray, K_a: np.ndarray, K_b: np.ndarray) -> float:
    """``rho = h_B / h_A`` from a plane homography and both cameras' intrinsics (docs/geometry.md §2).

    ``Hhat = K_b^-1 H_ab K_a`` is ``lambda (R + t n^T / d)``; its middle singular value
    is ``|lambda|`` and its determinant ``lambda^3 (1 + n^T R^T t / d) = lambda^3 rho``,
    so ``rho = det(Hhat) / sigma_2(Hhat)^3`` for an oriented ``H_ab`` (lambda > 0).

    Args:
        H_ab: (3, 3) oriented homography A -> B of the base plane.
        K_a, K_b: (3, 3) intrinsics.
    """
    Hhat = np.linalg.inv(K_b) @ np.asarray(H_ab, dtype=np.float64) @ np.asarray(K_a, dtype=np.float64)
    sigma = np.linalg.svd(Hhat, compute_uv=False)
    return float(np.linalg.det(Hhat) / sigma[1] ** 3)


_UNIT_SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def focal_from_square(corners: np.ndarray, principal_point: np.ndarray) -> float:
    """The focal length (px) that makes a square's image a square: ``nan`` if none does.

    ``G``, the homography from the unit square to its four image corners (taken
    relative to the principal point), is ``K [r1 r2 t]`` up to scale. With square
    pixels, no skew and the principal point known, ``K^-T K^-1`` is ``diag(w, w, 1)``
    with ``w = 1 / f^2``, and ``r1 . r2 = 0``, ``|r1| = |r2|`` give two linear equations
    in ``w`` (Zhang's plane calibration with one unknown), solved in least squares.
    A square seen head-on carries no perspective and gives ``nan`` (``w <= 0``) or a
    meaningless f; callers take the median of several.

    Args:
        corners: (4, 2) the square's corners in order around it (either orientation).
        principal_point: (2,) pixels.
    """
    G = fit_homography(_UNIT_SQUARE, np.asarray(corners, np.float64) - np.asarray(principal_point, np.float64),
                       tol_px=1e-9)  # the unit square's own sides are 1 long: no pixel tolerance applies
    if isinstance(G, Failed):
        return float("nan")
    h1, h2 = G[:, 0], G[:, 1]
    A = np.array([h1[0] * h2[0] + h1[1] * h2[1], h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2])
    b = -np.array([h1[2] * h2[2], h1[2] ** 2 - h2[2] ** 2])
    w = float(A @ b / max(A @ A, 1e-300))
    return 1.0 / np.sqrt(w) if w > 0 else float("nan")


def focal_from_squares(squares: np.ndarray, principal_point: np.ndarray) -> tuple[float, float]:
    """``(median f, relative spread)`` over the squares of one view (:func:`focal_from_square`),
    the spread being the interquartile range over the median; ``(nan, nan)`` if none gives one."""
    fs = np.array([focal_from_square(c, principal_point) for c in squares])
    fs = fs[np.isfinite(fs)]
    if not len(fs):
        return float("nan"), float("nan")
    q1, med, q3 = np.percentile(fs, [25, 50, 75])
    return float(med), float((q3 - q1) / med)
