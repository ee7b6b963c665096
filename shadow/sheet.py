"""Shadows of a dense sheet of scene points, one epipolar line at a time.

docs/geometry.md §2, §6b: the shadow of a point X = (x, gamma) on the base plane under the light
L(mu), seen in the own view, is ``s ~ x - tau gamma e_own`` (``c = -gamma``), with
``tau = mu rho / (1 - mu (1 - rho))``: it moves along the epipolar line through x
(the paper's property i). So a dense sheet of points (a gamma map: every pixel that
stands off the plane) shadows each epipolar line only from points of that same line,
and the shadow is a one-dimensional problem per line:

* :class:`EpipolarGrid` samples the own view along its epipolar lines: rows are lines
  (angles about a finite epipole, or parallel lines for one at infinity), columns the
  position along a line, one pixel apart. On a row, a point at radius ``r`` from a
  finite epipole ``eps = e12 / e3`` has its shadow at radius ``r / (1 - tau gamma e3)``;
  with the epipole at infinity it moves by ``tau gamma |e12|``.
* :func:`sheet_visibility`: for each of N lights, the shadows of neighbouring sheet
  points of a row bound an interval of the row (the surface between them is
  continuous unless their parallax jumps), and a receiving cell is lit by that light
  unless some interval covers it. The visibility is the lit fraction of the lights.

The shadow is real only when X lies between the light and the plane: the third
coordinate of ``(N.L) X - (N.X) L`` in the view frame, ``1 - tau gamma e3`` up to a
positive factor, must be positive (a point above the light casts nothing down).

The sheet is what one view sees. Below each of its cells, the part of the cell's ray that
the other view cannot see either (:func:`hidden_below`: the two views' visual hull) can be
given as solid; otherwise an occluder's far side, hidden from the view, casts nothing
(the Middlebury truth of ``bench/middlebury.py`` makes that assumption).
Pure numpy; the images are resampled onto the grid with OpenCV by the caller
(``detectors.parallax``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .failure import Failed
from .frame import ViewFrame
from .projective import homogeneous
from .trajectory import mu_from_tau, tau_from_mu

__all__ = ["EpipolarGrid", "epipolar_grid", "with_parallax_columns", "shadow_columns", "columns_on_plane",
           "sheet_visibility", "light_taus", "SheetView", "other_gamma_scale", "hidden_below"]


@dataclass(frozen=True)
class EpipolarGrid:
    """Sampling of the own view along its epipolar lines.

    Attributes:
        map_x, map_y: (rows, cols) float32 source pixel of each rectified sample (``cv2.remap``).
        epipole: (3,) the own view's epipole, homogeneous.
        polar: rows are angles about a finite epipole (else parallel lines).
        origin: (2,) the epipole (polar) or the first line's first point (parallel), pixels.
        theta0, dtheta: first row's angle and the step (polar), radians.
        u, v: (2,) unit direction along the lines and across them (parallel).
        start, sign: column c samples the line at ``start + sign * c`` (radius or
            position along ``u``); ``sign`` makes points above the plane move to
            smaller columns in the warped image, a positive disparity.
    """

    map_x: np.ndarray
    map_y: np.ndarray
    epipole: np.ndarray
    polar: bool
    origin: np.ndarray
    theta0: float
    dtheta: float
    u: np.ndarray
    v: np.ndarray
    start: float
    sign: float

    def coordinates(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified (row, column) of own-view pixels (N, 2)."""
        d = xy - self.origin
        if self.polar:
            theta = np.arctan2(d[:, 1], d[:, 0])
            dtheta = np.angle(np.exp(1j * (theta - self.theta0)))  # wrapped to (-pi, pi]
            return dtheta / self.dtheta, self.sign * (np.hypot(d[:, 0], d[:, 1]) - self.start)
        return d @ self.v, self.sign * (d @ self.u - self.start)

    def point(self, row: np.ndarray, column: np.ndarray) -> np.ndarray:
        """The own-view pixel (N, 2) at fractional grid coordinates."""
        along = self.start + self.sign * np.asarray(column, np.float64)
        row = np.asarray(row, np.float64)
        if self.polar:
            theta = self.theta0 + self.dtheta * row
            return self.origin + np.stack([np.cos(theta), np.sin(theta)], axis=1) * along[:, None]
        return self.origin + row[:, None] * self.v + along[:, None] * self.u

    def positions(self, xy: np.ndarray, column: np.ndarray) -> np.ndarray:
        """The point at ``column`` on the epipolar line of each own-view pixel (N, 2)."""
        along = self.start + self.sign * column
        d = xy - self.origin
        if self.polar:
            r = np.hypot(d[:, 0], d[:, 1])
            unit = d / np.where(r > 0, r, 1.0)[:, None]
            return self.origin + unit * along[:, None]
        return xy + (along - d @ self.u)[:, None] * self.u




