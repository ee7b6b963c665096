"""Faces of untextured polyhedra, and the epipole from their corners matched across views.

A rough-plastic object under diffuse light shows each planar face as one flat colour,
and that colour is nearly the same in both views (the diffuse part does not depend on
the viewpoint). So:

* :func:`face_polygons` splits an object's silhouette into faces: seeds are the
  regions between colour edges, ``cv2.watershed`` grows them to the edges, and each
  face is fitted with the fewest-vertex polygon (:func:`detectors.corners.fit_polygon`).
* :func:`face_pairings` pairs the faces of A and B that have the same colour and, for
  each pair, lists every order-preserving cyclic matching of their corners (a polygon
  fit may add or drop a corner, so the longer outline gives up the extra ones).
* :func:`epipole_from_faces` finds the epipole ``e_b`` that the most corners agree
  with: a corner pair ``(x_a, x_b)`` off the plane lies on the epipolar line
  ``e_b x H x_a``. Hypotheses come from single pairings and from two pairings of
  different faces together; each is scored by how many corners of every face pair
  (its best matching) lie within ``tol_px`` of their lines; the best is refitted to
  its supporters. A face pair contributes one matching at most, so that a face's
  many near-identical variants do not vote many times.

The vertices that agree with the chosen epipole are the object's matched corners.
Objects with no flat faces (spheres, cylinders' sides) give no pairing; they still
count through their flat caps.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from shadow.epipolar import epipolar_residuals_px, parallax_lines, parallax_px
from shadow.failure import Failed
from shadow.projective import homogeneous, right_singular

from .corners import fit_polygon
from .masks import window
from .options import FaceOptions
from .silhouettes import transfer

__all__ = ["FaceOptions", "Face", "Pairing", "FaceEpipole", "face_polygons", "face_pairings", "epipole_from_faces",
           "pairings_for_epipole", "merge_corners", "without_flat_vertices",
           "tangent_residual_px"]


@dataclass(frozen=True)
class Face:
    """One face of an object in one view: (V, 2) outline in boundary order and mean Lab colour."""

    polygon: np.ndarray
    colour: np.ndarray


@dataclass(frozen=True)
class Pairing:
    """One cyclic matching of the corners of a face of A with a face of B.

    Attributes:
        face: index of the face pair (pairings of one face pair share it).
        group: the object it belongs to (the caller's index).
        x_a, x_b: (K, 2) matched corners.
        off: (K,) bool, corners off the plane (parallax >= ``base_px``).
    """

    face: int
    group: int
    x_a: np.ndarray
    x_b: np.ndarray
    off: np.ndarray


@dataclass(frozen=True)
class FaceEpipole:
    """The epipole that the most face corners agree with.

    Attributes:
        e_b: (3,) unit homogeneous epipole in B.
        support: off-plane corners within ``tol_px`` of their epipolar lines.
        rival_support: the best support of an epipole more than 5 degrees (seen from the
            objects) away from ``e_b``: close to ``support`` means ambiguous.
        chosen: each face pair's matching that agrees with ``e_b``.
        hypotheses: how many epipoles were scored.
        tangency_px: the silhouettes' tangency miss under ``e_b`` (0 without hulls).
        tie_margin_px: how much worse the tangency of the best equally supported
            direction more than 5 degrees away is (inf: none). Small means the corners
            and the silhouettes cannot tell two directions apart.
    """

    e_b: np.ndarray
    support: int
    rival_support: int
    chosen: list[Pairing]
    hypotheses: int
    tangency_px: float = 0.0
    tie_margin_px: float = float("inf")


def _colour_gradient(lab: np.ndarray) -> np.ndarray:
    """(H, W) float32: the largest Sobel gradient magnitude over the three Lab channels."""
    mag = np.zeros(lab.shape[:2], np.float32)
    for c in range(3):
        ch = lab[..., c].astype(np.float32)
        mag = np.maximum(mag, np.hypot(cv2.Sobel(ch, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(ch, cv2.CV_32F, 0, 1, ksize=3)))
    return mag


def face_polygons(image: np.ndarray, mask: np.ndarray, options: FaceOptions = FaceOptions()) -> list[Face]:
    """The flat-coloured faces inside one object's silhouette (module docstring).

    Args:
        image: (H, W, 3) uint8 BGR image.
        mask: (H, W) bool silhouette of one object.
    """
    if not mask.any():
        return []
    # Every step is local (blur, gradient and morphology reach 6 px; the watershed floods
    # only the mask dilated by 3 px), so the regions are found on the crop about the mask.
    rows, cols = window(mask, FACE_WINDOW_PX)
    faces = []
    for crop, colour in _face_regions(image[rows, cols], mask[rows, cols], options):
        region = np.zeros(mask.shape, bool)
        region[rows, cols] = crop
        poly = fit_polygon(region, options.polygon_tol_px, max_vertices=12)
        if not isinstance(poly, Failed):
            faces.append(Face(without_flat_vertices(poly.vertices, options.polygon_tol_px), colour))
    return faces


# The margin of face_polygons' crop: beyond what its local steps reach, so that the crop's
# border changes no pixel they read.
FACE_WINDOW_PX = 16


def _face_regions(image: np.ndarray, mask: np.ndarray, options: FaceOptions) -> list[tuple[np.ndarray, np.ndarray]]:
    """(region, mean Lab colour) of each face: seeds between colour edges, grown by watershed."""
    colour = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    lab = cv2.cvtColor(cv2.GaussianBlur(colour, (0, 0), 1.0), cv2.COLOR_BGR2LAB)
    m8 = mask.astype(np.uint8)
    inner = cv2.erode(m8, np.ones((5, 5), np.uint8)) > 0
    edges = cv2.dilate((_colour_gradient(lab) > options.edge_threshold).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    n, seeds, stats, _ = cv2.connectedComponentsWithStats((inner & ~edges).astype(np.uint8), connectivity=4)
    keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= options.min_face_px]
    if not keep:
        return []
    markers = np.zeros(mask.shape, np.int32)
    markers[cv2.dilate(m8, np.ones((7, 7), np.uint8)) == 0] = 1
    for k, i in enumerate(keep):
        markers[seeds == i] = k + 2
    cv2.watershed(np.ascontiguousarray(colour), markers)
    grown_mask = cv2.dilate(m8, np.ones((3, 3), np.uint8)) > 0
    return [((cv2.dilate((markers == k + 2).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0) & grown_mask,
             lab[seeds == i].mean(axis=0)) for k, i in enumerate(keep)]


def without_flat_vertices(polygon: np.ndarray, tol_px: float) -> np.ndarray:
    """The polygon less the vertices that lie within ``tol_px`` of the outline without them.

    A face's outline fit (within ``tol_px`` of its region's boundary) keeps a vertex
    wherever the region bulges, for example a watershed edge that wanders by a pixel
    or two; such a vertex is no corner of the face, and a spurious vertex in both
    views leaves no order-preserving matching of the true corners
    (:func:`face_pairings` drops vertices from the longer outline only). The flattest
    vertex (nearest the segment joining its neighbours) is removed while it is within
    ``tol_px`` and more than 3 vertices are left. Written here rather than with
    ``cv2.approxPolyDP(closed=True)``: that keeps the end points of its first split
    whatever their flatness, and its last pass drops a vertex only within tol/sqrt(2).
    """
    out = np.asarray(polygon, dtype=np.float64)
    while len(out) > 3:
        before, after = np.roll(out, 1, axis=0), np.roll(out, -1, axis=0)
        chord = after - before
        t = np.clip(((out - before) * chord).sum(1) / np.maximum((chord * chord).sum(1), 1e-12), 0.0, 1.0)
        flatness = np.linalg.norm(out - (before + t[:, None] * chord), axis=1)
        k = int(np.argmin(flatness))
        if flatness[k] > tol_px:
            break
        out = np.delete(out, k, axis=0)
    return out


def face_pairings(faces_a: list[Face], faces_b: list[Face], H_ab: np.ndarray, face_offset: int = 0,
                  group: int = 0, options: FaceOptions = FaceOptions()) -> list[Pairing]:
    """Every order-preserving cyclic corner matching of same-coloured faces (module docstring).

    Matchings with fewer than two off-plane corners, or a corner moved further than
    ``max_parallax`` times the face pair's size, are left out.
    """
    out = []
    pair = face_offset
    for fa, fb in itertools.product(faces_a, faces_b):
        if np.linalg.norm(fa.colour - fb.colour) > options.max_colour_diff:
            continue
        pa, pb = fa.polygon, fb.polygon
        k = min(len(pa), len(pb))
        if abs(len(pa) - len(pb)) > 2:  # not the same face, or one badly fitted
            continue
        reach = options.max_parallax * max(np.ptp(pa, axis=0).max(), np.ptp(pb, axis=0).max())
        found = False
        for ia in itertools.combinations(range(len(pa)), k):
            xa = pa[list(ia)]
            hxa = transfer(H_ab, xa)
            for ib in itertools.combinations(range(len(pb)), k):
                for shift in range(k):
                    xb = np.roll(pb[list(ib)], -shift, axis=0)
                    parallax = np.linalg.norm(xb - hxa, axis=1)
                    off = parallax >= options.base_px
                    if off.sum() < 2 or parallax.max() > reach:
                        continue
                    out.append(Pairing(pair, group, xa, xb, off))
                    found = True
        pair += found
    return out


def _meet(lines: np.ndarray) -> np.ndarray:
    """(h, K, 3) stacks of lines (zero rows ignored) to their (h, 3) least-squares meets."""
    e = right_singular(lines)[1][:, -1]
    return e / np.linalg.norm(e, axis=1, keepdims=True)


class _Corners:
    """Every pairing's off-plane corners, flattened, for scoring many epipoles at once."""

    def __init__(self, H_ab: np.ndarray, pairings: list[Pairing]):
        self.pairings = pairings
        xa = np.vstack([p.x_a[p.off] for p in pairings])
        xb = np.vstack([p.x_b[p.off] for p in pairings])
        self.hxa = homogeneous(transfer(H_ab, xa))
        self.xb = homogeneous(xb)
        counts = np.array([p.off.sum() for p in pairings])
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.counts = counts
        self.face = np.array([p.face for p in pairings])
        if np.any(np.diff(self.face) < 0):
            raise ValueError("pairings must be ordered by face pair")
        self.face_starts = np.flatnonzero(np.diff(self.face, prepend=-1))

    def residuals(self, E: np.ndarray) -> np.ndarray:
        """(h, P) distance of every corner of B to its epipolar line under each epipole.

        The line is ``L = H x_a x e``, so ``L . x_b = e . (x_b x H x_a)`` and its first two
        coordinates are linear in ``e`` too: three (h, 3) x (3, P) products score every
        hypothesis against every corner.
        """
        hx, hy, hz = self.hxa.T
        zero = np.zeros_like(hx)
        L_x = E @ np.stack([zero, -hz, hy])  # (H x_a x e)_x = hy e_z - hz e_y
        L_y = E @ np.stack([hz, zero, -hx])
        along = E @ np.cross(self.xb, self.hxa).T
        return np.abs(along) / np.maximum(np.hypot(L_x, L_y), 1e-12)

    def support(self, E: np.ndarray, tol: float) -> np.ndarray:
        """(h,) total support of each epipole: per face pair, its best matching's agreeing corners.

        Scored in chunks of at most ~1e6 epipole-corner pairs, so memory stays bounded.
        """
        step = max(1, 1_000_000 // len(self.xb))
        out = np.empty(len(E), np.int64)
        for s in range(0, len(E), step):
            worst = np.maximum.reduceat(self.residuals(E[s:s + step]), self.starts, axis=1)
            votes = np.where(worst < tol, self.counts[None], 0)
            out[s:s + step] = np.maximum.reduceat(votes, self.face_starts, axis=1).sum(axis=1)
        return out

    def chosen(self, e: np.ndarray, tol: float) -> list[Pairing]:
        """Each face pair's best matching under one epipole (none where no matching agrees)."""
        worst = np.maximum.reduceat(self.residuals(e[None])[0], self.starts)
        votes = np.where(worst < tol, self.counts, 0)
        out = []
        for lo, hi in zip(self.face_starts, [*self.face_starts[1:], len(votes)]):
            j = lo + int(np.lexsort((worst[lo:hi], -votes[lo:hi]))[0])  # most votes, then the tightest
            if votes[j] > 0:
                out.append(self.pairings[j])
        return out


def _hypotheses(H_ab: np.ndarray, pairings: list[Pairing], max_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """Epipoles from single pairings and from two pairings of different faces.

    Each is the least-squares meet of the pairings' parallax lines, each line weighted by
    its corner's parallax, as :func:`_refit` weights them: a corner's distance to its
    epipolar line is its parallax times the sine of its line's angle to the true one, so
    the weighted meet nearly minimizes the pixel residuals that the support counts. Unweighted,
    a corner a few pixels off the plane (a base corner the outline fit put 3-10 px from
    the contact) has a line that points anywhere, and it tilts the meet as much as a
    corner of 75 px parallax: the long corners then miss by more than ``tol_px``, and no
    hypothesis near the true epipole has any support (multi_objects with noise of sd 8:
    none of 2228 did, under 15 corners that agree with the cameras' epipole within 3 px).
    """
    lines = [parallax_lines(H_ab, p.x_a[p.off], p.x_b[p.off]) * parallax_px(H_ab, p.x_a[p.off], p.x_b[p.off])[:, None]
             for p in pairings]
    width = max(len(x) for x in lines)
    singles = np.zeros((len(lines), 2 * width, 3))
    for i, ln in enumerate(lines):
        singles[i, :len(ln)] = ln
    n = len(lines)
    face = np.array([p.face for p in pairings])
    if n * (n - 1) // 2 <= 4 * max_pairs:
        i, j = np.triu_indices(n, 1)
    else:  # draw pairs directly: all n^2 / 2 of them would not fit for large n
        i, j = rng.integers(0, n, (2, 4 * max_pairs))
        i, j = np.minimum(i, j), np.maximum(i, j)
        i, j = np.unique(np.stack([i, j]), axis=1)
    keep = (face[i] != face[j]) & (i != j)
    i, j = i[keep], j[keep]
    if len(i) > max_pairs:
        pick = rng.choice(len(i), max_pairs, replace=False)
        i, j = i[pick], j[pick]
    doubles = singles[i].copy()
    doubles[:, width:] = singles[j, :width]
    return np.vstack([_meet(singles), _meet(doubles)]) if len(i) else _meet(singles)


def _angle_deg(e: np.ndarray, f: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(h,) angle at ``centre`` between the directions to epipoles ``e`` (h, 3) and ``f`` (3,)."""
    d1 = e[:, :2] - centre[None] * e[:, 2:3]
    d2 = f[:2] - centre * f[2]
    cos = np.abs(d1 @ d2) / np.maximum(np.linalg.norm(d1, axis=1) * np.linalg.norm(d2), 1e-300)
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def tangent_residual_px(H_ab: np.ndarray, e_b: np.ndarray, hulls: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Epipolar tangency of the silhouettes under ``e_b``: summed miss in px (Hartley & Zisserman §11.9).

    The two lines from ``e_a = H^-1 e_b`` that touch A's silhouette are epipolar lines;
    mapped to B by ``H^-T`` they must touch B's silhouette too. Each miss is the
    distance of B's outline from touching (gap or overlap). A tangent at a contact
    point with the plane holds for any epipole; the other one tells directions apart
    even where the face corners cannot.

    Args:
        hulls: per object, (K, 2) convex outlines in A and in B.
    """
    e_a = np.linalg.solve(H_ab, e_b)
    to_b = np.linalg.inv(H_ab).T
    total = 0.0
    for hull_a, hull_b in hulls:
        touching = _tangent_points(hull_a, e_a)
        if touching is None:
            return float("inf")  # the epipole inside a silhouette: no tangents
        for x in touching:
            line = np.cross(np.append(x, 1.0), e_a)
            lb = to_b @ line
            d = homogeneous(hull_b) @ (lb / max(np.linalg.norm(lb[:2]), 1e-12))
            total += min(abs(d.max()), abs(d.min())) if d.max() * d.min() >= 0 else min(-d.min(), d.max())
    return float(total)


def _tangent_points(hull: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The two points of a convex outline where the lines from the point ``e`` touch it (None: inside).

    For a finite ``e`` the outline's directions from it are ordered by their signed
    angle to the direction of the outline's centre (all within 180 degrees of it when
    ``e`` is outside); for ``e`` at infinity the lines are parallel, and the extremes
    are along their normal.
    """
    centre = hull.mean(axis=0)
    if abs(e[2]) > 1e-12 * np.linalg.norm(e[:2]):
        p = e[:2] / e[2]
        if cv2.pointPolygonTest(hull.astype(np.float32).reshape(-1, 1, 2), (float(p[0]), float(p[1])), False) >= 0:
            return None
        ref, v = centre - p, hull - p
        angle = np.arctan2(ref[0] * v[:, 1] - ref[1] * v[:, 0], v @ ref)
    else:
        angle = hull @ np.array([-e[1], e[0]])
    return hull[int(np.argmin(angle))], hull[int(np.argmax(angle))]


def epipole_from_faces(H_ab: np.ndarray, pairings: list[Pairing], centre: np.ndarray,
                       options: FaceOptions = FaceOptions(), max_pairs: int = 2000, seed: int = 0,
                       hulls: list[tuple[np.ndarray, np.ndarray]] | None = None) -> FaceEpipole | Failed:
    """The epipole the most face corners agree with (module docstring).

    The best-supported hypotheses (up to 30) are each refitted; among those with the
    most support, the silhouettes' tangency (:func:`tangent_residual_px`, when ``hulls``
    are given) and then the corners' RMS residual decide.

    Args:
        H_ab: (3, 3) the plane the objects stand on, A -> B.
        pairings: from :func:`face_pairings` over all objects (face indices distinct per object).
        centre: (2,) a point among the objects in B, to measure directions from.
        hulls: per object, its convex silhouettes in A and B (optional).
    """
    if not pairings:
        return Failed("no face is seen in both views with the same colour")
    corners = _Corners(H_ab, pairings)
    E = _hypotheses(H_ab, pairings, max_pairs, np.random.default_rng(seed))
    total = corners.support(E, options.tol_px)
    candidates = []
    for k in np.argsort(-total, kind="stable")[:30]:
        e = _refit(H_ab, corners, E[k], options.tol_px)
        chosen = corners.chosen(e, options.tol_px)
        if not chosen:
            continue
        support = int(corners.support(e[None], options.tol_px)[0])
        tangency = tangent_residual_px(H_ab, e, hulls) if hulls else 0.0
        rms = float(np.sqrt(np.mean(_pairing_residuals(H_ab, chosen, e) ** 2)))
        candidates.append(((-support, tangency, rms), e))
    if not candidates:
        return Failed("no face corners agree on an epipole")
    candidates.sort(key=lambda c: c[0])
    (neg_support, tangency, _), e = candidates[0]
    support = -neg_support
    if support < options.min_support:
        return Failed(f"{support} face corners agree on an epipole, needs {options.min_support}")
    centre = np.asarray(centre, float)
    others = [c for c in candidates[1:] if _angle_deg(c[1][None], e, centre)[0] > 5.0]
    rival = max((-c[0][0] for c in others), default=0)
    tied = [c for c in others if -c[0][0] == support]
    margin = min((c[0][1] - tangency for c in tied), default=np.inf)
    return FaceEpipole(e, support, rival, corners.chosen(e, options.tol_px), len(E), tangency, float(margin))


def pairings_for_epipole(H_ab: np.ndarray, pairings: list[Pairing], e_b: np.ndarray,
                         options: FaceOptions = FaceOptions()) -> list[Pairing]:
    """Each face pair's corner matching that best agrees with a known epipole (within ``tol_px``)."""
    return _Corners(H_ab, pairings).chosen(np.asarray(e_b, float), options.tol_px) if pairings else []


def merge_corners(chosen: list[Pairing], radius_px: float = 4.5) -> tuple[np.ndarray, np.ndarray]:
    """One (x_a, x_b) per object corner: a corner that several faces share is averaged in both views.

    Corners are grouped by their A position (within ``radius_px`` of the group's mean,
    1.5 times the faces' 3 px outline tolerance); B positions of one group are averaged.
    """
    groups: list[tuple[list, list]] = []
    for p in chosen:
        for a, b in zip(p.x_a, p.x_b):
            for ga, gb in groups:
                if np.linalg.norm(np.mean(ga, axis=0) - a) < radius_px:
                    ga.append(a)
                    gb.append(b)
                    break
            else:
                groups.append(([a], [b]))
    return (np.array([np.mean(ga, axis=0) for ga, _ in groups]).reshape(-1, 2),
            np.array([np.mean(gb, axis=0) for _, gb in groups]).reshape(-1, 2))


def _refit(H_ab: np.ndarray, corners: _Corners, e: np.ndarray, tol: float) -> np.ndarray:
    """``e`` refitted to the corners that agree with it, the tolerance narrowing from 1.5 ``tol``.

    The wider first pass lets in corners of other objects that a hypothesis from one
    object's faces misses by a little. Each line is weighted by its corner's parallax:
    the distance of ``x_b`` to the epipolar line is the parallax times the line's angle
    to the true one, so long parallax pins the direction best.

    A wider pass can also let in a wrong matching of another face (a spurious vertex
    matched to a true corner, far along the wrong line) that drags the fit off, so
    that fewer corners agree than before the refit. So the iterate with the most
    support within ``tol`` is returned, the latest among equals: a refit never
    loses support, and never loses the hypothesis.
    """
    best, best_support = e, int(corners.support(e[None], tol)[0])
    for scale in (1.5, 1.25, 1.0, 1.0):
        chosen = corners.chosen(e, scale * tol)
        if not chosen:
            break
        xa = np.vstack([p.x_a[p.off] for p in chosen])
        xb = np.vstack([p.x_b[p.off] for p in chosen])
        e = _meet((parallax_lines(H_ab, xa, xb) * parallax_px(H_ab, xa, xb)[:, None])[None])[0]
        support = int(corners.support(e[None], tol)[0])
        if support >= best_support:
            best, best_support = e, support
    return best


def _pairing_residuals(H_ab: np.ndarray, chosen: list[Pairing], e_b: np.ndarray) -> np.ndarray:
    """Each chosen corner's distance to its epipolar line (0 for corners on the plane)."""
    return np.concatenate([np.where(p.off, epipolar_residuals_px(H_ab, p.x_a, p.x_b, e_b), 0.0) for p in chosen])

