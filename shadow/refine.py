"""Refinement of all correspondences to one consistent two-view model (docs/geometry.md §2, §4, §5).

The closed forms fit each plane's homography and the epipole separately, each from
noisy points, so their estimates disagree with each other: the parallax lines miss
the epipole, and plane k's own homography is not ``H_0 + e_b v_k^T``. This module
moves every measured point in *both* views as little as possible, measured in units
of the detection noise ``sigma`` with a robust loss, until all of them obey one model:

    plane k point:       x_b ~ H_k x_a,  H_k = H_0 + e_b v_k^T   (v_0 = 0; docs/geometry.md §5)
    object vertex:       x_b ~ H_0 x_a + gamma e_b               (paper property i)
    base vertex:         a point of its plane k, as above (so is a vertex in another
                         plane, ``SceneObject.on_plane``)

It is the two-view "gold standard" (maximum likelihood) estimate of Hartley &
Zisserman §4.5 / §12.1 for this model: the free parameters are ``H_0`` (8 dof),
``e_b`` (2 dof), ``v_k`` (3 per extra plane), and per point its position ``x_a`` (2)
and, for object vertices, ``gamma`` (1); the refined ``x_b`` is the model's
prediction. It is solved by Levenberg-Marquardt on the robust cost, with
Triggs-corrected Gauss-Newton weights, eliminating the per-point unknowns by the
Schur complement (each point is a 3x3 block), in torch float64, batch-first, on the
device of its tensors. It starts from the closed forms (DLT homography, parallax
epipole, ``gamma`` and ``v_k`` by least squares) and, as a second start solved in the
same batch, from the epipole at infinity along the parallax; the lower cost wins.

Expected accuracy (H&Z result 5.2): with ``M`` measured coordinates and ``d`` free
parameters the refined points are off the noise-free ones by
``sigma * sqrt(d / M)`` per coordinate (``sqrt((2N + 8) / 4N) -> 0.71`` for N plane
points alone), while the model itself (a transferred point) is off by about
``sigma * sqrt(8 / 2N)``.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
import torch

from .epipolar import fit_epipole, parallax_lines, parallax_px, relative_affine_structure
from .failure import Failed
from .homography import fit_homography
from .projective import homogeneous, right_singular
from .scene import Correspondences, GeometryError, vertex_planes

__all__ = [
    "ROBUST_SCALE",
    "LOSSES",
    "Observations",
    "Model",
    "RefineResult",
    "predict_b",
    "model_residuals",
    "robust_cost",
    "robust_weights",
    "robust_curvature",
    "refine_correspondences",
    "refine_batch",
]

# Huber / Cauchy scale on each point's displacement in one view, in units of sigma.
ROBUST_SCALE = 2.0
LOSSES = ("huber", "cauchy", "l2")
# Corrections beyond this many sigma mark a point as inconsistent with the model.
OUTLIER_SIGMA = 3.0
# Jacobi-scaled condition number of the reduced normal equations that earns a warning.
CONDITION_WARNING = 1e10


@dataclass(frozen=True)
class Observations:
    """The measured points of one or more pairs, in normalised coordinates.

    Attributes:
        xa, xb: (B, N, 2) measured points in views A and B (normalised units).
        plane: (N,) int64: plane index of a plane point or base vertex, -1 for an
            object vertex with its own ``gamma``.
        unit_px: (B, 2) pixels per normalised unit in views A and B, divided by sigma:
            multiplying a normalised displacement by it gives sigma units.
    """

    xa: torch.Tensor
    xb: torch.Tensor
    plane: torch.Tensor
    unit_px: torch.Tensor


@dataclass(frozen=True)
class Model:
    """The unknowns (normalised coordinates).

    Attributes:
        H: (B, 3, 3) base-plane homography A -> B, unit Frobenius norm.
        e: (B, 3) epipole in B, unit norm (may be at infinity).
        V: (B, K - 1, 3) ``v_k`` of planes 1..K-1.
        xa: (B, N, 2) refined points in view A.
        gamma: (B, N) relative affine structure of free points (ignored for plane points).
    """

    H: torch.Tensor
    e: torch.Tensor
    V: torch.Tensor
    xa: torch.Tensor
    gamma: torch.Tensor


def _point_gamma(V: torch.Tensor, xh: torch.Tensor, gamma: torch.Tensor, plane: torch.Tensor) -> torch.Tensor:
    """``gamma`` of every point: ``v_k . x`` for plane points (0 on plane 0), its own for free ones."""
    B = xh.shape[0]
    V_all = torch.cat([V.new_zeros(B, 1, 3), V], dim=1)
    g_plane = (V_all[:, plane.clamp(min=0)] * xh).sum(-1)
    return torch.where(plane >= 0, g_plane, gamma)


def predict_b(
    H: torch.Tensor, e: torch.Tensor, V: torch.Tensor, xa: torch.Tensor, gamma: torch.Tensor, plane: torch.Tensor
) -> torch.Tensor:
    """Homogeneous ``H_0 x_a + gamma e_b`` of every point, (B, N, 3).

    Args:
        H: (B, 3, 3). e: (B, 3). V: (B, K - 1, 3). xa: (B, N, 2). gamma: (B, N).
        plane: (N,) plane index per point, -1 for free points.
    """
    xh = torch.cat([xa, torch.ones_like(xa[..., :1])], dim=-1)
    g = _point_gamma(V, xh, gamma, plane)
    return xh @ H.transpose(-1, -2) + g[..., None] * e[:, None, :]


def model_residuals(
    H: torch.Tensor, e: torch.Tensor, V: torch.Tensor, xa: torch.Tensor, gamma: torch.Tensor, obs: Observations
) -> torch.Tensor:
    """Displacements of the model's points from the measured ones, in sigma units.

    Returns:
        (B, N, 2, 2): ``[..., 0, :]`` view A (``x_a - x_a measured``), ``[..., 1, :]``
        view B (``pi(H x_a + gamma e) - x_b measured``).
    """
    p = predict_b(H, e, V, xa, gamma, obs.plane)
    r_a = (xa - obs.xa) * obs.unit_px[:, None, 0:1]
    r_b = (p[..., :2] / p[..., 2:3] - obs.xb) * obs.unit_px[:, None, 1:2]
    return torch.stack([r_a, r_b], dim=-2)


def robust_cost(norms: torch.Tensor, loss: str) -> torch.Tensor:
    """Sum of ``rho(s)`` over (B, N, 2) displacement norms ``s`` (sigma units), per batch (B,)."""
    k = ROBUST_SCALE
    if loss == "huber":
        rho = torch.where(norms <= k, 0.5 * norms**2, k * norms - 0.5 * k * k)
    elif loss == "cauchy":
        rho = 0.5 * k * k * torch.log1p((norms / k) ** 2)
    else:
        rho = 0.5 * norms**2
    return rho.flatten(1).sum(-1)


def robust_weights(norms: torch.Tensor, loss: str) -> torch.Tensor:
    """IRLS weights ``rho'(s) / s`` for (B, N, 2) displacement norms (sigma units)."""
    k = ROBUST_SCALE
    if loss == "huber":
        return torch.where(norms <= k, torch.ones_like(norms), k / norms.clamp(min=k))
    if loss == "cauchy":
        return 1.0 / (1.0 + (norms / k) ** 2)
    return torch.ones_like(norms)


