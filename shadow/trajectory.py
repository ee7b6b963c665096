"""Shadow trajectories of object points as a point light moves along the baseline.

Two constructions:

- the closed form (docs/geometry.md §2): ``s_X(tau) ~ x + tau c_X e`` with
  ``tau(mu) = mu rho / (1 - mu (1 - rho))``; one ``tau`` is the same light for every
  point. In the view frame it is the central projection of ``X`` from ``L(mu)`` onto
  the receiving plane, which also covers other planes and clipping;
- the paper's edge propagation (§3.1-3.2, properties i and ii): given every
  vertex's shadow ``X'`` under the light at the other camera and one vertex's
  shadow ``B''`` under an intermediate light, each edge's shadow line passes
  through ``B''`` and the fixed point where the edge's line meets the shadow of
  that line, and meets the next vertex's trajectory ``C C'`` at ``C''``.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from .frame import ViewFrame
from .projective import homogeneous, line_through

__all__ = [
    "tau_from_mu",
    "mu_from_tau",
    "closed_form_shadow",
    "project_from_light",
    "clip_polygon",
    "shadow_polygon",
    "propagate_edges",
]


def tau_from_mu(mu: np.ndarray | float, rho: float) -> np.ndarray:
    """``tau = mu rho / (1 - mu (1 - rho))`` (docs/geometry.md §2); monotone for rho > 0."""
    mu = np.asarray(mu, dtype=np.float64)
    return mu * rho / (1.0 - mu * (1.0 - rho))


def mu_from_tau(tau: np.ndarray | float, rho: float) -> np.ndarray:
    """Inverse of :func:`tau_from_mu`: ``mu = tau / (rho + tau (1 - rho))``."""
    tau = np.asarray(tau, dtype=np.float64)
    return tau / (rho + tau * (1.0 - rho))


def closed_form_shadow(x_own: np.ndarray, c: np.ndarray, e_own: np.ndarray, tau: float) -> np.ndarray:
    """Homogeneous shadows ``x + tau c e`` on the base plane, (N, 3) (docs/geometry.md §2).

    Args:
        x_own: (N, 2) object points in this view.
        c: (N,) their relative affine structure in the sign of docs/geometry.md §2 (``c = -gamma``).
        e_own: (3,) oriented epipole in this view (image of the other camera).
        tau: light parameter; 0 is the own camera, 1 the other.
    """
    return homogeneous(x_own) + tau * np.asarray(c)[:, None] * np.asarray(e_own)[None, :]


def project_from_light(points: np.ndarray, plane: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Central projection from ``light`` onto ``plane``: ``(plane.L) X - (plane.X) L``, (N, 4).

    The result is a positive multiple of the metric point when ``X`` lies between
    the light and the plane; its first three coordinates are its image in this view.
    """
    points = np.asarray(points, dtype=np.float64)
    return (plane @ light) * points - (points @ plane)[:, None] * light[None, :]


