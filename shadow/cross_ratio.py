"""The paper's cross-ratio transfer of plane points between two views (Chuang & Kao 2006, §2).

This is the faithful baseline: five reference points on the plane, their pentagon
diagonals, and cross ratios along those diagonals, with the paper's stability rules:

- eq. (1)/(2): ``[A, B, C, D] = (AC * BD) / (BC * AD)`` with signed distances along
  the line; it is invariant under any projective map of the line;
- the closed form for the fourth point uses the coordinate axis whose denominator is
  not near zero ("only one of the two equations ... should be used");
- the three known points are chosen so that no distance in the denominator of (1)
  is small;
- a line is carried over by its meeting points with the two diagonals that cut it
  closest to 90 degrees.

Mathematically the construction is the plane projective transfer, i.e. the same map
as the homography of the five points (tested). It is kept to measure how much its
reliance on five points costs under noise, against a homography fitted to all points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .failure import Failed
from .homography import collinear_triples
from .projective import cross2, homogeneous, intersect_lines, line_through

__all__ = [
    "cross_ratio",
    "locate_fourth",
    "Pentagon",
    "make_pentagon",
    "choose_five",
    "transfer_lines",
    "transfer_points",
    "best_triple",
    "meetings_by_angle",
]


def _line_coordinate(points: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    return (points - origin) @ direction


def cross_ratio(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Cross ratio ``[A, B, C, D] = (AC * BD) / (BC * AD)`` of collinear points (paper eq. 1).

    Distances are signed, measured along the line through ``a`` and ``d``.

    Args:
        a, b, c, d: (..., 2) pixel coordinates of four collinear points.

    Returns:
        (...,) cross ratios.
    """
    a, b, c, d = (np.asarray(v, dtype=np.float64) for v in (a, b, c, d))
    direction = d - a
    direction = direction / np.linalg.norm(direction, axis=-1, keepdims=True)

    def coord(p: np.ndarray) -> np.ndarray:
        return ((p - a) * direction).sum(axis=-1)

    ta, tb, tc, td = coord(a), coord(b), coord(c), coord(d)
    return ((tc - ta) * (td - tb)) / ((tc - tb) * (td - ta))