# --- Jacobians ------------------------------------------------------------------------------


def _tangent(v: torch.Tensor) -> torch.Tensor:
    """(B, n, n - 1) orthonormal basis of the complement of unit vectors (B, n)."""
    _, _, vh = torch.linalg.svd(v[:, None, :])
    return vh[:, 1:, :].transpose(-1, -2)


def _jacobians(m: Model, obs: Observations) -> tuple[torch.Tensor, torch.Tensor]:
    """View-B Jacobians of the residuals: global (B, N, 2, G) and local (B, N, 2, 3).

    Global columns: tangent of ``H`` (8), tangent of ``e`` (2), ``v_1 .. v_{K-1}`` (3 each).
    Local columns: ``x``, ``y``, ``gamma``.
    """
    B, N, _ = m.xa.shape
    plane = obs.plane
    xh = torch.cat([m.xa, torch.ones_like(m.xa[..., :1])], dim=-1)
    g = _point_gamma(m.V, xh, m.gamma, plane)
    p = xh @ m.H.transpose(-1, -2) + g[..., None] * m.e[:, None, :]
    w = p[..., 2]
    P = torch.zeros(B, N, 2, 3, dtype=p.dtype, device=p.device)
    P[..., 0, 0] = 1.0 / w
    P[..., 1, 1] = 1.0 / w
    P[..., :, 2] = -p[..., :2] / (w * w)[..., None]
    P = P * obs.unit_px[:, None, 1, None, None]
    J_H = (P[..., :, :, None] * xh[..., None, None, :]).reshape(B, N, 2, 9) @ _tangent(m.H.reshape(B, 9))[:, None]
    Pe = P @ m.e[:, None, :, None]  # (B, N, 2, 1)
    J_e = (P * g[..., None, None]) @ _tangent(m.e)[:, None]
    K1 = m.V.shape[1]
    onehot = (plane[:, None] == torch.arange(1, K1 + 1, device=plane.device)[None]).to(p.dtype)  # (N, K-1)
    J_V = (Pe[..., None] * xh[..., None, None, :] * onehot[None, :, None, :, None]).reshape(B, N, 2, 3 * K1)
    V_all = torch.cat([m.V.new_zeros(B, 1, 3), m.V], dim=1)
    v_pt = torch.where((plane >= 0)[None, :, None], V_all[:, plane.clamp(min=0)], torch.zeros_like(xh))
    A = m.H[:, None, :, :2] + m.e[:, None, :, None] * v_pt[..., None, :2]  # (B, N, 3, 2)
    J_x = P @ A
    J_g = Pe * (plane < 0).to(p.dtype)[None, :, None, None]
    return torch.cat([J_H, J_e, J_V], dim=-1), torch.cat([J_x, J_g], dim=-1)