def clip_polygon(polygon: np.ndarray, covector: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Sutherland-Hodgman clip of an (M, D) polygon of homogeneous points to ``covector . X >= floor``.

    Interpolating oriented vectors with positive weights stays on the real segment
    (all points are in front of the own camera), so this is exact. Scene points
    (D = 4) are clipped here, and image points (D = 3) by :mod:`shadow.plane_occluders`
    and the shadow reaches of :mod:`shadow.render`.
    """
    values = polygon @ covector - floor
    out = []
    m = len(polygon)
    for i in range(m):
        p, q = polygon[i], polygon[(i + 1) % m]
        fp, fq = values[i], values[(i + 1) % m]
        if fp >= 0:
            out.append(p)
        if (fp >= 0) != (fq >= 0):
            out.append(p + (fp / (fp - fq)) * (q - p))
    return np.array(out).reshape(-1, np.shape(polygon)[1])


def shadow_polygon(frame: ViewFrame, k: int, polygon: np.ndarray, mu: float) -> np.ndarray:
    """The image (M', 2) of the shadow that a convex scene polygon casts on plane k under ``L(mu)``.

    The polygon is first clipped to the part that can cast a shadow: in front of
    the plane, and below the light (where the projection is a real point beyond
    the occluder); what remains projects to a bounded convex polygon.

    Args:
        polygon: (M, 3 or more, 4) oriented scene points of one face.

    Returns:
        (M', 2) pixels, possibly empty (M' = 0).
    """
    plane = frame.plane_vector(k)
    light = frame.light(mu)
    part = clip_polygon(np.asarray(polygon, dtype=np.float64), plane, 0.0)
    if len(part) < 3:
        return np.empty((0, 2))
    # The shadow point's w is linear in X: keep w >= a tiny positive floor so that
    # points near the light's height project far away instead of through infinity.
    lam = plane @ light
    w_covector = lam * np.array([0.0, 0.0, 1.0, 0.0]) - light[2] * plane
    part = clip_polygon(part, w_covector, 1e-9 * abs(lam))
    if len(part) < 3:
        return np.empty((0, 2))
    shadow = project_from_light(part, plane, light)
    return shadow[:, :2] / shadow[:, 2:3]


def propagate_edges(
    x: np.ndarray,
    x_far: np.ndarray,
    base: np.ndarray,
    edges: np.ndarray,
    seed: int,
    seed_shadow: np.ndarray,
) -> np.ndarray:
    """The paper's edge propagation (§3.2) of one light's shadow over an object graph.

    From the known vertices, each step takes the edge to an unknown vertex whose
    shadow line meets that vertex's trajectory at the widest angle (a best-first
    search with a heap, so a mesh of E edges costs O(E log E) per light).

    Args:
        x: (V, 2) object vertices in this view.
        x_far: (V, 2) their shadows under the light at the other camera (``X'``).
        base: (V,) True for vertices on the plane (their shadow is themselves).
        edges: (E, 2) vertex index pairs of object edges.
        seed: a non-base vertex whose shadow ``seed_shadow`` is known (``B''``).
        seed_shadow: (2,) pixels.

    Returns:
        (V, 2) shadows of every reachable vertex under the same light; NaN where
        no edge chain reaches a vertex.
    """
    xh, farh = homogeneous(x), homogeneous(x_far)
    out = np.full((len(x), 2), np.nan)
    out[base] = x[base]
    out[seed] = seed_shadow
    trajectories = line_through(xh, farh)
    neighbours: dict[int, list[int]] = {}
    for i, j in np.asarray(edges):
        neighbours.setdefault(int(i), []).append(int(j))
        neighbours.setdefault(int(j), []).append(int(i))
    known = set(np.flatnonzero(base).tolist()) | {seed}
    heap: list[tuple[float, int, int, int]] = []
    counter = 0

    def push_from(src: int) -> None:
        nonlocal counter
        if base[src]:
            return  # a base vertex is its own pencil point: it fixes no other vertex
        for dst in neighbours.get(src, ()):
            if dst in known:
                continue
            step = _propagation_step(xh, farh, trajectories, out[src], src, dst)
            if step is not None:
                counter += 1
                heapq.heappush(heap, (-step[0], counter, dst, src))
                candidates[(src, dst)] = step[1]

    candidates: dict[tuple[int, int], np.ndarray] = {}
    push_from(seed)
    while heap:
        _, _, dst, src = heapq.heappop(heap)
        if dst in known:
            continue
        out[dst] = candidates[(src, dst)]
        known.add(dst)
        push_from(dst)
    return out


def _cross3(a, b) -> tuple[float, float, float]:
    """3-vector cross product on plain floats: this loop runs per light and edge, where
    numpy's ``cross`` costs more in overhead than the arithmetic."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _propagation_step(xh, farh, trajectories, src_shadow, src: int, dst: int):
    """(score, shadow of dst) from edge src -> dst (property ii), or None when ill-posed."""
    # The shadows of edge line x_src x_dst all pass through the point where that line
    # meets its shadow under the far light.
    pencil = _cross3(_cross3(xh[src], xh[dst]), _cross3(farh[src], farh[dst]))
    shadow_line = _cross3((src_shadow[0], src_shadow[1], 1.0), pencil)
    traj = trajectories[dst]
    meet = _cross3(shadow_line, traj)
    if abs(meet[2]) <= 1e-300:
        return None
    n1, n2 = math.hypot(shadow_line[0], shadow_line[1]), math.hypot(traj[0], traj[1])
    score = abs(shadow_line[0] * traj[1] - shadow_line[1] * traj[0]) / (n1 * n2 + 1e-300)
    return score, np.array([meet[0] / meet[2], meet[1] / meet[2]])
