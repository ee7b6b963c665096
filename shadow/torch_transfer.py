"""The paper's cross-ratio transfer (Chuang & Kao 2006, §2) and the homography, in torch.

The same construction as :mod:`shadow.cross_ratio`, written so that it is
differentiable in the five reference points of both views and in the transferred
points or lines:

- eq. (1): ``[A, B, C, D] = (AC * BD) / (BC * AD)`` with signed distances along ``AD``;
- the closed form for the fourth point, on the coordinate axis with the larger
  denominator;
- the pentagon's diagonals ``(i, i + 2)`` and the meeting points of each with the two
  diagonals that share no end;
- a line is carried by its meetings with the two diagonals closest to 90 degrees;
- a point is the meeting of the carried lines through it and two reference vertices.

Every discrete choice of the numpy code (the pentagon order, which reference pair,
which diagonal, which triple of known points, which axis) is made once from the
values by a *plan* (computed by the numpy code's own rules, on detached values) and
then held fixed, so the transfer is a smooth function of its inputs around them.

Beside it, :func:`fit_homography` is a differentiable normalised DLT (H&Z Alg. 4.2,
the same steps as :func:`shadow.homography.fit_homography`) and
:func:`apply_homography` the direct ``H`` parameter transfer.

All functions are batch-first (a leading batch dimension ``B`` on every tensor) and
take dtype and device from their inputs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch

from . import cross_ratio as np_cr
from .failure import Failed
from .homography import collinear_triples

__all__ = [
    "homogeneous",
    "cross_ratio",
    "fourth_axis",
    "locate_fourth",
    "Pentagon",
    "make_pentagon",
    "PointPlan",
    "LinePlan",
    "plan_points",
    "plan_lines",
    "transfer_points",
    "transfer_lines",
    "fit_homography",
    "apply_homography",
]

DIAGONALS = np.array([(i, (i + 2) % 5) for i in range(5)])
# For each diagonal, the two diagonals that share no end with it (in index order).
_OTHERS = np.array([[j for j, (r, s) in enumerate(DIAGONALS) if len({p, q, r, s}) == 4] for p, q in DIAGONALS])


def homogeneous(x: torch.Tensor) -> torch.Tensor:
    """(..., 2) pixels to (..., 3) homogeneous points with w = 1."""
    return torch.cat([x, torch.ones_like(x[..., :1])], dim=-1)


def _euclid(p: torch.Tensor) -> torch.Tensor:
    return p[..., :2] / p[..., 2:3]


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().to(torch.float64).numpy()


def cross_ratio(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """Cross ratio ``(AC * BD) / (BC * AD)`` of collinear points (paper eq. 1), (...,).

    Args:
        a, b, c, d: (..., 2) pixel coordinates; distances are signed along ``a -> d``.
    """
    u = d - a
    u = u / u.norm(dim=-1, keepdim=True)

    def coord(p):
        return ((p - a) * u).sum(-1)

    ta, tb, tc, td = coord(a), coord(b), coord(c), coord(d)
    return ((tc - ta) * (td - tb)) / ((tc - tb) * (td - ta))


def _fourth_terms(ratio, a, b, d):
    r = ratio[..., None]
    return r * (a - d) * b - a * (b - d), r * (a - d) - (b - d)


def fourth_axis(ratio: torch.Tensor, a: torch.Tensor, b: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """The paper's axis choice: (...,) int64, the coordinate with the larger denominator."""
    with torch.no_grad():
        _, den = _fourth_terms(ratio, a, b, d)
        return den.abs().argmax(dim=-1)


def locate_fourth(ratio: torch.Tensor, a: torch.Tensor, b: torch.Tensor, d: torch.Tensor, axis: torch.Tensor | None = None) -> torch.Tensor:
    """The point ``c`` on line ``ad`` with ``[a, b, c, d] = ratio`` (the paper's closed form), (..., 2).

    Args:
        ratio: (...,) cross ratios. a, b, d: (..., 2) known points.
        axis: (...,) int64 axis to solve on; chosen from the values when omitted.
    """
    if axis is None:
        axis = fourth_axis(ratio, a, b, d)
    num, den = _fourth_terms(ratio, a, b, d)
    ax = axis[..., None]
    c_ax = num.gather(-1, ax) / den.gather(-1, ax)
    s = (c_ax - a.gather(-1, ax)) / (d - a).gather(-1, ax)
    return a + s * (d - a)