# An epipole this many image diagonals away is treated as at infinity: its lines are
# parallel to within a pixel over the image, and polar sampling would lose precision.
FAR_EPIPOLE_DIAGONALS = 1e4
# Polar rows are at most this many times the image's longer side (an epipole inside the
# image spans the full circle; its rows then thin out towards the image's far corners).
MAX_ROWS_FACTOR = 3


def epipolar_grid(shape: tuple[int, int], e_own: np.ndarray, margin_px: float) -> EpipolarGrid | Failed:
    """Rows along the epipolar lines of an image of ``shape`` whose epipole is ``e_own``.

    Columns sample each line at one pixel's spacing over the image, with ``margin_px``
    more at both ends (the matcher's search runs off the image there). Rows are one
    pixel apart at the image's far side. The direction of the columns is chosen in
    :func:`with_parallax_columns`; here ``sign`` is +1.
    """
    h, w = shape
    e = np.asarray(e_own, np.float64)
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    diag = math.hypot(w, h)
    finite = abs(e[2]) > 1e-12 and np.hypot(*(e[:2] / e[2] - corners.mean(0))) < FAR_EPIPOLE_DIAGONALS * diag
    if finite:
        eps = e[:2] / e[2]
        d = corners - eps
        inside = 0 <= eps[0] <= w - 1 and 0 <= eps[1] <= h - 1
        r = np.hypot(d[:, 0], d[:, 1])
        r_max = float(r.max())
        if inside:
            theta0, span, r_min = -math.pi, 2 * math.pi, 0.0
        else:
            mid = math.atan2(*(corners.mean(0) - eps)[::-1])
            rel = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - mid)))
            theta0, span = mid + float(rel.min()), float(rel.max() - rel.min())
            r_min = _distance_to_rectangle(eps, w, h)
        rows = int(min(math.ceil(span * r_max) + 1, MAX_ROWS_FACTOR * max(h, w)))
        if rows < 2 or r_max - r_min < 2:
            return Failed("the epipole leaves no epipolar lines to match along")
        dtheta = span / (rows - 1)
        start = r_min - margin_px
        cols = int(math.ceil(r_max - r_min + 2 * margin_px)) + 1
        theta = theta0 + dtheta * np.arange(rows)
        radius = start + np.arange(cols)
        mx = eps[0] + np.cos(theta)[:, None] * radius[None, :]
        my = eps[1] + np.sin(theta)[:, None] * radius[None, :]
        return EpipolarGrid(mx.astype(np.float32), my.astype(np.float32), e, True, eps, theta0, dtheta,
                             np.zeros(2), np.zeros(2), start, 1.0)
    u = e[:2] / max(np.hypot(*e[:2]), 1e-300)
    v = np.array([-u[1], u[0]])
    along, across = corners @ u, corners @ v
    start = float(along.min()) - margin_px
    cols = int(math.ceil(along.max() - along.min() + 2 * margin_px)) + 1
    rows = int(math.ceil(across.max() - across.min() - 1e-6)) + 1
    origin = float(across.min()) * v
    a = start + np.arange(cols)
    b = np.arange(rows)
    pts = origin + b[:, None, None] * v + a[None, :, None] * u
    return EpipolarGrid(pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), e, False, origin, 0.0, 0.0,
                         u, v, start, 1.0)


def _distance_to_rectangle(p: np.ndarray, w: int, h: int) -> float:
    dx = max(0.0 - p[0], 0.0, p[0] - (w - 1))
    dy = max(0.0 - p[1], 0.0, p[1] - (h - 1))
    return float(math.hypot(dx, dy))