def _retract(m: Model, d_global: torch.Tensor, d_local: torch.Tensor) -> Model:
    B = m.H.shape[0]
    H = m.H.reshape(B, 9) + (_tangent(m.H.reshape(B, 9)) @ d_global[:, :8, None])[..., 0]
    e = m.e + (_tangent(m.e) @ d_global[:, 8:10, None])[..., 0]
    hn, en = H.norm(dim=-1, keepdim=True), e.norm(dim=-1, keepdim=True)
    # Keep gamma e and the plane vectors' product with e unchanged by the re-normalisation.
    scale = (en / hn)[:, :, None]
    V = (m.V + d_global[:, 10:].reshape(m.V.shape)) * scale
    gamma = (m.gamma + d_local[..., 2]) * scale[:, :, 0]
    return Model((H / hn).reshape(B, 3, 3), e / en, V, m.xa + d_local[..., :2], gamma)


def robust_curvature(r: torch.Tensor, loss: str) -> torch.Tensor:
    """Gauss-Newton weight matrices of ``rho(|r|)`` per point and view, (B, N, 2, 2, 2).

    ``w_t (I - u u^T) + max(rho''(s), 0) u u^T`` with ``u = r / s`` and ``w_t = rho'(s) / s``
    (Triggs et al. 2000, §4.3): plain IRLS (``w_t I``) overstates the radial curvature of
    Huber's linear part, which makes it creep towards the minimum in tiny steps.

    Args:
        r: (B, N, 2, 2) residual vectors in sigma units (as :func:`model_residuals`).
    """
    s = r.norm(dim=-1)
    w_t = robust_weights(s, loss)
    k = ROBUST_SCALE
    if loss == "huber":
        w_r = (s <= k).to(r.dtype)
    elif loss == "cauchy":
        q = (s / k) ** 2
        w_r = ((1.0 - q) / (1.0 + q) ** 2).clamp(min=0.0)
    else:
        w_r = torch.ones_like(s)
    u = r / s.clamp(min=1e-300)[..., None]
    uu = u[..., :, None] * u[..., None, :]
    eye = torch.eye(2, dtype=r.dtype, device=r.device)
    return w_t[..., None, None] * (eye - uu) + w_r[..., None, None] * uu


def _normal_equations(m: Model, obs: Observations, r: torch.Tensor, loss: str):
    """Gauss-Newton blocks: global (B, G, G), coupling (B, N, G, 3), local (B, N, 3, 3), gradients."""
    J_gb, J_lb = _jacobians(m, obs)
    B, N, _, G = J_gb.shape
    C = robust_curvature(r, loss)
    w = robust_weights(r.norm(dim=-1), loss)
    C_a, C_b = C[..., 0, :, :], C[..., 1, :, :]
    cJ_g = C_b @ J_gb
    A_gg = J_gb.reshape(B, 2 * N, G).transpose(1, 2) @ cJ_g.reshape(B, 2 * N, G)
    W = cJ_g.transpose(-1, -2) @ J_lb
    U = J_lb.transpose(-1, -2) @ (C_b @ J_lb)
    U[..., :2, :2] += obs.unit_px[:, None, 0, None, None] ** 2 * C_a
    U[..., 2, 2] += (obs.plane >= 0).to(U.dtype)[None]  # plane points: gamma is not a parameter
    # The gradient is J^T rho'(s) u = J^T w_t r.
    r_b = r[..., 1, :, None] * w[..., 1, None, None]
    g_g = -(J_gb.transpose(-1, -2) @ r_b)[..., 0].sum(1)
    g_l = -(J_lb.transpose(-1, -2) @ r_b)[..., 0]
    g_l[..., :2] -= (obs.unit_px[:, None, 0:1] * w[..., 0, None]) * r[..., 0, :]
    return A_gg, W, U, g_g, g_l


def _inv3(M: torch.Tensor) -> torch.Tensor:
    """Inverse of (..., 3, 3) matrices by the adjugate (fast for many small blocks)."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    co = torch.stack(
        [e * i - f * h, c * h - b * i, b * f - c * e,
         f * g - d * i, a * i - c * g, c * d - a * f,
         d * h - e * g, b * g - a * h, a * e - b * d],
        dim=-1,
    ).reshape(M.shape)
    det = a * co[..., 0, 0] + b * co[..., 1, 0] + c * co[..., 2, 0]
    return co / det[..., None, None]


def _damped(M: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    diag = torch.diagonal(M, dim1=-2, dim2=-1)
    floor = 1e-12 * diag.flatten(1).amax(-1).clamp(min=1e-300)
    floor = floor.reshape((-1,) + (1,) * (diag.dim() - 1))
    lam = lam.reshape((-1,) + (1,) * (diag.dim() - 1))
    return M + torch.diag_embed(lam * diag.clamp(min=0) + floor)


def _reduce(W: torch.Tensor, U_inv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``W U^-1`` per point and ``sum_n W U^-1 W^T``, (B, G, G)."""
    B, N, G, _ = W.shape
    WUi = W @ U_inv
    flat = lambda t: t.transpose(1, 2).reshape(B, G, 3 * N)  # noqa: E731
    return WUi, flat(WUi) @ flat(W).transpose(1, 2)