@dataclass(frozen=True)
class Pentagon:
    """The pentagon construction of a batch of five reference point pairs.

    Attributes:
        src, dst: (B, 5, 2) reference points in pentagon order (sorted by angle about
            the source centroid), in the source and destination views.
        order: (B, 5) int64: ``src = src_in[order]``.
        known_src, known_dst: (B, 5, 4, 2) the four known points of each diagonal: its
            two ends and its meetings with the two diagonals that share no end.
    """

    src: torch.Tensor
    dst: torch.Tensor
    order: torch.Tensor
    known_src: torch.Tensor
    known_dst: torch.Tensor


def _diagonal_lines(points: torch.Tensor) -> torch.Tensor:
    """(B, 5, 3) lines of the diagonals of (B, 5, 2) points."""
    ph = homogeneous(points)
    return torch.linalg.cross(ph[:, DIAGONALS[:, 0]], ph[:, DIAGONALS[:, 1]], dim=-1)


def _known_points(points: torch.Tensor) -> torch.Tensor:
    lines = _diagonal_lines(points)
    meets = torch.linalg.cross(lines[:, :, None, :].expand(-1, -1, 2, -1), lines[:, _OTHERS], dim=-1)
    ends = torch.stack([points[:, DIAGONALS[:, 0]], points[:, DIAGONALS[:, 1]]], dim=2)
    return torch.cat([ends, _euclid(meets)], dim=2)


def make_pentagon(src: torch.Tensor, dst: torch.Tensor, order: torch.Tensor | None = None) -> Pentagon | Failed:
    """Differentiable pentagon of five corresponding reference points (paper §2).

    Args:
        src, dst: (B, 5, 2) pixels in the source and destination views.
        order: (B, 5) int64 pentagon order to hold fixed (from an earlier pentagon's
            ``order``); made from the values (angle about the source centroid) when omitted.

    Returns:
        :class:`Pentagon`, or :class:`Failed` when a batch member has three collinear
        reference points (the numpy rule, :func:`shadow.homography.collinear_triples`).
    """
    if src.shape != dst.shape or src.dim() != 3 or src.shape[1:] != (5, 2):
        raise ValueError(f"expected two (B, 5, 2) tensors, got {tuple(src.shape)} and {tuple(dst.shape)}")
    s_np, d_np = _np(src), _np(dst)
    for b in range(len(s_np)):
        for name, pts in (("source", s_np[b]), ("destination", d_np[b])):
            if triples := collinear_triples(pts):
                return Failed(f"batch {b}: {name} reference points {triples[0]} are collinear")
    if order is None:
        order = torch.as_tensor(np.stack([np.argsort(np.arctan2(*(p - p.mean(0)).T[::-1])) for p in s_np]), device=src.device)
    order_t = order
    idx = order_t[..., None].expand(-1, -1, 2)
    src_o, dst_o = src.gather(1, idx), dst.gather(1, idx)
    return Pentagon(src_o, dst_o, order_t, _known_points(src_o), _known_points(dst_o))


def _numpy_pentagon(pent: Pentagon, b: int) -> np_cr.Pentagon:
    s, d = _np(pent.src[b]), _np(pent.dst[b])
    return np_cr.Pentagon(s, d, DIAGONALS, _np(pent.known_src[b]), _np(pent.known_dst[b]))


def _diagonal_choice(pent_np: np_cr.Pentagon, diag: int, point: np.ndarray) -> tuple[tuple[int, int, int], int]:
    """The numpy rules for carrying ``point`` along ``diag``: the triple (a, b, d) and the axis."""
    ks, kd = pent_np.known_src[diag], pent_np.known_dst[diag]
    a, b, d = np_cr.best_triple(ks, point)
    ratio = np_cr.cross_ratio(ks[a], ks[b], point, ks[d])
    den = ratio * (kd[a] - kd[d]) - (kd[b] - kd[d])
    return (a, b, d), int(np.argmax(np.abs(den)))