def with_parallax_columns(grid: EpipolarGrid, shape: tuple[int, int], e_own: np.ndarray) -> EpipolarGrid:
    """``grid`` with the columns running so that a point above the plane (gamma > 0) lands
    at a smaller column in the warped view: a positive SGBM disparity."""
    h, w = shape
    x = np.array([[(w - 1) / 2, (h - 1) / 2]])
    e = np.asarray(e_own, np.float64)
    # a small gamma > 0 moves the centre by about a thousandth of the diagonal
    gamma = 1e-3 * math.hypot(w, h) / max(float(np.hypot(*(e[:2] - x[0] * e[2]))), 1e-300)
    wh = np.array([x[0, 0], x[0, 1], 1.0]) - gamma * e
    _, c_x = grid.coordinates(x)
    _, c_w = grid.coordinates((wh[:2] / wh[2])[None])
    if c_x[0] - c_w[0] >= 0:
        return grid
    cols = grid.map_x.shape[1]
    # flip the columns: column c now samples what column cols - 1 - c did
    return EpipolarGrid(np.ascontiguousarray(grid.map_x[:, ::-1]), np.ascontiguousarray(grid.map_y[:, ::-1]),
                         grid.epipole, grid.polar, grid.origin, grid.theta0, grid.dtheta, grid.u, grid.v,
                         grid.start + (cols - 1), -1.0)




def light_taus(mu_range: tuple[float, float], lights: int, rho: float) -> np.ndarray:
    """``tau`` of the midpoints of ``lights`` equal steps of the light's ``mu`` range."""
    mu0, mu1 = sorted(float(m) for m in mu_range)
    mus = mu0 + (np.arange(lights) + 0.5) * (mu1 - mu0) / lights
    return tau_from_mu(mus, rho)