def locate_fourth(ratio: np.ndarray, a: np.ndarray, b: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The point ``c`` on line ``ad`` with ``[a, b, c, d] = ratio`` (the paper's closed form).

    ``c_x = (R (a_x - d_x) b_x - a_x (b_x - d_x)) / (R (a_x - d_x) - (b_x - d_x))`` and the
    same in y. Only the axis with the larger denominator is used, as the paper
    prescribes for lines near-parallel to an axis; the other coordinate follows from
    the line through ``a`` and ``d``.

    Args:
        ratio: (...,) cross ratios.
        a, b, d: (..., 2) three known points on the line.

    Returns:
        (..., 2) pixel coordinates of ``c``.
    """
    ratio = np.asarray(ratio, dtype=np.float64)[..., None]
    a, b, d = (np.asarray(v, dtype=np.float64) for v in (a, b, d))
    num = ratio * (a - d) * b - a * (b - d)
    den = ratio * (a - d) - (b - d)
    axis = np.argmax(np.abs(den), axis=-1)[..., None]
    c_axis = np.take_along_axis(num, axis, -1) / np.take_along_axis(den, axis, -1)
    # Position along the line from the chosen coordinate: c = a + s (d - a).
    s = (c_axis - np.take_along_axis(a, axis, -1)) / np.take_along_axis(d - a, axis, -1)
    return a + s * (d - a)


@dataclass(frozen=True)
class Pentagon:
    """Five reference points in two views, with their diagonals and the points along them.

    Attributes:
        src, dst: (5, 2) reference points in pentagon order, in each view.
        diagonals: (5, 2) index pairs ``(i, i + 2)``.
        known_src, known_dst: (5, 4, 2) the four known points on each diagonal
            (its two ends and its meetings with the two diagonals that share no end).
    """

    src: np.ndarray
    dst: np.ndarray
    diagonals: np.ndarray
    known_src: np.ndarray
    known_dst: np.ndarray


def _diagonal_points(points: np.ndarray, diagonals: np.ndarray) -> np.ndarray:
    ph = homogeneous(points)
    lines = line_through(ph[diagonals[:, 0]], ph[diagonals[:, 1]])
    known = np.empty((5, 4, 2))
    for i, (p, q) in enumerate(diagonals):
        others = [j for j, (r, s) in enumerate(diagonals) if len({p, q, r, s}) == 4]
        meets = [intersect_lines(lines[i], lines[j]) for j in others]
        known[i, 0], known[i, 1] = points[p], points[q]
        known[i, 2:] = [m[:2] / m[2] for m in meets]
    return known


def choose_five(points: np.ndarray) -> np.ndarray:
    """Indices of the five reference points that are farthest from any three being collinear.

    The paper needs five points with no three collinear; among more, the set whose
    worst triangle is largest is the most stable. Brute force over the 12 most
    spread points keeps it cheap.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 5:
        raise ValueError(f"the cross-ratio transfer needs 5 reference points, got {len(points)}")
    candidates = np.arange(len(points))
    if len(points) > 12:
        hull_order = np.argsort(np.arctan2(*(points - points.mean(0)).T[::-1]))
        candidates = hull_order[np.linspace(0, len(points) - 1, 12).astype(int)]
    best, best_score = None, -1.0
    for combo in itertools.combinations(candidates, 5):
        sub = points[list(combo)]
        score = min(
            abs(cross2(sub[j] - sub[i], sub[k] - sub[i])) for i, j, k in itertools.combinations(range(5), 3)
        )
        if score > best_score:
            best, best_score = combo, score
    return np.array(best)


def make_pentagon(src: np.ndarray, dst: np.ndarray) -> Pentagon | Failed:
    """Build the pentagon construction from five corresponding reference points.

    Args:
        src, dst: (5, 2) pixels in the source and destination views.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != (5, 2) or dst.shape != (5, 2):
        raise ValueError(f"expected (5, 2) reference points, got {src.shape} and {dst.shape}")
    for name, pts in (("source", src), ("destination", dst)):
        if triples := collinear_triples(pts):
            return Failed(f"{name} reference points {triples[0]} are collinear")
    order = np.argsort(np.arctan2(*(src - src.mean(0)).T[::-1]))
    src, dst = src[order], dst[order]
    diagonals = np.array([(i, (i + 2) % 5) for i in range(5)])
    return Pentagon(src, dst, diagonals, _diagonal_points(src, diagonals), _diagonal_points(dst, diagonals))


def best_triple(known: np.ndarray, c: np.ndarray) -> tuple[int, int, int]:
    """The paper's triple rule: roles (a, b, d) among a diagonal's 4 known points (4, 2) that
    keep ``BC`` and ``AD``, the denominator of eq. (1), large for the point ``c`` (2,)."""
    best, best_score = (0, 1, 2), -1.0
    for a, b, d in itertools.permutations(range(4), 3):
        score = min(np.linalg.norm(known[b] - c), np.linalg.norm(known[d] - known[a]))
        if score > best_score:
            best, best_score = (a, b, d), score
    return best


def _transfer_on_diagonal(pent: Pentagon, diag: int, point_src: np.ndarray) -> np.ndarray:
    """Carry one point of diagonal ``diag`` to the destination by its cross ratio."""
    ks, kd = pent.known_src[diag], pent.known_dst[diag]
    a, b, d = best_triple(ks, point_src)
    ratio = cross_ratio(ks[a], ks[b], point_src, ks[d])
    return locate_fourth(ratio, kd[a], kd[b], kd[d])


def _diagonal_lines(points: np.ndarray, diagonals: np.ndarray) -> np.ndarray:
    ph = homogeneous(points)
    return line_through(ph[diagonals[:, 0]], ph[diagonals[:, 1]])


def meetings_by_angle(pent: Pentagon, line: np.ndarray, exclude: int | None = None) -> list[tuple[int, np.ndarray]]:
    """The paper's angle rule: the diagonals and their meeting points (index, (2,) pixels) with a
    (3,) line, those cutting it closest to 90 degrees first (parallel ones left out)."""
    lines = _diagonal_lines(pent.src, pent.diagonals)
    normal = line[:2] / np.linalg.norm(line[:2])
    ranked = []
    for i, dl in enumerate(lines):
        if i == exclude:
            continue
        meet = intersect_lines(line, dl)
        if abs(meet[2]) < 1e-12:
            continue
        sin_angle = abs(cross2(normal, dl[:2] / np.linalg.norm(dl[:2])))
        ranked.append((sin_angle, i, meet[:2] / meet[2]))
    ranked.sort(key=lambda r: -r[0])
    return [(i, p) for _, i, p in ranked]


def transfer_lines(pent: Pentagon, lines: np.ndarray) -> np.ndarray:
    """Carry image lines from the source view to the destination (paper §2, Figs. 4-5).

    Each line meets the two diagonals that cut it closest to 90° at K1, K2; their
    cross ratios along the diagonals locate k1, k2 in the destination, and the
    transferred line is ``k1 k2``.

    Args:
        lines: (N, 3) homogeneous lines in the source view.

    Returns:
        (N, 3) lines in the destination view.
    """
    out = np.empty((len(lines), 3))
    for n, line in enumerate(np.asarray(lines, dtype=np.float64)):
        meets = meetings_by_angle(pent, line)
        first_diag, k1 = meets[0]
        # The second meeting must be a different point (a line through a diagonal
        # crossing meets two diagonals there).
        k2_item = next((m for m in meets[1:] if np.linalg.norm(m[1] - k1) > 1e-6), None)
        if k2_item is None:
            raise ValueError("line meets all diagonals in one point; cannot transfer it")
        k1d = _transfer_on_diagonal(pent, first_diag, k1)
        k2d = _transfer_on_diagonal(pent, k2_item[0], k2_item[1])
        out[n] = line_through(homogeneous(k1d), homogeneous(k2d))
    return out


def _line_via_reference(pent: Pentagon, point: np.ndarray, ref: int) -> np.ndarray:
    """Carry the line through ``point`` and reference vertex ``ref``: it keeps ``ref`` and one diagonal meeting."""
    line = line_through(homogeneous(point), homogeneous(pent.src[ref]))
    for diag, meet in meetings_by_angle(pent, line):
        if ref in pent.diagonals[diag]:
            continue
        return line_through(homogeneous(pent.dst[ref]), homogeneous(_transfer_on_diagonal(pent, diag, meet)))
    raise ValueError("no diagonal crosses the line; cannot transfer it")


def transfer_points(pent: Pentagon, points: np.ndarray) -> np.ndarray:
    """Carry plane points to the destination view as the meeting of two transferred lines.

    Each point is joined to the two reference vertices whose joining lines are closest
    to perpendicular at the point (and not too close to it); each line is carried by
    the paper's cross-ratio construction and the two images meet at the transferred
    point.

    Args:
        points: (N, 2) plane points in the source view.

    Returns:
        (N, 2) points in the destination view.
    """
    points = np.asarray(points, dtype=np.float64)
    out = np.empty_like(points)
    for n, p in enumerate(points):
        offsets = pent.src - p
        dist = np.linalg.norm(offsets, axis=1)
        usable = [i for i in range(5) if dist[i] > 1e-6 * max(dist.max(), 1.0)]
        best, best_score = None, -1.0
        for i, j in itertools.combinations(usable, 2):
            sin_angle = abs(cross2(offsets[i] / dist[i], offsets[j] / dist[j]))
            if sin_angle > best_score:
                best, best_score = (i, j), sin_angle
        meet = intersect_lines(_line_via_reference(pent, p, best[0]), _line_via_reference(pent, p, best[1]))
        out[n] = meet[:2] / meet[2]
    return out