def _take(t: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows ``t[b, idx[b, n]]``: t (B, M, ...), idx (B, N) -> (B, N, ...)."""
    return t[torch.arange(t.shape[0], device=t.device)[:, None], idx]


@dataclass(frozen=True)
class PointPlan:
    """The discrete choices of the point transfer (all int64).

    Attributes:
        refs: (B, N, 2) the two reference vertices joined to each point.
        diags: (B, N, 2) the diagonal that carries each of the two lines.
        triples: (B, N, 2, 3) roles (a, b, d) among that diagonal's four known points.
        axes: (B, N, 2) coordinate axis of the closed form in the destination.
    """

    refs: torch.Tensor
    diags: torch.Tensor
    triples: torch.Tensor
    axes: torch.Tensor


@dataclass(frozen=True)
class LinePlan:
    """The discrete choices of the line transfer: the two diagonals cut closest to 90
    degrees, (B, N, 2); their triples (B, N, 2, 3); axes (B, N, 2). All int64."""

    diags: torch.Tensor
    triples: torch.Tensor
    axes: torch.Tensor


def _reference_pair(src: np.ndarray, p: np.ndarray) -> tuple[int, int]:
    """The numpy rule: the two reference vertices whose lines to ``p`` are closest to perpendicular."""
    offsets = src - p
    dist = np.linalg.norm(offsets, axis=1)
    usable = [i for i in range(5) if dist[i] > 1e-6 * max(dist.max(), 1.0)]
    best, best_score = None, -1.0
    for i, j in itertools.combinations(usable, 2):
        sin_angle = abs(np_cr.cross2(offsets[i] / dist[i], offsets[j] / dist[j]))
        if sin_angle > best_score:
            best, best_score = (i, j), sin_angle
    return best


def _plan_tensors(device, *arrays) -> tuple[torch.Tensor, ...]:
    return tuple(torch.as_tensor(np.asarray(a, dtype=np.int64), device=device) for a in arrays)


def plan_points(pent: Pentagon, points: torch.Tensor) -> PointPlan:
    """Make the point transfer's choices from the values, by the numpy code's rules.

    Args:
        pent: the pentagon. points: (B, N, 2) source-view points.
    """
    pts = _np(points)
    B, N = pts.shape[:2]
    refs, diags, triples, axes = (np.zeros((B, N, 2), int), np.zeros((B, N, 2), int), np.zeros((B, N, 2, 3), int), np.zeros((B, N, 2), int))
    for b in range(B):
        pn = _numpy_pentagon(pent, b)
        for n, p in enumerate(pts[b]):
            refs[b, n] = _reference_pair(pn.src, p)
            for slot, ref in enumerate(refs[b, n]):
                line = np.cross(np.append(p, 1.0), np.append(pn.src[ref], 1.0))
                diag, meet = next(((d, m) for d, m in np_cr.meetings_by_angle(pn, line) if ref not in pn.diagonals[d]), (None, None))
                if diag is None:
                    raise ValueError(f"point {n} of batch {b}: no diagonal crosses its line to reference {ref}")
                diags[b, n, slot] = diag
                triples[b, n, slot], axes[b, n, slot] = _diagonal_choice(pn, diag, meet)
    return PointPlan(*_plan_tensors(points.device, refs, diags, triples, axes))


def plan_lines(pent: Pentagon, lines: torch.Tensor) -> LinePlan:
    """Make the line transfer's choices from the values, by the numpy code's rules.

    Args:
        pent: the pentagon. lines: (B, N, 3) homogeneous lines in the source view.
    """
    ls = _np(lines)
    B, N = ls.shape[:2]
    diags, triples, axes = np.zeros((B, N, 2), int), np.zeros((B, N, 2, 3), int), np.zeros((B, N, 2), int)
    for b in range(B):
        pn = _numpy_pentagon(pent, b)
        for n, line in enumerate(ls[b]):
            meets = np_cr.meetings_by_angle(pn, line)
            first = meets[0]
            second = next((m for m in meets[1:] if np.linalg.norm(m[1] - first[1]) > 1e-6), None)
            if second is None:
                raise ValueError(f"line {n} of batch {b} meets all diagonals in one point; cannot transfer it")
            for slot, (diag, meet) in enumerate((first, second)):
                diags[b, n, slot] = diag
                triples[b, n, slot], axes[b, n, slot] = _diagonal_choice(pn, diag, meet)
    return LinePlan(*_plan_tensors(lines.device, diags, triples, axes))


def _carry(pent: Pentagon, line: torch.Tensor, diag: torch.Tensor, triple: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Meet of source lines (B, N, 3) with diagonals ``diag`` (B, N), carried to the destination (B, N, 2)."""
    meet = _euclid(torch.linalg.cross(line, _take(_diagonal_lines(pent.src), diag), dim=-1))
    ks, kd = _take(pent.known_src, diag), _take(pent.known_dst, diag)  # (B, N, 4, 2)
    pick = lambda k, i: k.gather(2, triple[..., i, None, None].expand(-1, -1, 1, 2))[:, :, 0]  # noqa: E731
    ratio = cross_ratio(pick(ks, 0), pick(ks, 1), meet, pick(ks, 2))
    return locate_fourth(ratio, pick(kd, 0), pick(kd, 1), pick(kd, 2), axis)


def transfer_points(pent: Pentagon, points: torch.Tensor, plan: PointPlan | None = None) -> torch.Tensor:
    """Carry plane points to the destination as the meeting of two carried lines (paper §2).

    Args:
        pent: the pentagon. points: (B, N, 2) source-view pixels.
        plan: the discrete choices; made from the values when omitted (pass one in to
            hold them fixed, e.g. under ``gradcheck`` or inside an optimisation).

    Returns:
        (B, N, 2) destination-view pixels.
    """
    plan = plan_points(pent, points) if plan is None else plan
    ph = homogeneous(points)
    src_h, dst_h = homogeneous(pent.src), homogeneous(pent.dst)
    carried = []
    for slot in range(2):
        ref = plan.refs[..., slot]
        line = torch.linalg.cross(ph, _take(src_h, ref), dim=-1)
        c = _carry(pent, line, plan.diags[..., slot], plan.triples[..., slot, :], plan.axes[..., slot])
        carried.append(torch.linalg.cross(_take(dst_h, ref), homogeneous(c), dim=-1))
    return _euclid(torch.linalg.cross(carried[0], carried[1], dim=-1))


def transfer_lines(pent: Pentagon, lines: torch.Tensor, plan: LinePlan | None = None) -> torch.Tensor:
    """Carry source-view lines to the destination by two diagonal meetings (paper §2, Figs. 4-5).

    Args:
        pent: the pentagon. lines: (B, N, 3) homogeneous source lines.
        plan: the discrete choices; made from the values when omitted.

    Returns:
        (B, N, 3) destination lines ``k1 x k2`` (not normalised, as the numpy code).
    """
    plan = plan_lines(pent, lines) if plan is None else plan
    k1, k2 = (_carry(pent, lines, plan.diags[..., s], plan.triples[..., s, :], plan.axes[..., s]) for s in range(2))
    return torch.linalg.cross(homogeneous(k1), homogeneous(k2), dim=-1)


# --- the homography form ------------------------------------------------------------------


def _hartley(points: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) similarity: centroid to 0, mean distance to sqrt(2) (differentiable)."""
    centre = points.mean(dim=1)
    spread = (points - centre[:, None]).norm(dim=-1).mean(dim=1)
    s = (2.0**0.5) / spread
    T = torch.zeros(points.shape[0], 3, 3, dtype=points.dtype, device=points.device)
    T[:, 0, 0], T[:, 1, 1], T[:, 2, 2] = s, s, 1.0
    T[:, :2, 2] = -s[:, None] * centre
    return T


def fit_homography(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """Differentiable normalised DLT ``dst ~ H src`` (H&Z Alg. 4.2), as :func:`shadow.homography.fit_homography`.

    Unit Frobenius norm, oriented so that the median ``(H src~)_w`` is positive (the
    sign is a choice made from the values). No degeneracy checks: run the numpy fit
    for those. Differentiable where the smallest singular value is simple.

    Args:
        src, dst: (B, N, 2) pixels, N >= 4.

    Returns:
        (B, 3, 3).
    """
    if src.shape != dst.shape or src.dim() != 3 or src.shape[-1] != 2 or src.shape[1] < 4:
        raise ValueError(f"expected two (B, N >= 4, 2) tensors, got {tuple(src.shape)} and {tuple(dst.shape)}")
    t_src, t_dst = _hartley(src), _hartley(dst)
    a = homogeneous(src) @ t_src.transpose(1, 2)
    b = homogeneous(dst) @ t_dst.transpose(1, 2)
    zeros = torch.zeros_like(a)
    rows_u = torch.cat([zeros, -b[..., 2:3] * a, b[..., 1:2] * a], dim=-1)
    rows_v = torch.cat([b[..., 2:3] * a, zeros, -b[..., 0:1] * a], dim=-1)
    A = torch.cat([rows_u, rows_v], dim=1)
    if A.shape[1] < 9:  # four points: pad so the reduced SVD keeps the null vector
        A = torch.cat([A, A.new_zeros(A.shape[0], 9 - A.shape[1], 9)], dim=1)
    _, _, vh = torch.linalg.svd(A, full_matrices=False)
    H = torch.linalg.inv(t_dst) @ vh[:, -1].reshape(-1, 3, 3) @ t_src
    H = H / H.flatten(1).norm(dim=-1)[:, None, None]
    w = _np((homogeneous(src) @ H.transpose(1, 2))[..., 2])
    sign = torch.as_tensor(np.where(np.median(w, axis=1) < 0, -1.0, 1.0), dtype=H.dtype, device=H.device)
    return H * sign[:, None, None]


def apply_homography(H: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """The direct transfer ``pi(H x~)``: H (B, 3, 3), points (B, N, 2) -> (B, N, 2)."""
    return _euclid(homogeneous(points) @ H.transpose(1, 2))
