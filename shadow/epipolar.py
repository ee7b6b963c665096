"""Epipole from plane parallax, the fundamental matrix, and relative affine structure.

docs/geometry.md §4: every off-plane match gives the parallax line ``x_b x H_ab x_a`` through
the epipole ``e_b`` (the image of C_A in view B). The epipole is kept homogeneous
end to end: a rectified pair has it at infinity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .failure import Failed
from .projective import cross_matrix, homogeneous, normalize_line, right_singular

__all__ = [
    "Epipole",
    "parallax_lines",
    "fit_epipole",
    "fundamental_from_plane",
    "relative_affine_structure",
    "parallax_px",
    "epipolar_residuals_px",
]


@dataclass(frozen=True)
class Epipole:
    """A least-squares epipole and how well the parallax lines agree on it.

    Attributes:
        e: (3,) homogeneous epipole, unit norm (sign not yet oriented).
        residuals_px: (N,) distance of each line's point to the epipole's line through it,
            in pixels (the perpendicular distance of the measured point from the
            epipolar line through ``H x_a`` and ``e``).
        conditioning: ratio of the two smallest singular values of the (weighted) line
            stack: 0 when the lines meet in one point, near 1 when they do not pin the
            epipole down (0 for two lines, which always meet).
    """

    e: np.ndarray
    residuals_px: np.ndarray
    conditioning: float


def parallax_lines(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """Parallax lines ``x_b x (H_ab x_a)`` in view B, (N, 3), unit normals.

    Args:
        H_ab: (3, 3) plane homography A -> B.
        x_a, x_b: (N, 2) matched off-plane points.
    """
    mapped = homogeneous(x_a) @ np.asarray(H_ab).T
    mapped = mapped / mapped[:, 2:3]
    return normalize_line(np.cross(homogeneous(x_b), mapped))


def parallax_px(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """Length of each point's plane parallax ``|x_b - H_ab x_a|`` in pixels, (N,)."""
    mapped = homogeneous(x_a) @ np.asarray(H_ab).T
    return np.linalg.norm(mapped[:, :2] / mapped[:, 2:3] - np.asarray(x_b, dtype=np.float64), axis=1)


def fit_epipole(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, weights: np.ndarray | None = None) -> Epipole | Failed:
    """Least-squares meeting point of the parallax lines (homogeneous; may be at infinity).

    Args:
        H_ab: (3, 3) plane homography A -> B.
        x_a, x_b: (N, 2) matched points off the plane, N >= 2.
        weights: optional (N,) non-negative weights; default: each point's parallax in px,
            capped at twice the median.

    Returns:
        :class:`Epipole` in view B, or :class:`Failed`.
    """
    x_a = np.asarray(x_a, dtype=np.float64)
    x_b = np.asarray(x_b, dtype=np.float64)
    if len(x_a) < 2:
        return Failed(f"{len(x_a)} off-plane correspondences, the epipole needs at least 2")
    par = parallax_px(H_ab, x_a, x_b)
    if np.count_nonzero(par > 0.5) < 2:
        return Failed(f"only {np.count_nonzero(par > 0.5)} points have plane parallax above 0.5 px; the epipole needs 2")
    lines = parallax_lines(H_ab, x_a, x_b)
    # A line through two points px apart errs in angle by about sigma / parallax, so
    # its distance to the epipole errs in proportion to 1 / parallax: weight by the
    # parallax, capped at twice the median so that one long mismatch cannot dominate
    # (measured on 40 draws with 25% outliers: mean angle error 0.15 deg, against 0.23
    # uncapped and 0.25 equal), and drop points with almost none: their direction is noise.
    usable = par > 0.5
    if weights is None:
        w = np.minimum(par, 2.0 * np.median(par[usable]))
    else:
        w = np.asarray(weights, dtype=np.float64)
    w = np.where(usable, w, 0.0)
    s, vt = right_singular(lines * w[:, None])
    e = vt[-1]
    # How far the lines are from meeting in one point: 0 when they do; two lines always do.
    conditioning = s[2] / s[1] if len(s) == 3 and s[1] > 0 else 0.0
    return Epipole(e=e, residuals_px=epipolar_residuals_px(H_ab, x_a, x_b, e), conditioning=float(conditioning))


def epipolar_residuals_px(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """Distance of x_b from the line through H_ab x_a and e_b, in pixels."""
    mapped = homogeneous(x_a) @ np.asarray(H_ab).T
    lines = normalize_line(np.cross(mapped, e_b))
    return np.abs((lines * homogeneous(x_b)).sum(axis=1))


def fundamental_from_plane(H_ab: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """``F = [e_b]_x H_ab`` (Hartley & Zisserman eq. 13.3), with ``x_b^T F x_a = 0``."""
    F = cross_matrix(e_b) @ np.asarray(H_ab, dtype=np.float64)
    return F / np.linalg.norm(F)


def relative_affine_structure(H_ab: np.ndarray, e_b: np.ndarray, x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """``gamma`` with ``x_b ~ H_ab x_a + gamma e_b`` for ``x_a = (x, y, 1)`` (Shashua & Navab 1996).

    Solved in least squares from ``x_b x (H x_a + gamma e_b) = 0``:
    ``gamma = -(u . v) / (v . v)`` with ``u = x_b x H x_a`` and ``v = x_b x e_b``
    (docs/geometry.md §2 writes the same in view A with ``c = -gamma``).

    Args:
        H_ab: (3, 3) plane homography A -> B.
        e_b: (3,) epipole in B.
        x_a, x_b: (N, 2) matches.

    Returns:
        (N,) gamma; 0 on the plane, its sign tells the side of the plane once
        ``H_ab`` and ``e_b`` are oriented.
    """
    xb = homogeneous(x_b)
    u = np.cross(xb, homogeneous(x_a) @ np.asarray(H_ab).T)
    v = np.cross(xb, np.broadcast_to(e_b, xb.shape))
    vv = (v * v).sum(axis=1)
    return -(u * v).sum(axis=1) / np.where(vv > 0, vv, np.inf)