def _schur_solve(A_gg, W, U, g_g, g_l, lam):
    """Solve the damped system by eliminating each point's 3x3 block."""
    U_inv = _inv3(_damped(U, lam))
    WUi, reduced = _reduce(W, U_inv)
    S = _damped(A_gg, lam) - reduced
    rhs = g_g - (WUi * g_l[..., None, :]).sum(-1).sum(1)
    d_g = torch.linalg.solve(S, rhs[..., None])[..., 0]
    back = g_l - (W * d_g[:, None, :, None]).sum(-2)
    d_l = (U_inv * back[..., None, :]).sum(-1)
    return d_g, d_l


def _reduced_condition(A_gg, W, U) -> torch.Tensor:
    """Jacobi-scaled condition number of the undamped reduced system, (B,)."""
    zero = torch.zeros(A_gg.shape[0], dtype=A_gg.dtype, device=A_gg.device)
    S = A_gg - _reduce(W, _inv3(_damped(U, zero)))[1]
    diag = torch.diagonal(S, dim1=-2, dim2=-1)
    # Parameters nothing depends on (the epipole when no point is off plane 0) are not
    # part of the problem: leave them out rather than call the system singular.
    unused = diag <= 1e-12 * diag.amax(-1, keepdim=True)
    S = torch.where(unused[:, :, None] | unused[:, None, :], torch.diag_embed(unused.to(S.dtype)), S)
    d = torch.where(unused, torch.ones_like(diag), diag).clamp(min=1e-300).rsqrt()
    ev = torch.linalg.eigvalsh(S * d[:, :, None] * d[:, None, :])
    return ev[:, -1] / ev[:, 0].clamp(min=1e-300)


def _residual_norms(m: Model, obs: Observations) -> tuple[torch.Tensor, torch.Tensor]:
    r = model_residuals(m.H, m.e, m.V, m.xa, m.gamma, obs)
    return r, r.norm(dim=-1)


_FIELDS = ("H", "e", "V", "xa", "gamma")


def _select(better: torch.Tensor, new: Model, old: Model) -> Model:
    def pick(a, b):
        return torch.where(better.reshape((-1,) + (1,) * (a.dim() - 1)), a, b)

    return Model(*(pick(getattr(new, f), getattr(old, f)) for f in _FIELDS))


def _rows(m: Model, idx: torch.Tensor) -> Model:
    return Model(*(getattr(m, f)[idx] for f in _FIELDS))


def _with_rows(m: Model, idx: torch.Tensor, sub: Model) -> Model:
    """``m`` with batch members ``idx`` replaced by ``sub``'s."""
    out = []
    for f in _FIELDS:
        t = getattr(m, f).clone()
        t[idx] = getattr(sub, f)
        out.append(t)
    return Model(*out)


def _obs_rows(obs: Observations, idx: torch.Tensor) -> Observations:
    return Observations(obs.xa[idx], obs.xb[idx], obs.plane, obs.unit_px[idx])


def _levenberg_marquardt(m: Model, obs: Observations, loss: str, max_iter: int, tol: float = 1e-8,
                         condition: bool = True):
    """Robust LM (IRLS inside each step), batched.

    Returns the model, and per batch member: iterations, converged, condition (None when
    not ``condition``: the bootstrap has no use for it, and it costs one more set of
    normal equations), final norms.

    Stops when a step lowers the robust cost by less than ``tol`` of itself (1e-8 leaves the
    points within about 1e-3 px of the fully converged ones) or when no step lowers it.
    Each iteration solves only the members still running: the members do not interact,
    and the bootstrap's batch (:func:`refine_batch`) often waits on one slow start.
    """
    B = m.H.shape[0]
    r, norms = _residual_norms(m, obs)
    cost = robust_cost(norms, loss)
    lam = torch.full((B,), 1e-2, dtype=m.H.dtype, device=m.H.device)
    done = torch.zeros(B, dtype=torch.bool, device=m.H.device)
    iterations = torch.zeros(B, dtype=torch.int64, device=m.H.device)
    for _ in range(max_iter):
        act = torch.nonzero(~done)[:, 0]
        iterations[act] += 1
        sm, so, s_r, s_cost, s_lam = _rows(m, act), _obs_rows(obs, act), r[act], cost[act], lam[act]
        A_gg, W, U, g_g, g_l = _normal_equations(sm, so, s_r, loss)
        for _ in range(8):
            d_g, d_l = _schur_solve(A_gg, W, U, g_g, g_l, s_lam)
            cand = _retract(sm, d_g, d_l)
            r_c, n_c = _residual_norms(cand, so)
            cost_c = robust_cost(n_c, loss)
            better = cost_c < s_cost
            if bool(better.all()):
                break
            s_lam = torch.where(better, s_lam, s_lam * 10.0)
        decrease = torch.where(better, (s_cost - cost_c) / s_cost.clamp(min=1e-300), torch.zeros_like(s_cost))
        m = _with_rows(m, act, _select(better, cand, sm))
        r[act] = torch.where(better[:, None, None, None], r_c, s_r)
        norms[act] = torch.where(better[:, None, None], n_c, norms[act])
        s_cost = torch.where(better, cost_c, s_cost)
        cost[act] = s_cost
        lam[act] = torch.where(better, (s_lam / 10.0).clamp(min=1e-12), s_lam)
        done[act] = ~better | (decrease < tol) | (s_cost < 1e-24 * norms[0].numel())
        if bool(done.all()):
            break
    if not condition:
        return m, iterations, done, None, norms
    A_gg, W, U, _, _ = _normal_equations(m, obs, r, loss)
    return m, iterations, done, _reduced_condition(A_gg, W, U), norms


