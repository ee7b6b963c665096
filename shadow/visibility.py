"""Exact linear-light visibility, with no sampling (docs/geometry.md §3, made exact in 3D).

For a plane pixel ``P`` and a light point ``L(mu)``, ``P`` is shadowed by a triangle
``(X_i, X_j, X_k)`` iff the segment ``L P`` crosses it. With oriented 4-vectors of
the view's projective frame (:mod:`shadow.frame`) that is, with ``N`` the
triangle's plane and ``s = sign(N . P)``:

    s det[L, P, X_i, X_j] >= 0,  s det[L, P, X_j, X_k] >= 0,  s det[L, P, X_k, X_i] >= 0,
    s (N . L) < 0                                  (L and P on opposite sides).

Every determinant is linear in ``L``, and ``L(mu) = (1 - mu) L_0 + mu L_1`` is linear
in ``mu``, so each condition is a half-line of ``mu`` and the triangle blocks an
interval of the light. The 2D orientation test of docs/geometry.md §3 is the projection of
the first three conditions; the fourth is what it lacks: it rejects occluders
behind the receiving plane and lights below an occluder, so one formula serves the
floor, the walls and a raised slab. The visibility of a pixel is one minus the
measure of the union of its intervals, divided by the light's length, and ``mu`` is
the uniform 3D parameter along the segment, so no map back from ``tau`` is needed.

For a convex object the light points hidden from ``P`` form one interval, so its
triangles merge by min/max; other objects keep one interval per triangle and the
union is taken by a sort and a running maximum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import ViewFrame
from .projective import cofactor4

__all__ = [
    "TriangleSet",
    "triangle_set",
    "occlusion_intervals",
    "convex_intervals",
    "pair_intervals",
    "sparse_visibility",
    "point_light_shadowed",
]

# The three edges of a triangle, in the orientation the test above uses.
_EDGES = ((0, 1), (1, 2), (2, 0))


@dataclass(frozen=True)
class TriangleSet:
    """Per-triangle linear functions of the pixel for one receiving plane.

    For a pixel ``p = (x, y, 1)`` and light parameter ``mu``, constraint ``c`` of
    triangle ``t`` is ``u + mu (w - u)`` with ``u = coef0[t, c] . p`` and
    ``w = coef1[t, c] . p`` (constraints 0-2 are the edges, 3 the opposite-side test,
    all already multiplied by the sign factor ``s`` except ``side``, see below).

    Attributes:
        edge0, edge1: (T, 3, 3) edge determinants at the light endpoints, as pixel covectors.
        plane_pix: (T, 3) ``N . P`` as a pixel covector.
        plane_light: (T, 2) ``N . L_0`` and ``N . L_1``.
    """

    edge0: np.ndarray
    edge1: np.ndarray
    plane_pix: np.ndarray
    plane_light: np.ndarray


def _plane_pixel_map(frame: ViewFrame, k: int) -> np.ndarray:
    """(4, 3) matrix M with ``P = M p`` for the point of plane k seen at pixel ``p``."""
    return np.vstack([np.eye(3), frame.plane_v[k][None, :]])


def triangle_set(frame: ViewFrame, k: int, triangles: np.ndarray) -> TriangleSet:
    """Precompute the pixel-linear coefficients of each triangle for receiving plane k.

    Args:
        frame: the view's frame.
        k: receiving plane index.
        triangles: (T, 3, 4) oriented scene points of the occluding triangles.
    """
    triangles = np.asarray(triangles, dtype=np.float64)
    m = _plane_pixel_map(frame, k)
    l0, l1 = frame.light_endpoints()
    edge0 = np.empty((len(triangles), 3, 3))
    edge1 = np.empty_like(edge0)
    for e, (i, j) in enumerate(_EDGES):
        # det[L, y, X_i, X_j] = g . y with y in slot 1.
        edge0[:, e] = cofactor4(np.broadcast_to(l0, triangles[:, i].shape), triangles[:, i], triangles[:, j], 1) @ m
        edge1[:, e] = cofactor4(np.broadcast_to(l1, triangles[:, i].shape), triangles[:, i], triangles[:, j], 1) @ m
    normal = cofactor4(triangles[:, 0], triangles[:, 1], triangles[:, 2], 3)
    return TriangleSet(edge0, edge1, normal @ m, np.stack([normal @ l0, normal @ l1], axis=1))


def _constraint_values(ts: TriangleSet, pixels_h: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Values at mu=0 and slopes of every triangle's four constraints, and the signs.

    One matrix product evaluates all the pixel covectors; the sign factor ``s``
    makes the edge tests read ``>= 0`` and the side test ``> 0`` for both windings.
    Arrays are laid out (T, P), one per constraint, so that the reductions over the
    four constraints are elementwise maxima of contiguous arrays.

    Returns:
        ``u`` and ``d``: lists of four (T, P) arrays; ``sign``: (T, P).
    """
    n = len(ts.plane_light)
    flat = _covectors(ts).reshape(-1, 3)
    # Broadcast multiply-adds, not a BLAS call: for these thin shapes a threaded
    # GEMM costs more in thread wake-ups than the arithmetic.
    vals = (flat[:, 0:1] * pixels_h[:, 0] + flat[:, 1:2] * pixels_h[:, 1] + flat[:, 2:3] * pixels_h[:, 2]).reshape(n, 7, -1)
    return _constraints(vals[:, 0], vals[:, 1], vals[:, 2], vals[:, 3], vals[:, 4], vals[:, 5], vals[:, 6],
                        ts.plane_light[:, 0:1], ts.plane_light[:, 1:2])