def shadow_columns(grid: EpipolarGrid, col: np.ndarray, gamma: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Columns of the shadows of sheet points at ``col`` (their row's) with ``gamma``, under the
    light ``tau``, and whether each shadow is real (the point is below the light)."""
    e = grid.epipole
    if grid.polar:
        den = 1.0 - tau * gamma * e[2]
        real = den > 0
        r = grid.start + grid.sign * col
        return grid.sign * (r / np.where(real, den, 1.0) - grid.start), real
    shift = tau * gamma * math.hypot(e[0], e[1])
    return col - grid.sign * shift, np.ones(col.shape, bool)


def columns_on_plane(grid: EpipolarGrid, row: np.ndarray, col: np.ndarray, gamma: np.ndarray, v: np.ndarray,
                     mu: float, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Columns of the shadows on plane ``gamma = v . x`` (v in grid pixels) of sheet points at
    grid ``(row, col)`` with ``gamma``, under the light ``L(mu)``, and whether each is real.

    The frame's central projection ``(N.L) X - (N.X) L`` with ``N = (-v, 1)`` and
    ``L = (mu rho e_own, 1 - mu + mu rho)`` (docs/geometry.md §2); it stays on the point's
    epipolar line, since the light is on the baseline. Real: the point is above the plane
    (``N.X > 0``), the light too (``N.L > 0``), and the shadow is in front of the camera.
    With ``v = 0`` it is :func:`shadow_columns`.
    """
    return _columns_over_plane(grid, col, _heights_over_plane(grid, row, col, gamma, v), v, mu, rho)


def _heights_over_plane(grid: EpipolarGrid, row: np.ndarray, col: np.ndarray, gamma: np.ndarray,
                        v: np.ndarray) -> np.ndarray:
    """``N.X = gamma - v . x`` of sheet points at grid ``(row, col)``: their height over the plane
    ``gamma = v . x`` in the frame's scale, which no light changes."""
    return gamma - homogeneous(grid.point(row, col)) @ v


def _columns_over_plane(grid: EpipolarGrid, col: np.ndarray, nx: np.ndarray, v: np.ndarray, mu: float,
                        rho: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`columns_on_plane` from the points' heights over the plane (:func:`_heights_over_plane`).

    With ``k = mu rho N.X`` the shadow is ``S ~ (N.L) x - k e``, whose third coordinate is
    ``N.L - k e_3``. About a finite epipole its distance from it is the point's, times
    ``N.L / (N.L - k e_3)``; for one at infinity it is the point moved by ``-(k / N.L) e``
    along the lines. Either is one multiply per point, with no trigonometry, which matters
    since it runs once per light.
    """
    e = grid.epipole
    nl = (1.0 - mu + mu * rho) - mu * rho * float(v @ e)
    k = mu * rho * nx
    s3 = nl - k * e[2]
    real = (nx > 0) & (nl > 0) & (s3 > 0)
    safe = np.where(real, s3, 1.0)
    if grid.polar:
        radius = grid.start + grid.sign * col
        return grid.sign * (radius * (nl / safe) - grid.start), real
    shift = (k / nl if nl > 0 else np.zeros_like(k)) * float(e[:2] @ grid.u)
    return col - grid.sign * shift, real


def sheet_visibility(grid: EpipolarGrid, gamma: np.ndarray, occluder: np.ndarray, receiving: np.ndarray,
                     taus: np.ndarray, link_gamma: float, planes: tuple = (), rho: float = 1.0,
                     solid_to: np.ndarray | None = None) -> np.ndarray:
    """Visibility of the light at each receiving cell of ``grid`` from a sheet of occluders.

    Args:
        grid: the own view's epipolar grid (rows, cols).
        gamma: (rows, cols) each cell's gamma in the own view's frame (oriented: > 0 above
            the base plane); read where ``occluder``.
        occluder: (rows, cols) bool: cells that show a point above the plane.
        receiving: (rows, cols) bool: cells that show the base plane.
        taus: the lights (:func:`light_taus`).
        link_gamma: two neighbouring occluder cells of a row whose gammas differ by less
            than this are one surface: their shadows' interval is covered. Others cover
            their own cell's width only.
        planes: other receiving planes, ``(mask, v)`` each: (rows, cols) bool cells that show
            it, and its ``v`` (``gamma = v . x`` in grid pixels); shaded through
            :func:`columns_on_plane`.
        rho: the height ratio the taus were made with (for ``planes``).
        solid_to: (rows, cols) or None: each occluder cell stands solid along its ray, from
            its gamma down to this one (clipped to ``[0, gamma]``), as where the other view
            cannot see behind it either (:func:`hidden_below`). The shadow of such
            a segment of the ray is the interval between its ends' shadows, on the cell's
            row. None: every cell is a point of a surface.

    Returns:
        (rows, cols) float32: the lit fraction of the lights at receiving cells, 1 elsewhere.
    """
    rows, cols = occluder.shape
    if gamma.shape != occluder.shape or receiving.shape != occluder.shape:
        raise ValueError(f"gamma, occluder and receiving must have one shape, got {gamma.shape}, {occluder.shape} "
                         f"and {receiving.shape}")
    occ = occluder & np.isfinite(gamma) & (np.nan_to_num(gamma) > 0)
    r, c = np.nonzero(occ)
    g = gamma[r, c].astype(np.float64)
    g_low = g if solid_to is None else np.clip(np.nan_to_num(solid_to[r, c].astype(np.float64), nan=np.inf), 0.0, g)
    deep = g_low < g
    dr, dc, dg0, dg1 = r[deep], c[deep].astype(np.float64), g[deep], g_low[deep]
    # each occluder cell spans half a cell either side; a linked pair spans the gap between them
    right = occ[:, 1:] & occ[:, :-1]
    with np.errstate(invalid="ignore"):
        right &= np.abs(gamma[:, 1:] - gamma[:, :-1]) < link_gamma
    lr, lc = np.nonzero(right)
    lg0, lg1 = gamma[lr, lc].astype(np.float64), gamma[lr, lc + 1].astype(np.float64)
    lit = np.zeros((rows, cols), np.int32)
    if not len(r):
        return np.ones((rows, cols), np.float32)
    # each plane's interval ends and their heights over it are the same under every light
    on_planes = []
    for mask, v in planes:
        v = np.asarray(v, np.float64)
        on_planes.append((mask, v, _plane_edges(grid, (r, c, g), (lr, lc, lg0, lg1), v, (dr, dc, dg0, dg1))))
    for tau in np.asarray(taus, np.float64):
        lo_parts, hi_parts, row_parts = [], [], []
        s0, ok0 = shadow_columns(grid, c - 0.5, g, tau)
        s1, ok1 = shadow_columns(grid, c + 0.5, g, tau)
        ok = ok0 & ok1
        lo_parts.append(np.minimum(s0, s1)[ok])
        hi_parts.append(np.maximum(s0, s1)[ok])
        row_parts.append(r[ok])
        if len(lr):
            t0, k0 = shadow_columns(grid, lc.astype(np.float64), lg0, tau)
            t1, k1 = shadow_columns(grid, lc + 1.0, lg1, tau)
            k = k0 & k1
            lo_parts.append(np.minimum(t0, t1)[k])
            hi_parts.append(np.maximum(t0, t1)[k])
            row_parts.append(lr[k])
        if len(dr):  # a ray's solid segment: its ends' shadows, each end half a cell either side
            b0, real0 = shadow_columns(grid, dc - 0.5, dg1, tau)  # the top end's are the cell's own, s0 and s1
            b1, real1 = shadow_columns(grid, dc + 0.5, dg1, tau)
            k = ok[deep] & real0 & real1
            at = np.stack([s0[deep], s1[deep], b0, b1])
            lo_parts.append(at.min(axis=0)[k])
            hi_parts.append(at.max(axis=0)[k])
            row_parts.append(dr[k])
        covered = _covered(np.concatenate(row_parts), np.concatenate(lo_parts), np.concatenate(hi_parts), rows, cols)
        lit += ~covered & receiving
        if planes:
            mu = float(mu_from_tau(tau, rho))
            for mask, v, edges in on_planes:
                lit += ~_covered_on_plane(grid, edges, v, mu, rho, (rows, cols)) & mask
    vis = lit.astype(np.float32) / len(taus)
    shaded = receiving.copy()
    for mask, _ in planes:
        shaded |= mask
    vis[~shaded] = 1.0
    return vis


@dataclass(frozen=True)
class SheetView:
    """One view's sheet as :func:`hidden_below` reads it.

    Attributes:
        grid: the view's epipolar grid.
        occluder: (rows, cols) bool: the sheet's cells.
        gamma: (rows, cols) their gamma in ``frame`` (read where ``occluder``).
        frame: the view's frame, in original pixels.
        to_grid: (3, 3) original pixels -> the grid's pixels.
    """

    grid: EpipolarGrid
    occluder: np.ndarray
    gamma: np.ndarray
    frame: ViewFrame
    to_grid: np.ndarray


def other_gamma_scale(frame: ViewFrame, other: ViewFrame) -> float:
    """``k``: a point ``(x, 1, gamma)`` of ``frame`` is ``(u / w, 1, k gamma / w)`` in the other
    view's frame ``other``, with ``(u, w) = H x + gamma e_other``.

    The other frame's homography is ``s1 H^-1`` and its ``e_other`` is ``s2 e_own``
    (``e_own = -H^-1 e_other``): ``x ~ s1 H^-1 (u / w) + gamma' s2 e_own`` holds for
    ``gamma' = (s1 / s2) gamma / w``. Both frames are oriented, so ``k > 0``.
    """
    Hi = np.linalg.inv(frame.H)
    s1 = float(np.sum(other.H * Hi) / np.sum(Hi * Hi))
    s2 = float(other.e_other @ frame.e_own / (frame.e_own @ frame.e_own))
    return s1 / s2


def hidden_below(own: SheetView, other: SheetView, steps: int = 16, tolerance: float = 0.05) -> np.ndarray:
    """(rows, cols) float32: for each of ``own``'s sheet cells, the gamma down to which its
    ray stays hidden from the other view (NaN off the sheet), for ``sheet_visibility``'s
    ``solid_to``.

    A sheet is the surface one view sees, and a side of an object that only the other view
    sees casts a shadow too, under the lights near that view. What neither view sees
    through is the pair's visual hull: a point on the own ray below a sheet cell is inside
    it while the other view shows a surface nearer than the point at the point's pixel
    (the other frame's gamma is larger there, :func:`other_gamma_scale`). The ray is walked
    down from the cell in ``steps`` equal steps of gamma, and the first point the other
    view sees ends the solid. Where the other view shows no sheet cell (the plane, a part
    left to another model, nothing measured, off its image) it sees the point. A point
    counts as hidden up to ``tolerance`` (a fraction of the gamma) above the other
    surface: its own surface is there.
    """
    out = np.full(own.occluder.shape, np.nan, np.float32)
    r, c = np.nonzero(own.occluder)
    if not len(r):
        return out
    g = own.gamma[r, c].astype(np.float64)
    x = homogeneous(own.grid.point(r.astype(np.float64), c.astype(np.float64))) @ np.linalg.inv(own.to_grid).T
    x /= x[:, 2:]
    k = other_gamma_scale(own.frame, other.frame)
    rows, cols = other.occluder.shape
    on_plane = x @ own.frame.H.T  # the other view's image of the ray's plane point; each step adds gs e_other
    low, alive = g.copy(), np.ones(len(g), bool)
    for step in range(1, steps + 1):
        gs = g * (1.0 - step / steps)
        u = on_plane + gs[:, None] * own.frame.e_other
        w = u[:, 2]
        front = w > 0
        w = np.where(front, w, 1.0)
        q = homogeneous(u[:, :2] / w[:, None]) @ other.to_grid.T
        orow, ocol = other.grid.coordinates(q[:, :2] / q[:, 2:])
        ri, ci = np.rint(orow).astype(np.int64), np.rint(ocol).astype(np.int64)
        inside = front & (ri >= 0) & (ri < rows) & (ci >= 0) & (ci < cols)
        ri, ci = np.clip(ri, 0, rows - 1), np.clip(ci, 0, cols - 1)
        seen = np.where(inside & other.occluder[ri, ci], np.nan_to_num(other.gamma[ri, ci]), 0.0)
        alive &= k * gs / w < seen * (1.0 + tolerance)
        low[alive] = gs[alive]
        if not alive.any():
            break
    out[r, c] = low
    return out


def _plane_edges(grid: EpipolarGrid, cells: tuple, links: tuple, v: np.ndarray, deep: tuple) -> list[tuple]:
    """The interval ends a plane's shadow of the sheet is made of, with their heights over it:
    ``(rows, (col, height) at one end, (col, height) at the other)`` for the cells' half-cell
    edges, for the linked pairs and for the cells' solid segments (see :func:`sheet_visibility`)."""
    r, c, g = cells
    lr, lc, lg0, lg1 = links
    dr, dc, dg0, dg1 = deep
    rows_f, lrow = r.astype(np.float64), lr.astype(np.float64)
    ends = [(r, (c - 0.5, g, rows_f), (c + 0.5, g, rows_f))]
    if len(lr):
        ends.append((lr, (lc.astype(np.float64), lg0, lrow), (lc + 1.0, lg1, lrow)))
    if len(dr):
        ends.append((dr, (dc, dg0, dr.astype(np.float64)), (dc, dg1, dr.astype(np.float64))))
    return [(row, (c0, _heights_over_plane(grid, q0, c0, g0, v)), (c1, _heights_over_plane(grid, q1, c1, g1, v)))
            for row, (c0, g0, q0), (c1, g1, q1) in ends]


def _covered_on_plane(grid: EpipolarGrid, edges: list[tuple], v: np.ndarray, mu: float, rho: float,
                      shape: tuple[int, int]) -> np.ndarray:
    """The cells a plane's shadow of the sheet covers under one light (see :func:`sheet_visibility`)."""
    lo, hi, rows = [], [], []
    for row, (c0, h0), (c1, h1) in edges:
        s0, ok0 = _columns_over_plane(grid, c0, h0, v, mu, rho)
        s1, ok1 = _columns_over_plane(grid, c1, h1, v, mu, rho)
        ok = ok0 & ok1
        lo.append(np.minimum(s0, s1)[ok])
        hi.append(np.maximum(s0, s1)[ok])
        rows.append(row[ok])
    return _covered(np.concatenate(rows), np.concatenate(lo), np.concatenate(hi), *shape)


def _covered(row: np.ndarray, lo: np.ndarray, hi: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) bool: cells whose centre lies in one of the intervals ``[lo, hi]`` of its row.

    A difference array: +1 at each interval's first cell, -1 after its last, summed along
    the row (one ``np.bincount`` for all intervals).
    """
    first = np.ceil(lo).astype(np.int64)
    last = np.floor(hi).astype(np.int64)
    keep = (last >= first) & (last >= 0) & (first < cols)
    first, last, row = np.clip(first[keep], 0, cols), np.clip(last[keep], -1, cols - 1), row[keep]
    width = cols + 1
    diff = np.bincount(row * width + first, minlength=rows * width) - np.bincount(row * width + last + 1,
                                                                                  minlength=rows * width)
    return np.cumsum(diff.reshape(rows, width), axis=1)[:, :cols] > 0