# --- from correspondences and back ---------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    """Where each refined point comes from: (source, index, row) per point; source is
    ``("plane", k)`` or ``("object", n)``."""

    xa: np.ndarray  # (N, 2) px
    xb: np.ndarray  # (N, 2) px
    plane: np.ndarray  # (N,) int
    source: tuple[tuple[str, int, int], ...]


def _both(x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    return np.isfinite(x_a).all(axis=1) & np.isfinite(x_b).all(axis=1)


def _layout(corr: Correspondences) -> _Layout:
    xa, xb, plane, source = [], [], [], []
    for k, p in enumerate(corr.planes):
        keep = _both(p.points_a, p.points_b)
        for i in np.flatnonzero(keep):
            xa.append(p.points_a[i]), xb.append(p.points_b[i]), plane.append(k), source.append(("plane", k, int(i)))
    for n, o in enumerate(corr.objects):
        planes = vertex_planes(o)
        for i in np.flatnonzero(_both(o.x_a, o.x_b)):
            xa.append(o.x_a[i]), xb.append(o.x_b[i]), plane.append(int(planes[i]))
            source.append(("object", n, int(i)))
    return _Layout(np.array(xa, float).reshape(-1, 2), np.array(xb, float).reshape(-1, 2), np.array(plane, int), tuple(source))


def _similarity(points: np.ndarray) -> np.ndarray:
    """(3, 3) similarity to zero mean and unit RMS radius / sqrt(2)."""
    c = points.mean(axis=0)
    s = np.sqrt(2.0) / max(np.sqrt(((points - c) ** 2).sum(axis=1)).mean(), 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = homogeneous(x) @ T.T
    return y[:, :2] / y[:, 2:3]


def _start_epipoles(H_px: np.ndarray, lay: _Layout) -> list[np.ndarray]:
    """Candidate starting epipoles in B (px, homogeneous), the parallax-weighted algebraic fit first.

    All parallax lines pass through the object, so with noisy, nearly parallel lines the
    algebraic fit can land on the object instead of far away; the refinement also starts
    from the point at infinity along the principal parallax direction and keeps
    whichever start ends with the lower cost.
    """
    off = lay.plane != 0
    if off.sum() < 2:
        return [np.array([1.0, 0.0, 0.0])]
    if off.sum() == 2:  # fit_epipole needs three lines (its conditioning reads s[2])
        return [np.cross(*parallax_lines(H_px, lay.xa[off], lay.xb[off]))]
    par = parallax_px(H_px, lay.xa[off], lay.xb[off])
    starts = []
    # Parallax-weighted lines: a point error moves a line by error / parallax.
    est = fit_epipole(H_px, lay.xa[off], lay.xb[off], weights=par)
    if est:
        starts.append(est.e)
    mapped = homogeneous(lay.xa[off]) @ H_px.T
    d = lay.xb[off] - mapped[:, :2] / mapped[:, 2:3]
    _, vt = right_singular(d)
    starts.append(np.append(vt[0], 0.0))
    return starts


def _start_structure(H: np.ndarray, e: np.ndarray, lay: _Layout, corr: Correspondences, xa: np.ndarray, xb: np.ndarray):
    """``gamma`` of every point and ``v_k`` of planes 1.. for a start (normalised coordinates)."""
    gamma = relative_affine_structure(H, e, xa, xb)
    V = np.zeros((len(corr.planes) - 1, 3))
    for k in range(1, len(corr.planes)):
        on = lay.plane == k
        if on.sum() < 3:
            raise GeometryError(f"plane '{corr.planes[k].id}': {on.sum()} points seen in both views, refinement needs 3")
        V[k - 1], *_ = np.linalg.lstsq(homogeneous(xa[on]), gamma[on], rcond=None)
    return V, gamma


def _closed_form(lay: _Layout, corr: Correspondences, Ta: np.ndarray, Tb: np.ndarray):
    """Closed-form starting points in normalised coordinates: H (3, 3) and (S,) starts of
    e (S, 3), V (S, K-1, 3), gamma (S, N); the first start is the plain closed form."""
    p0 = corr.planes[0]
    # All of plane 0's matches: reference points and base vertices (often better spread).
    on0 = lay.plane == 0
    H_px = fit_homography(lay.xa[on0], lay.xb[on0])
    if isinstance(H_px, Failed):
        raise GeometryError(f"plane '{p0.id}': {H_px.reason}")
    H = Tb @ H_px @ np.linalg.inv(Ta)
    H /= np.linalg.norm(H)
    xa, xb = _apply(Ta, lay.xa), _apply(Tb, lay.xb)
    es, Vs, gammas = [], [], []
    for e_px in _start_epipoles(H_px, lay):
        e = Tb @ e_px
        e /= np.linalg.norm(e)
        V, gamma = _start_structure(H, e, lay, corr, xa, xb)
        es.append(e), Vs.append(V), gammas.append(gamma)
    return H, np.array(es), np.array(Vs).reshape(len(es), -1, 3), np.array(gammas)


def _transfer_px(H: np.ndarray, e: np.ndarray, V: np.ndarray, lay: _Layout, xa_px: np.ndarray, xb_px: np.ndarray, Ta, Tb):
    """Per-point model residual of measured points: plane points |H_k x_a - x_b|, free ones
    their distance from the epipolar line through H_0 x_a and e (px in B)."""
    xa = _apply(Ta, xa_px)
    xh = homogeneous(xa)
    V_all = np.vstack([np.zeros((1, 3)), V])
    g = np.where(lay.plane >= 0, (V_all[np.maximum(lay.plane, 0)] * xh).sum(1), 0.0)
    p = xh @ H.T + g[:, None] * e
    pred = _apply(np.linalg.inv(Tb), p[:, :2] / p[:, 2:3])
    out = np.linalg.norm(pred - xb_px, axis=1)
    free = lay.plane < 0
    if free.any():
        Tb_inv = np.linalg.inv(Tb)
        lines = np.cross(p[free] @ Tb_inv.T, e @ Tb_inv.T)
        lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
        out[free] = np.abs((lines * homogeneous(xb_px[free])).sum(1))
    return out


# --- the public entry -----------------------------------------------------------------------


@dataclass(frozen=True)
class RefineResult:
    """Refined correspondences and how far they had to move.

    Attributes:
        correspondences: same planes, objects, ids and shapes as the input; points seen
            in both views are replaced by the refined ones, NaN rows stay NaN and points
            seen in one view only are left as they were.
        homographies_ab: per plane, (3, 3) refined ``H_k = H_0 + e_b v_k^T`` (A -> B, px).
        epipole_b: (3,) refined epipole in B (px, homogeneous, unit norm).
        plane_residuals_px_before / _after: per plane, (N_k,) transfer error
            ``|H_k x_a - x_b|`` (px in B) of the *measured* points under the closed-form
            model (before) and the refined model (after).
        parallax_residuals_px_before / _after: (M,) distance (px in B) of each measured
            object vertex from its epipolar line ``(H_0 x_a) x e_b``, same two models.
        plane_corrections_px: per plane, (N_k, 2) how far each point moved in A and B.
        object_corrections_px: per object, (V, 2), NaN for vertices not refined.
        plane_weights / object_weights: same shapes: final robust weights (1 = inlier).
        cost_before, cost_after: robust cost (sigma^2 units) at the start and the end.
        iterations: Levenberg-Marquardt iterations. converged: the cost stopped falling.
        condition: Jacobi-scaled condition number of the reduced normal equations.
        seconds: wall-clock time of the refinement.
        warnings: human-readable warnings.
    """

    correspondences: Correspondences
    homographies_ab: tuple[np.ndarray, ...]
    epipole_b: np.ndarray
    plane_residuals_px_before: tuple[np.ndarray, ...]
    plane_residuals_px_after: tuple[np.ndarray, ...]
    parallax_residuals_px_before: np.ndarray
    parallax_residuals_px_after: np.ndarray
    plane_corrections_px: tuple[np.ndarray, ...]
    object_corrections_px: tuple[np.ndarray, ...]
    plane_weights: tuple[np.ndarray, ...]
    object_weights: tuple[np.ndarray, ...]
    cost_before: float
    cost_after: float
    iterations: int
    converged: bool
    condition: float
    seconds: float
    warnings: tuple[str, ...]


def _scatter(corr: Correspondences, lay: _Layout, values: np.ndarray, fill: float = np.nan):
    """Per-point rows (N, C) back into per-plane (N_k, C) and per-object (V, C) arrays."""
    planes = [np.full((len(p.point_ids), values.shape[1]), fill) for p in corr.planes]
    objects = [np.full((len(o.vertex_ids), values.shape[1]), fill) for o in corr.objects]
    for row, (kind, n, i) in enumerate(lay.source):
        (planes if kind == "plane" else objects)[n][i] = values[row]
    return tuple(planes), tuple(objects)


def _rebuild(corr: Correspondences, lay: _Layout, xa: np.ndarray, xb: np.ndarray) -> Correspondences:
    pa, oa = _scatter(corr, lay, xa)
    pb, ob = _scatter(corr, lay, xb)
    planes = []
    for p, a, b in zip(corr.planes, pa, pb):
        keep = np.isfinite(a).all(1)
        planes.append(replace(p, points_a=np.where(keep[:, None], a, p.points_a),
                              points_b=np.where(keep[:, None], b, p.points_b)))
    objects = []
    for o, a, b in zip(corr.objects, oa, ob):
        keep = np.isfinite(a).all(1)
        objects.append(replace(o, x_a=np.where(keep[:, None], a, o.x_a), x_b=np.where(keep[:, None], b, o.x_b)))
    return Correspondences(tuple(planes), tuple(objects))


def _warnings(norms: np.ndarray, converged: bool, condition: float, max_iter: int) -> list[str]:
    out = []
    big = norms > OUTLIER_SIGMA
    if np.median(norms) > 1.5:
        out.append(
            f"data cannot be made consistent: the median correction is {np.median(norms):.1f} sigma "
            "(check sigma_px and the correspondences)"
        )
    if big.any():
        out.append(f"{int(big.any(axis=1).sum())} of {len(norms)} points moved more than {OUTLIER_SIGMA:g} sigma; "
                   "they were down-weighted")
    if not converged:
        out.append(f"refinement did not converge in {max_iter} iterations")
    if not condition < CONDITION_WARNING:
        out.append(f"ill-conditioned normal equations (condition {condition:.2g}): the epipole or a plane is poorly constrained")
    return out


def refine_correspondences(
    corr: Correspondences, sigma_px: float = 1.0, max_iter: int = 50, loss: str = "huber", *,
    device: str | torch.device | None = None,
) -> RefineResult:
    """Move all points as little as possible (robustly, in sigma) onto one two-view model.

    Args:
        corr: the correspondences; plane 0 is the base plane and needs >= 4 points.
        sigma_px: the per-point detection noise (px, > 0) that displacements are measured in.
        max_iter: Levenberg-Marquardt iterations at most.
        loss: ``huber``, ``cauchy`` (both with scale :data:`ROBUST_SCALE` sigma) or ``l2``.
        device: torch device to solve on (default CPU).

    Raises:
        ValueError: bad arguments. GeometryError: the closed form cannot start it.
    """
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        raise ValueError(f"sigma_px must be a positive number, got {sigma_px}")
    if loss not in LOSSES:
        raise ValueError(f"unknown loss '{loss}': expected one of {', '.join(LOSSES)}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be at least 1, got {max_iter}")
    start = time.perf_counter()
    lay = _layout(corr)
    Ta, Tb = _similarity(lay.xa), _similarity(lay.xb)
    H, es, Vs, gammas = _closed_form(lay, corr, Ta, Tb)
    S = len(es)
    opts = {"dtype": torch.float64, "device": torch.device(device or "cpu")}
    xa0 = torch.tensor(_apply(Ta, lay.xa), **opts)
    obs = Observations(
        xa=xa0.expand(S, -1, -1),
        xb=torch.tensor(_apply(Tb, lay.xb), **opts).expand(S, -1, -1),
        plane=torch.tensor(lay.plane, dtype=torch.int64, device=opts["device"]),
        unit_px=(torch.tensor([[1.0 / Ta[0, 0], 1.0 / Tb[0, 0]]], **opts) / sigma_px).expand(S, -1),
    )
    m0 = Model(torch.tensor(H, **opts).expand(S, -1, -1), torch.tensor(es, **opts), torch.tensor(Vs, **opts),
               xa0.expand(S, -1, -1).clone(), torch.tensor(gammas, **opts))
    _, norms0 = _residual_norms(m0, obs)
    # All starts are solved together as one batch; the lowest final cost wins.
    with _single_thread(opts["device"]):
        m, iters, converged, cond, norms = _levenberg_marquardt(m0, obs, loss, max_iter)
    best = int(torch.argmin(robust_cost(norms, loss)))
    m = Model(*(getattr(m, f)[best : best + 1] for f in ("H", "e", "V", "xa", "gamma")))
    obs = Observations(obs.xa[:1], obs.xb[:1], obs.plane, obs.unit_px[:1])
    norms, cond = norms[best : best + 1], cond[best : best + 1]
    iters, converged = int(iters[best]), bool(converged[best])
    e, V = es[0], Vs[0]
    p = predict_b(m.H, m.e, m.V, m.xa, m.gamma, obs.plane)[0].cpu().numpy()
    Ta_inv, Tb_inv = np.linalg.inv(Ta), np.linalg.inv(Tb)
    xa_ref = _apply(Ta_inv, m.xa[0].cpu().numpy())
    xb_ref = _apply(Tb_inv, p[:, :2] / p[:, 2:3])
    Hn, en, Vn = (t[0].cpu().numpy() for t in (m.H, m.e, m.V))
    before = _transfer_px(H, e, V, lay, lay.xa, lay.xb, Ta, Tb)
    after = _transfer_px(Hn, en, Vn, lay, lay.xa, lay.xb, Ta, Tb)
    moved = np.stack([np.linalg.norm(xa_ref - lay.xa, axis=1), np.linalg.norm(xb_ref - lay.xb, axis=1)], 1)
    weights = robust_weights(norms, loss)[0].cpu().numpy()
    V_all = np.vstack([np.zeros((1, 3)), Vn])
    Hs = tuple(_px_homography(Hn + np.outer(en, V_all[k]), Ta, Tb_inv) for k in range(len(corr.planes)))
    e_px = Tb_inv @ en
    split = lambda v: tuple(v[lay.plane == k] for k in range(len(corr.planes)))  # noqa: E731
    corr_p, corr_o = _scatter(corr, lay, moved)
    w_p, w_o = _scatter(corr, lay, weights)
    cond_f = float(cond[0])
    return RefineResult(
        correspondences=_rebuild(corr, lay, xa_ref, xb_ref),
        homographies_ab=Hs,
        epipole_b=e_px / np.linalg.norm(e_px),
        plane_residuals_px_before=split(before),
        plane_residuals_px_after=split(after),
        parallax_residuals_px_before=before[lay.plane < 0],
        parallax_residuals_px_after=after[lay.plane < 0],
        plane_corrections_px=corr_p,
        object_corrections_px=corr_o,
        plane_weights=w_p,
        object_weights=w_o,
        cost_before=float(robust_cost(norms0, loss)[0]),  # the plain closed form
        cost_after=float(robust_cost(norms, loss)[0]),
        iterations=iters,
        converged=converged,
        condition=cond_f,
        seconds=time.perf_counter() - start,
        warnings=tuple(_warnings(norms[0].cpu().numpy(), converged, cond_f, max_iter)),
    )


def refine_batch(corrs: list[Correspondences], sigma_px: float = 1.0, max_iter: int = 50, loss: str = "huber", *,
                 device: str | torch.device | None = None) -> list[Correspondences | None]:
    """Refine copies of one set of correspondences (the same points, other values) in one batch.

    What :func:`refine_correspondences` does to each, but solved together: the
    bootstrap of :mod:`shadow.uncertainty` refines every noisy redraw of a run's
    points, and one batched Levenberg-Marquardt costs little more than one solve
    where eight separate ones cost eight. Only the refined correspondences come
    back; ``None`` for a copy whose closed form cannot start (its GeometryError).

    Args:
        corrs: correspondences with identical layout (points seen in both views alike).
        sigma_px, max_iter, loss: as :func:`refine_correspondences`.
    """
    if not corrs:
        return []
    lays = [_layout(c) for c in corrs]
    if any(lay.source != lays[0].source or not np.array_equal(lay.plane, lays[0].plane) for lay in lays):
        raise ValueError("refine_batch needs correspondences with one layout (the same points seen in both views)")
    Ta, Tb = _similarity(lays[0].xa), _similarity(lays[0].xb)
    starts, owner = [], []
    for i, (c, lay) in enumerate(zip(corrs, lays)):
        try:
            H, es, Vs, gammas = _closed_form(lay, c, Ta, Tb)
        except GeometryError:
            continue
        for j in range(len(es)):
            starts.append((H, es[j], Vs[j], gammas[j], lay))
            owner.append(i)
    out: list[Correspondences | None] = [None] * len(corrs)
    if not starts:
        return out
    opts = {"dtype": torch.float64, "device": torch.device(device or "cpu")}
    xa0 = torch.tensor(np.stack([_apply(Ta, st[4].xa) for st in starts]), **opts)
    obs = Observations(
        xa=xa0,
        xb=torch.tensor(np.stack([_apply(Tb, st[4].xb) for st in starts]), **opts),
        plane=torch.tensor(lays[0].plane, dtype=torch.int64, device=opts["device"]),
        unit_px=(torch.tensor([[1.0 / Ta[0, 0], 1.0 / Tb[0, 0]]], **opts) / sigma_px).expand(len(starts), -1),
    )
    m0 = Model(*(torch.tensor(np.stack([st[k] for st in starts]), **opts) for k in range(3)), xa0.clone(),
               torch.tensor(np.stack([st[3] for st in starts]), **opts))
    with _single_thread(opts["device"]):
        m, _, _, _, norms = _levenberg_marquardt(m0, obs, loss, max_iter, condition=False)
    cost = np.nan_to_num(robust_cost(norms, loss).cpu().numpy(), nan=np.inf)
    p = predict_b(m.H, m.e, m.V, m.xa, m.gamma, obs.plane).cpu().numpy()
    xa_n = m.xa.cpu().numpy()
    Ta_inv, Tb_inv = np.linalg.inv(Ta), np.linalg.inv(Tb)
    for i in set(owner):
        rows = [r for r, o in enumerate(owner) if o == i]
        best = min(rows, key=lambda r: cost[r])
        xa_ref, xb_ref = _apply(Ta_inv, xa_n[best]), _apply(Tb_inv, p[best, :, :2] / p[best, :, 2:3])
        out[i] = _rebuild(corrs[i], lays[i], xa_ref, xb_ref)
    return out


@contextmanager
def _single_thread(device: torch.device):
    """Run CPU torch on one thread: its many tiny ops lose more to thread hand-offs than
    they gain (10x slower with 2 threads on a loaded 2-core machine)."""
    if device.type != "cpu":
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _px_homography(H_n: np.ndarray, Ta: np.ndarray, Tb_inv: np.ndarray) -> np.ndarray:
    H = Tb_inv @ H_n @ Ta
    return H / np.linalg.norm(H)