def _covectors(ts: TriangleSet) -> np.ndarray:
    """(T, 7, 3): each triangle's three edge covectors at L_0, at L_1, and its plane's, on pixels."""
    return np.concatenate([ts.edge0, ts.edge1, ts.plane_pix[:, None, :]], axis=1)


def _constraints(e0, e1, e2, f0, f1, f2, side, light0, light1):
    """The four constraints' values at mu = 0 and slopes, and the sign, from the covector values
    (edges at L_0: ``e``, at L_1: ``f``; the triangle plane's ``side``; ``N . L_0``, ``N . L_1``)."""
    sign = np.sign(side)
    u = [e0 * sign, e1 * sign, e2 * sign]
    d = [f0 * sign - u[0], f1 * sign - u[1], f2 * sign - u[2]]
    u.append(-sign * light0)
    d.append(-sign * light1 - u[3])
    return u, d, sign


def pair_intervals(ts: TriangleSet, pixels_h: np.ndarray, tri: np.ndarray, pix: np.ndarray,
                   mu0: float, mu1: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`occlusion_intervals` for chosen (triangle, pixel) pairs only: (N,) ``lo`` and ``hi``.

    Args:
        tri, pix: (N,) indices into the triangles of ``ts`` and into ``pixels_h``.
    """
    cov = _covectors(ts)[tri]                     # (N, 7, 3)
    vals = np.einsum("nij,nj->ni", cov, pixels_h[pix])
    u, d, _ = _constraints(*(vals[:, c] for c in range(7)), ts.plane_light[tri, 0], ts.plane_light[tri, 1])
    return _interval_from_constraints(u, d, mu0, mu1)


def sparse_visibility(pixel: np.ndarray, lo: np.ndarray, hi: np.ndarray, n_pixels: int,
                      mu0: float, mu1: float) -> np.ndarray:
    """(n_pixels,) visible fraction of the light from intervals given as (pixel, lo, hi) triples.

    The union per pixel is a sort by (pixel, lo) and a running maximum of ``hi``; the
    running maximum is kept within each pixel's run by offsetting every value by twice
    the pixel's index, after the ends are mapped from [mu0, mu1] onto [0, 1] (a light
    range may extend the segment beyond its ends).
    """
    vis = np.ones(n_pixels)
    hit = hi > lo
    pixel = pixel[hit]
    lo, hi = (lo[hit] - mu0) / (mu1 - mu0), (hi[hit] - mu0) / (mu1 - mu0)
    if not len(pixel):
        return vis
    order = np.lexsort((lo, pixel))
    pixel, lo, hi = pixel[order], lo[order], hi[order]
    offset = 2.0 * pixel
    reach = np.maximum.accumulate(hi + offset) - offset
    before = np.empty_like(reach)
    before[0] = -np.inf
    before[1:] = np.where(pixel[1:] == pixel[:-1], reach[:-1], -np.inf)
    extra = np.clip(hi - np.maximum(lo, before), 0.0, None)
    covered = np.bincount(pixel, weights=extra, minlength=n_pixels)
    return np.clip(1.0 - covered, 0.0, 1.0)


def _interval_from_constraints(u: list[np.ndarray], d: list[np.ndarray], mu0: float, mu1: float) -> tuple[np.ndarray, np.ndarray]:
    """Intersect the half-lines ``u_c + mu d_c >= 0`` (the last one strict) with [mu0, mu1].

    Args:
        u, d: per constraint, arrays of one shape: values at mu = 0 and slopes.

    Returns:
        ``lo`` and ``hi`` of that shape; empty intervals are ``lo == hi == mu0``.
    """
    lo = np.full(u[0].shape, mu0)
    hi = np.full(u[0].shape, mu1)
    dead = np.zeros(u[0].shape, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for c, (uc, dc) in enumerate(zip(u, d)):
            root = -uc / dc
            np.maximum(lo, np.where(dc > 0, root, -np.inf), out=lo)
            np.minimum(hi, np.where(dc < 0, root, np.inf), out=hi)
            # A constant constraint is all or nothing (strict for the side test).
            dead |= (dc == 0) & ((uc <= 0) if c == 3 else (uc < 0))
    empty = dead | ~(hi > lo)
    lo[empty] = mu0
    hi[empty] = mu0
    return lo, hi


def occlusion_intervals(ts: TriangleSet, pixels_h: np.ndarray, mu0: float, mu1: float) -> tuple[np.ndarray, np.ndarray]:
    """The interval of ``mu`` in [mu0, mu1] over which each triangle hides the light from each pixel.

    Args:
        ts: coefficients from :func:`triangle_set`.
        pixels_h: (P, 3) homogeneous pixels of the receiving plane.

    Returns:
        (T, P) ``lo`` and (T, P) ``hi``; empty intervals have ``lo == hi == mu0``.
        A pixel on a triangle's own plane (sign 0) is never hidden by it: its side
        test is ``0 > 0``.
    """
    u, d, _ = _constraint_values(ts, pixels_h)
    return _interval_from_constraints(u, d, mu0, mu1)


def convex_intervals(
    ts: TriangleSet, pixels_h: np.ndarray, mu0: float, mu1: float, chunk: int = 8192
) -> tuple[np.ndarray, np.ndarray]:
    """The occluded interval of one convex object per pixel: (P,) ``lo`` and ``hi``.

    A convex object hides one interval of the light from any point (the light
    segment meets the cone from the point over a convex set in a convex set), so
    its triangles' intervals merge by their extremes. Pixels are processed in
    chunks to bound memory. Other objects keep one interval per triangle
    (:func:`pair_intervals`), united by :func:`sparse_visibility`.
    """
    parts_lo, parts_hi = [np.empty(0)], [np.empty(0)]
    for start in range(0, len(pixels_h), chunk):
        lo, hi = occlusion_intervals(ts, pixels_h[start : start + chunk], mu0, mu1)
        hit = hi > lo
        lo = np.where(hit, lo, np.inf).min(axis=0)
        hi = np.where(hit, hi, -np.inf).max(axis=0)
        empty = ~(hi > lo)
        parts_lo.append(np.where(empty, mu0, lo))
        parts_hi.append(np.where(empty, mu0, hi))
    return np.concatenate(parts_lo), np.concatenate(parts_hi)


def point_light_shadowed(ts: TriangleSet, pixels_h: np.ndarray, mu: float) -> np.ndarray:
    """(P,) True where some triangle hides the single light point ``L(mu)`` (a hard shadow)."""
    u, d, sign = _constraint_values(ts, pixels_h)
    inside = (sign != 0) & (u[3] + mu * d[3] > 0)
    for c in range(3):
        inside &= u[c] + mu * d[c] >= 0
    return inside.any(axis=0)
