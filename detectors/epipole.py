"""The epipole from the evidence every pair has: the plane parallax of all matches.

docs/geometry.md §2, §4: with ``H_ab`` the base plane's homography, a match ``(x_a, x_b)``
off the plane has ``x_b`` and ``H_ab x_a`` on one epipolar line of B, through the epipole
``e_b`` (the image of C_A). Every such match (on objects, the background, walls, a second
plane) votes; points on the plane have no parallax and carry no direction.

* :func:`plane_explained_ncc` / :func:`ghost_matches`: reject the matches that the plane
  explains, by the NCC of a patch with the other view warped through the plane. Repeated
  texture (gravel, brick) gives matches one texture period apart that behave exactly like
  parallax and pull the epipole to the period's vanishing point; their patches agree with
  the plane-warped other view, true parallax does not.
* :func:`epipole_from_parallax`: a robust fit over the remaining matches: minimal
  two-match hypotheses (the meet of their parallax lines), a MAGSAC-style score (the
  truncated quadratic loss marginalised over a uniform noise scale), local optimisation
  by iteratively reweighted least squares of the geometric point-to-line distance (Tukey
  weights, the longest lines' leverage capped), adaptive iterations (inlier ratios of a
  few per cent need thousands), deterministic seeding, an a-contrario significance test
  (a consensus that random directions would reach is "no parallax"), and the direction's
  uncertainty: a bootstrap of the inliers and the plane's points, and the plane's misfit
  taken as an error common to all lines.
* :func:`epipole_from_plane_pose`: with intrinsics (from markers), the calibrated plane
  homography's decomposition gives the relative translation and with it ``e_b = K_b t``:
  a second, independent estimate. :func:`square_normal` gives the plane normal in one
  view from a marker square, which resolves the decomposition's twofold ambiguity.
* :func:`direction_angle_deg`: the angle between two epipoles' epipolar lines through a
  point (the image centre), the comparison the run reports.

Pure numpy, with OpenCV (imported where used, so that importing the options stays light).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shadow.failure import Failed

from .checks import check, integer, number

__all__ = ["ParallaxOptions", "ParallaxEpipole", "PoseEpipole", "epipole_from_parallax", "plane_explained_ncc",
           "ghost_matches", "region_matches",
           "epipole_from_plane_pose", "square_normal", "direction_angle_deg", "epipolar_distance_px"]


@dataclass(frozen=True)
class ParallaxOptions:
    """The global parallax epipole (:func:`epipole_from_parallax`, :func:`ghost_matches`).

    Attributes:
        min_parallax_px: matches with less plane parallax are on the plane (or too close to
            it to give a direction) and are not used (> 0).
        threshold_px: the largest point-to-line distance of an inlier, pixels; the score's
            loss saturates there (> 0).
        min_inliers: fewer inliers is a failure (>= 3).
        max_log_nfa: the consensus must be this unlikely among random directions: the
            log10 of its number of false alarms (expected count of chance consensuses as
            large, over all two-match hypotheses) at most this.
        confidence: of having drawn one all-inlier pair, for the adaptive iteration count, in (0, 1).
        min_iters: hypotheses drawn at least (>= 1).
        max_iters: and at most (>= 1); 10 % inliers need ~900 at 0.9999, 3 % ~10 000.
        bootstrap: resamples of the inliers for the uncertainty (0: none, reported as nan).
        seed: the random seed (sampling and bootstrap).
        ghost_ncc: a match whose patch, in either view, agrees with the other view warped
            through the plane better than this NCC is explained by the plane: a ghost of
            repeated texture or a plane point; rejected, in [-1, 1].
        ghost_radius: NCC patch half-size in pixels (>= 1).
        ghost_min_std: patches with less grey-level standard deviation than this (of 255)
            cannot be compared (>= 0).
        check_sigmas: the automatic run (``pipeline.objects.find_epipole``) takes another
            source's epipole to disagree with this fit when their directions at the image
            centre differ by more than this many of the fit's uncertainties (> 0) ...
        check_floor_deg: ... and by more than this many degrees (>= 0).
        enabled: fit it at all, with the marker squares' plane pose beside it (off: the
            epipole of the objects alone, without either check; 0.03-0.1 s less per run).
        prefer_when_disagreeing: the run then uses this fit's epipole (its uncertainty is
            measured; the others' are not), with a warning (the default); else the other's,
            with one. On the bundled scenes only slab disagrees (face corners 4.9 degrees
            off, this fit 0.26 +- 0.55): its shadow scores 0.930 / 0.945 any-shadow IoU
            with this fit, 0.922 / 0.942 with the face corners (MAE 0.044 / 0.038 against
            0.047 / 0.039).
    """

    min_parallax_px: float = 3.0
    threshold_px: float = 2.0
    min_inliers: int = 8
    max_log_nfa: float = -1.0
    confidence: float = 0.9999
    min_iters: int = 200
    max_iters: int = 20000
    bootstrap: int = 200
    seed: int = 0
    ghost_ncc: float = 0.5
    ghost_radius: int = 7
    ghost_min_std: float = 2.0
    check_sigmas: float = 3.0
    check_floor_deg: float = 2.0
    enabled: bool = True
    prefer_when_disagreeing: bool = True

    def __post_init__(self) -> None:
        check(self, min_parallax_px=number(0, ends="()"), threshold_px=number(0, ends="()"), min_inliers=integer(3),
              max_log_nfa=number(-100, 100), confidence=number(0, 1, "()"), min_iters=integer(1),
              max_iters=integer(1), bootstrap=integer(0), seed=integer(0), ghost_ncc=number(-1, 1),
              ghost_radius=integer(1), ghost_min_std=number(0), check_sigmas=number(0, ends="()"),
              check_floor_deg=number(0))


@dataclass(frozen=True)
class ParallaxEpipole:
    """The epipole ``e_b`` fitted to the plane parallax of many matches.

    Attributes:
        e_b: (3,) homogeneous epipole in B, unit norm, sign not oriented (may be at infinity).
        inliers: (N,) bool over the matches given.
        residuals_px: (N,) distance of each ``x_b`` from the line through ``H_ab x_a`` and
            ``e_b``; nan for the matches not used (too little parallax, duplicates).
        residual_px: median residual of the inliers.
        uncertainty_deg: the epipolar direction's uncertainty at ``centre`` (degrees): the
            root sum of squares of ``statistical_deg`` and ``plane_deg``.
        statistical_deg: one standard deviation of that direction over a bootstrap of the
            inliers and, when given, of the plane's points (nan without bootstrap).
        plane_deg: the plane's own misfit taken as an error common to all lines: the median
            over the inliers of ``atan(plane residual / parallax)``, with the plane residual
            the median transfer error of the plane's points (0 without them). A homography
            that is biased beyond its points' noise turns every parallax line alike, which
            no resampling sees: on the bundled and Middlebury pairs this term is what
            matches the actual errors (0.7-0.8 degrees).
        used: the off-plane matches the fit used (distinct, parallax >= ``min_parallax_px``).
        log_nfa: log10 of the consensus's number of false alarms (more negative: more
            significant).
        iterations: hypotheses drawn.
        centre: (2,) the point (B pixels) at which directions are compared.
        source: where the matches came from (the caller's words).
    """

    e_b: np.ndarray
    inliers: np.ndarray
    residuals_px: np.ndarray
    residual_px: float
    uncertainty_deg: float
    statistical_deg: float
    plane_deg: float
    used: int
    log_nfa: float
    iterations: int
    centre: np.ndarray
    source: str = "plane parallax of all matches"


# --- geometry helpers ----------------------------------------------------------------------


def _h(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([xy, np.ones((len(xy), 1))], axis=1)


def _transfer(H: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mapped (N, 2), w (N,)): ``H x`` in pixels and its third coordinate."""
    m = _h(xy) @ np.asarray(H, np.float64).T
    w = m[:, 2]
    safe = np.where(np.abs(w) > 1e-12, w, 1e-12)
    return m[:, :2] / safe[:, None], w


def _distances(E: np.ndarray, lines: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(K, N) distance of each x from the line through m and e, for epipoles E (K, 3).

    ``lines`` (N, 3) are ``x x m`` (unnormalised, m and x with w = 1); ``(m x e) . x =
    e . (x x m)``, and the line ``m x e`` has normal ``(m_y e_2 - e_1, e_0 - m_x e_2)``.
    """
    num = E @ lines.T
    a = m[None, :, 1] * E[:, 2:3] - E[:, 1:2]
    b = E[:, 0:1] - m[None, :, 0] * E[:, 2:3]
    den = np.sqrt(a * a + b * b)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 1e-12, np.abs(num) / np.where(den > 1e-12, den, 1.0), np.inf)


def epipolar_distance_px(e_b: np.ndarray, H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """(N,) distance (px) of each ``x_b`` from the line through ``H_ab x_a`` and ``e_b``."""
    x_a, x_b = np.asarray(x_a, np.float64), np.asarray(x_b, np.float64)
    m, _ = _transfer(H_ab, x_a)
    lines = np.cross(_h(x_b), _h(m))
    return _distances(np.asarray(e_b, np.float64)[None], lines, m)[0]


def direction_angle_deg(e_1: np.ndarray, e_2: np.ndarray, point: np.ndarray) -> float:
    """The angle (degrees, in [0, 90]) between the lines joining ``point`` to two homogeneous
    epipoles (each may be at infinity); nan when either epipole is at ``point``."""
    p = np.asarray(point, np.float64)
    d1 = np.asarray(e_1, np.float64)[:2] - p * e_1[2]
    d2 = np.asarray(e_2, np.float64)[:2] - p * e_2[2]
    n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
    if n1 < 1e-12 or n2 < 1e-12:
        return float("nan")
    return float(np.degrees(np.arccos(min(1.0, abs(d1 @ d2) / (n1 * n2)))))


def _angles(E: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(K,) signed angles (degrees, in (-90, 90]) of the lines from the origin to E, from ``ref``'s."""
    d = E[:, :2] * np.sign(E[:, 2:3] + (E[:, 2:3] == 0))  # a direction up to sign is what matters
    r = ref[:2] * np.sign(ref[2] + (ref[2] == 0))
    ang = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(r[1], r[0])
    ang = (ang + np.pi / 2) % np.pi - np.pi / 2  # lines: modulo 180 degrees
    return np.degrees(ang)


# --- the robust fit ------------------------------------------------------------------------


def _score(r: np.ndarray, T: float) -> np.ndarray:
    """MAGSAC-style quality per hypothesis (rows of r): the truncated quadratic loss
    ``min(1, r^2 / (k sigma)^2)`` averaged over a noise scale uniform on (0, T / k) is
    ``1 - (1 - r / T)^2`` below T and 1 above, so a point contributes ``(1 - r / T)^2``."""
    u = np.clip(r / T, 0.0, 1.0)
    return ((1.0 - u) ** 2).sum(axis=-1)


# A line's distance residual turns with the epipole in proportion to its parallax, so the
# longest lines steer a least-squares fit. Mismatches have the longest (random pairs of
# pixels), and among hundreds a few always lie within the threshold of some epipole: their
# influence is capped at that of a line LEVERAGE_CAP times the inliers' median parallax
# (as shadow.epipolar.fit_epipole caps its weights). On 90 % random mismatches this halves
# the mean direction error (tests/detectors/test_epipole.py rigs).
LEVERAGE_CAP = 2.0


def _weights(r: np.ndarray, lines: np.ndarray, T: float) -> np.ndarray:
    """IRLS weights: Tukey's biweight of the residuals ``r`` at ``T``, times
    ``min(1, (LEVERAGE_CAP * median inlier parallax / parallax)^2)``, the parallax being
    ``|(x x m)_12| = |x - m|``."""
    u = r / T
    w = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
    v = np.hypot(lines[:, 0], lines[:, 1])
    if np.any(w > 0):
        cap = LEVERAGE_CAP * float(np.median(v[w > 0]))
        w = w * np.minimum(1.0, (cap / np.maximum(v, 1e-12)) ** 2)
    return w


def _irls(e: np.ndarray, lines: np.ndarray, m: np.ndarray, T: float, iters: int = 8,
          weights: np.ndarray | None = None) -> np.ndarray:
    """Local optimisation: iteratively reweighted least squares of the point-to-line
    distances, Tukey weights at ``T`` times the leverage cap (:func:`_weights`), or the given
    fixed ``weights``; the distance's normaliser taken from the previous estimate."""
    for _ in range(iters):
        r = _distances(e[None], lines, m)[0]
        w = _weights(r, lines, T) if weights is None else weights
        if np.count_nonzero(w > 0) < 2:
            return e
        a = m[:, 1] * e[2] - e[1]
        b = e[0] - m[:, 0] * e[2]
        den = np.sqrt(a * a + b * b)
        ok = (w > 0) & (den > 1e-12)
        rows = lines[ok] * (np.sqrt(w[ok]) / den[ok])[:, None]
        _, _, vt = np.linalg.svd(rows, full_matrices=False)
        new = vt[-1]
        if new @ e < 0:
            new = -new
        if np.linalg.norm(new - e) < 1e-10:
            return new
        e = new
    return e


def _log10_nfa(k: int, p: np.ndarray) -> float:
    """log10 of the number of false alarms of ``k`` agreeing lines among ``len(p)``, each
    agreeing by chance with probability ``p_i``: the number of two-match hypotheses times
    the binomial tail ``P(X >= k)`` at the mean ``p``."""
    n = len(p)
    if n < 2 or k < 1:
        return 0.0
    q = float(np.clip(p.mean(), 1e-12, 1.0 - 1e-12))
    j = np.arange(k, n + 1, dtype=np.float64)
    lg = np.vectorize(math.lgamma)
    terms = lg(n + 1.0) - lg(j + 1.0) - lg(n - j + 1.0) + j * math.log(q) + (n - j) * math.log1p(-q)
    top = float(terms.max())
    tail = (top + math.log(float(np.exp(terms - top).sum()))) / math.log(10.0)
    return math.log10(n * (n - 1) / 2) + tail


def epipole_from_parallax(x_a: np.ndarray, x_b: np.ndarray, H_ab: np.ndarray,
                          options: ParallaxOptions = ParallaxOptions(), centre: np.ndarray | None = None,
                          plane_points: tuple[np.ndarray, np.ndarray] | None = None,
                          source: str = "plane parallax of all matches") -> ParallaxEpipole | Failed:
    """The epipole ``e_b`` from the plane parallax of all matches, robust to mismatches.

    Filter ghost matches first (:func:`ghost_matches`): repeated texture passes every
    geometric test.

    Args:
        x_a, x_b: (N, 2) putative matches (A and B pixels), on and off the plane.
        H_ab: (3, 3) the base plane's homography A -> B.
        options: see :class:`ParallaxOptions`.
        centre: (2,) where directions are compared (B pixels; default: the matches' centroid in B).
        plane_points: optional ``(x_a, x_b)``, the points ``H_ab`` was fitted to: the
            uncertainty then includes the homography's (refitted to resamples of them, and
            its misfit, ``ParallaxEpipole.plane_deg``). Its error moves all parallax lines
            alike, and usually dominates.
        source: the result's ``source``.

    Returns:
        :class:`ParallaxEpipole`, or :class:`Failed` when too few matches are off the plane
        or their parallax does not meet in a point (no parallax: a pure rotation or a flat
        scene, or only mismatches).
    """
    x_a = np.asarray(x_a, np.float64).reshape(-1, 2)
    x_b = np.asarray(x_b, np.float64).reshape(-1, 2)
    if x_a.shape != x_b.shape:
        raise ValueError(f"expected two (N, 2) arrays of equal shape, got {x_a.shape} and {x_b.shape}")
    H_ab = np.asarray(H_ab, np.float64)
    n_all = len(x_a)
    o = options
    m, w = _transfer(H_ab, x_a)
    par = np.linalg.norm(x_b - m, axis=1)
    finite = np.isfinite(par) & np.all(np.isfinite(x_a), axis=1) & np.all(np.isfinite(x_b), axis=1)
    off = finite & (par >= o.min_parallax_px) & (np.abs(w) > 1e-12)
    idx = np.flatnonzero(off)
    if len(idx):  # one line per distinct match: duplicates would vote twice and sample degenerate pairs
        _, first = np.unique(np.round(np.c_[x_a[idx], x_b[idx]], 2), axis=0, return_index=True)
        idx = idx[np.sort(first)]
    n = len(idx)
    on_plane = int(np.count_nonzero(finite & (par < o.min_parallax_px)))
    if n < o.min_inliers:
        return Failed(f"no parallax: {n} of {n_all} matches are off the plane (parallax >= {o.min_parallax_px} px, "
                      f"{on_plane} on it), the epipole needs {o.min_inliers}; the views may differ by a pure "
                      "rotation or show a flat scene")
    # normalised coordinates: centred on the matches in B, unit spread (conditioning)
    c0 = x_b[idx].mean(axis=0) if centre is None else np.asarray(centre, np.float64)
    s = max(float(np.median(np.linalg.norm(x_b[idx] - x_b[idx].mean(axis=0), axis=1))), 1.0)
    S = np.array([[s, 0.0, c0[0]], [0.0, s, c0[1]], [0.0, 0.0, 1.0]])  # normalised -> pixels
    mn = (m[idx] - c0) / s
    xn = (x_b[idx] - c0) / s
    lines = np.cross(_h(xn), _h(mn))  # unnormalised: e . (x x m) / |(m x e)_12| is x's distance from the line m e
    T = o.threshold_px / s

    rng = np.random.default_rng(o.seed)
    best_e, best_q, best_k = None, -1.0, 0
    drawn, needed, batch = 0, o.min_iters, 256
    log_fail = math.log(1.0 - o.confidence)
    while drawn < min(max(needed, o.min_iters), o.max_iters):
        k = min(batch, o.max_iters - drawn)
        i = rng.integers(0, n, k)
        j = (i + rng.integers(1, n, k)) % n
        E = np.cross(lines[i], lines[j])
        norm = np.linalg.norm(E, axis=1)
        E = E[norm > 1e-9] / norm[norm > 1e-9, None]
        drawn += k
        if not len(E):
            continue
        q = _score(_distances(E, lines, mn), T)
        top = int(np.argmax(q))
        if q[top] > best_q:
            cand = [E[top]]
            lo = _irls(E[top], lines, mn, T)
            cand.append(lo)
            for e in cand:
                qe = float(_score(_distances(e[None], lines, mn), T)[0])
                if qe > best_q:
                    best_e, best_q = e, qe
            best_k = int(np.count_nonzero(_distances(best_e[None], lines, mn)[0] < T))
            ratio = best_k / n
            if ratio >= 1.0:
                needed = 0
            elif ratio > 0:
                needed = int(math.ceil(log_fail / math.log(1.0 - ratio * ratio)))
    if best_e is None:
        return Failed(f"no parallax: the {n} off-plane matches' parallax lines are all parallel and identical")
    e = _irls(best_e, lines, mn, T, iters=30)  # the final local optimisation, to convergence
    r = _distances(e[None], lines, mn)[0]
    inl = r < T
    k = int(np.count_nonzero(inl))
    # chance agreement: a parallax vector of length v at a random angle lies within T of a given line w.p. (2/pi) asin(T/v)
    p = (2.0 / np.pi) * np.arcsin(np.clip(o.threshold_px / par[idx], 0.0, 1.0))
    log_nfa = _log10_nfa(k, p)
    if k < o.min_inliers or log_nfa > o.max_log_nfa:
        why = (f"needs {o.min_inliers}" if k < o.min_inliers else
               f"as many agree by chance: log10 NFA {log_nfa:.1f} > {o.max_log_nfa}")
        return Failed(f"no consistent parallax: the best epipole has {k} of {n} off-plane matches within "
                      f"{o.threshold_px} px ({why}); the views may differ by a pure rotation, show a flat scene, "
                      "or match only repeated texture")
    statistical = _bootstrap_deg(e, x_a[idx[inl]], x_b[idx[inl]], H_ab, S, T, o, plane_points) if o.bootstrap else float("nan")
    plane_deg = 0.0
    if plane_points is not None and len(plane_points[0]):
        pa, pb = (np.asarray(p, np.float64).reshape(-1, 2) for p in plane_points)
        plane_px = float(np.median(np.linalg.norm(_transfer(H_ab, pa)[0] - pb, axis=1)))
        plane_deg = float(np.degrees(np.median(np.arctan(plane_px / par[idx[inl]]))))
    unc = float(np.hypot(statistical, plane_deg))
    e_px = S @ e
    e_px /= np.linalg.norm(e_px)
    residuals = np.full(n_all, np.nan)
    residuals[idx] = r * s
    inliers = np.zeros(n_all, bool)
    inliers[idx[inl]] = True
    return ParallaxEpipole(e_b=e_px, inliers=inliers, residuals_px=residuals,
                           residual_px=float(np.median(r[inl] * s)), uncertainty_deg=unc,
                           statistical_deg=statistical, plane_deg=plane_deg, used=n,
                           log_nfa=float(log_nfa), iterations=drawn, centre=c0, source=source)


def _similarity(xy: np.ndarray) -> np.ndarray:
    """Hartley's normalising similarity of points (N, 2): centroid to 0, mean distance sqrt(2)."""
    c = xy.mean(axis=0)
    d = max(float(np.mean(np.linalg.norm(xy - c, axis=1))), 1e-12)
    k = math.sqrt(2.0) / d
    return np.array([[k, 0.0, -k * c[0]], [0.0, k, -k * c[1]], [0.0, 0.0, 1.0]])


def _resampled_homographies(pa: np.ndarray, pb: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(B, 3, 3) normalised-DLT homographies A -> B fitted to resamples of the points
    ``(pa, pb)``, resample b taking point i ``counts[b, i]`` times."""
    Ta, Tb = _similarity(pa), _similarity(pb)
    a, b = _h(pa) @ Ta.T, _h(pb) @ Tb.T
    z = np.zeros_like(a)
    r1 = np.concatenate([z, -b[:, 2:3] * a, b[:, 1:2] * a], axis=1)
    r2 = np.concatenate([b[:, 2:3] * a, z, -b[:, 0:1] * a], axis=1)
    outer = np.einsum("ni,nj->nij", r1, r1) + np.einsum("ni,nj->nij", r2, r2)
    M = (counts @ outer.reshape(len(pa), 81)).reshape(-1, 9, 9)
    _, vec = np.linalg.eigh(M)
    Hs = vec[:, :, 0].reshape(-1, 3, 3)
    return np.linalg.inv(Tb)[None] @ Hs @ Ta[None]


def _resample_counts(rng: np.random.Generator, B: int, n: int) -> np.ndarray:
    """(B, n) how often each of n items is drawn in each of B resamples with replacement."""
    pick = rng.integers(0, n, (B, n)) + n * np.arange(B)[:, None]
    return np.bincount(pick.ravel(), minlength=B * n).reshape(B, n).astype(np.float64)


def _bootstrap_deg(e: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, H_ab: np.ndarray, S: np.ndarray, T: float,
                   o: ParallaxOptions, plane_points: tuple[np.ndarray, np.ndarray] | None) -> float:
    """One standard deviation (degrees) of the epipolar direction at the comparison centre
    (the normalised origin) over weighted least-squares refits (one linearised step from
    ``e``) of resampled inliers ``(x_a, x_b)``; with ``plane_points``, the plane's homography
    is refitted to a resample of them each time, so that its error (which moves every
    line alike) counts too."""
    rng = np.random.default_rng(o.seed + 1)
    Si = np.linalg.inv(S)
    B, n = o.bootstrap, len(x_a)
    xn = _h((x_b - S[:2, 2]) / S[0, 0])
    Hs = (Si @ np.asarray(H_ab, np.float64))[None]
    if plane_points is not None and len(plane_points[0]) >= 8:
        pa, pb = (np.asarray(p, np.float64).reshape(-1, 2) for p in plane_points)
        counts = _resample_counts(rng, B, len(pa))
        Hb = _resampled_homographies(pa, pb, np.vstack([np.ones(len(pa)), counts]))
        # each resample's deviation from the fit to all of them, applied to H_ab
        Hs = Si[None] @ Hb[1:] @ np.linalg.inv(Hb[0])[None] @ np.asarray(H_ab, np.float64)[None]
    m = _h(x_a) @ Hs.transpose(0, 2, 1)  # (1 or B, n, 3)
    m = m / np.where(np.abs(m[..., 2:3]) > 1e-12, m[..., 2:3], 1e-12)
    lines = np.cross(xn[None], m)
    # each line's distance normaliser at e, and the fit's Tukey weights (fixed)
    den = np.hypot(m[..., 1] * e[2] - e[1], e[0] - m[..., 0] * e[2])
    m0, _ = _transfer(Si @ np.asarray(H_ab, np.float64), x_a)
    l0 = np.cross(xn, _h(m0))
    w = _weights(_distances(e[None], l0, m0)[0], l0, T)
    c = _resample_counts(rng, B, n)
    scaled = lines / np.where(den > 1e-12, den, np.inf)[..., None]
    outer = np.einsum("bni,bnj->bnij", scaled, scaled)  # (1 or B, n, 3, 3)
    M = np.einsum("bn,bnij->bij", c * w[None], np.broadcast_to(outer, (B, n, 3, 3)))
    _, vec = np.linalg.eigh(M)
    ang = _angles(vec[:, :, 0], e)
    return float(np.sqrt(np.mean(ang ** 2)))


# --- ghost matches -------------------------------------------------------------------------


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2  # noqa: PLC0415

    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return g.astype(np.float32)


def _patches(gray: np.ndarray, xy: np.ndarray, r: int, H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((N, (2r+1)^2) grey patches, (N,) bool all inside): ``gray`` sampled (bilinear) at
    ``x + (dx, dy)`` for the offsets of a (2r+1)^2 square around each ``x`` in ``xy``, or at
    ``H (x + (dx, dy))`` with a homography ``H`` (the other view, warped through a plane)."""
    import cv2  # noqa: PLC0415

    d = np.arange(-r, r + 1, dtype=np.float64)
    dx, dy = np.meshgrid(d, d)
    pts = np.asarray(xy, np.float64)[:, None, :] + np.stack([dx.ravel(), dy.ravel()], axis=1)[None]  # (N, P, 2)
    if H is not None:
        q = pts @ H[:2, :2].T + H[:2, 2]
        w = pts @ H[2, :2] + H[2, 2]
        pts = q / np.where(np.abs(w) > 1e-12, w, 1e-12)[..., None]
        front = np.all(w > 0, axis=1)
    else:
        front = np.ones(len(pts), bool)
    h, wd = gray.shape
    inside = front & np.all((pts[..., 0] >= 0) & (pts[..., 0] <= wd - 1) & (pts[..., 1] >= 0) & (pts[..., 1] <= h - 1),
                            axis=1)
    out = np.zeros(pts.shape[:2], np.float32)
    if len(pts) and inside.any():
        sel = pts[inside].astype(np.float32)
        out[inside] = cv2.remap(gray, sel[..., 0], sel[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out, inside


def _ncc_rows(a: np.ndarray, b: np.ndarray, ok: np.ndarray, min_std: float) -> np.ndarray:
    """Row-wise NCC of patches ``a`` and ``b``; nan where not ``ok`` or ``a`` is flat, 0 where
    only ``b`` is flat (a textured patch cannot agree with a flat one)."""
    a = a.astype(np.float64) - a.mean(axis=1, keepdims=True)
    b = b.astype(np.float64) - b.mean(axis=1, keepdims=True)
    va, vb = (a * a).mean(axis=1), (b * b).mean(axis=1)
    cov = (a * b).mean(axis=1)
    flat_b = vb <= min_std ** 2
    ncc = cov / np.sqrt(np.maximum(va, 1e-12) * np.where(flat_b, 1.0, vb))
    return np.where(ok & (va > min_std ** 2), np.where(flat_b, 0.0, ncc), np.nan)


def plane_explained_ncc(img_a: np.ndarray, img_b: np.ndarray, H_ab: np.ndarray, x_a: np.ndarray,
                        x_b: np.ndarray | None = None, radius: int = 7,
                        min_std: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """How well the plane explains each match's patches: ``(ncc_a, ncc_b)``, (N,) each.

    ``ncc_a``: the NCC of A's patch at ``x_a`` with B warped onto A through the plane
    (``B(H_ab x)``) there; ``ncc_b``: of B's patch at ``x_b`` with A warped onto B
    (``A(H_ab^-1 x)``). A plane point, and a ghost of repeated texture (a plane point
    matched one period away), has its patch reproduced by the warp (high NCC); an
    off-plane point's patch is shifted by its parallax (low). nan where the warp has no
    data (the patch's plane points are outside the other view) or the view's own patch is
    flat (undecided; a textured patch against a flat warped one scores 0); ``ncc_b`` is
    all nan without ``x_b``. Only the matches' patches are sampled (``cv2.remap``), not
    whole warped images.

    Args:
        img_a, img_b: (H, W) or (H, W, 3) BGR images.
        H_ab: (3, 3) plane homography A -> B.
        x_a, x_b: (N, 2) match pixels in A and B.
        radius: patch half-size (px).
        min_std: patches with a smaller grey-level standard deviation are undecided.
    """
    ga, gb = _gray(img_a), _gray(img_b)
    H = np.asarray(H_ab, np.float64)
    x_a = np.asarray(x_a, np.float64).reshape(-1, 2)
    own, in_a = _patches(ga, x_a, radius)
    warped, in_b = _patches(gb, x_a, radius, H)
    ncc_a = _ncc_rows(own, warped, in_a & in_b, min_std)
    if x_b is None:
        return ncc_a, np.full(len(ncc_a), np.nan)
    x_b = np.asarray(x_b, np.float64).reshape(-1, 2)
    own, in_b = _patches(gb, x_b, radius)
    warped, in_a = _patches(ga, x_b, radius, np.linalg.inv(H))
    return ncc_a, _ncc_rows(own, warped, in_a & in_b, min_std)


def ghost_matches(img_a: np.ndarray, img_b: np.ndarray, H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray,
                  options: ParallaxOptions = ParallaxOptions()) -> np.ndarray:
    """(N,) bool: the matches to leave out of the epipole's fit: those the plane explains in
    either view (:func:`plane_explained_ncc` above ``options.ghost_ncc``), ghosts of repeated
    texture and plane points; and those it can check in neither (both ends where the other
    view does not see the plane, or flat): repeated texture outside the views' common
    field of view matches there as readily as inside it. The matches with less parallax
    than ``options.min_parallax_px`` are plane points: left out without a look."""
    x_a = np.asarray(x_a, np.float64).reshape(-1, 2)
    x_b = np.asarray(x_b, np.float64).reshape(-1, 2)
    m, w = _transfer(H_ab, x_a)
    out = ~(np.linalg.norm(x_b - m, axis=1) >= options.min_parallax_px)  # on the plane: left out, not checked
    check_ = np.flatnonzero(~out)
    ncc_a, ncc_b = plane_explained_ncc(img_a, img_b, H_ab, x_a[check_], x_b[check_], options.ghost_radius,
                                       options.ghost_min_std)
    with np.errstate(invalid="ignore"):
        out[check_] = (ncc_a > options.ghost_ncc) | (ncc_b > options.ghost_ncc) | (np.isnan(ncc_a) & np.isnan(ncc_b))
    return out


# Region matching: SIFT inside the regions (dilated by REGION_MARGIN_PX, so that corners on
# their outline keep their support) at a low contrast threshold.
REGION_MARGIN_PX = 4
REGION_CONTRAST = 0.005


def region_matches(img_a: np.ndarray, img_b: np.ndarray, mask_a: np.ndarray,
                   mask_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """More off-plane matches where the image-wide descriptors give few: SIFT keypoints of
    the objects' regions in A matched to those of the regions in B (mutual nearest
    neighbours, ``cv2.BFMatcher`` with cross-check).

    Matched image-wide, a small object's descriptors compete with thousands of the floor's
    and fail the ratio test (5-10 survive on a textured box); matched region to region,
    40-50 % of 60 are right on the same box, enough for the robust fit. Lucas-Kanade
    tracking and template search from the plane's prediction were measured worse: a small
    object's parallax is several times its texture's scale, and the floor around it
    dominates both.

    Returns:
        ``(x_a, x_b)``, (N, 2) each.
    """
    import cv2

    empty = (np.empty((0, 2)), np.empty((0, 2)))
    if not mask_a.any() or not mask_b.any():
        return empty
    kernel = np.ones((2 * REGION_MARGIN_PX + 1,) * 2, np.uint8)
    sift = cv2.SIFT.create(contrastThreshold=REGION_CONTRAST)
    found = [sift.detectAndCompute(img, cv2.dilate(np.ascontiguousarray(m, dtype=np.uint8) * 255, kernel))
             for img, m in ((img_a, mask_a), (img_b, mask_b))]
    (ka, da), (kb, db) = found
    if da is None or db is None:
        return empty
    pairs = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(da, db)
    x_a = np.array([ka[p.queryIdx].pt for p in pairs], np.float64).reshape(-1, 2)
    x_b = np.array([kb[p.trainIdx].pt for p in pairs], np.float64).reshape(-1, 2)
    return x_a, x_b


# --- the plane's pose (calibrated) ---------------------------------------------------------


@dataclass(frozen=True)
class PoseEpipole:
    """An epipole from the calibrated plane homography's decomposition.

    Attributes:
        e_b: (3,) homogeneous epipole in B, unit norm (``K_b t``).
        R: (3, 3) rotation A -> B (``X_b = R X_a + t``).
        t: (3,) the translation over the plane's distance from C_A (C_A in B's frame).
        normal: (3,) the plane's unit normal in A's frame, as OpenCV gives it: ``n . X = d``
            with ``d > 0`` on the plane (it points away from the camera).
    """

    e_b: np.ndarray
    R: np.ndarray
    t: np.ndarray
    normal: np.ndarray


def square_normal(corners: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """The unit normal (camera frame, ``n . X = d > 0`` on the plane: it points away from the
    camera) of the plane of a square seen at ``corners`` (4, 2, in order around it) by a
    camera with intrinsics ``K``; None if degenerate."""
    G = square_homography(corners)
    return None if G is None else normal_from_square_homography(G, K)


def square_homography(corners: np.ndarray) -> np.ndarray | None:
    """The homography from the unit square onto a square seen at ``corners``, None if degenerate:
    what :func:`normal_from_square_homography` needs, the same for every ``K``."""
    from shadow.homography import fit_homography  # noqa: PLC0415

    unit = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    G = fit_homography(unit, np.asarray(corners, np.float64), tol_px=1e-9)
    return None if isinstance(G, Failed) else G


def normal_from_square_homography(G: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """:func:`square_normal` from the square's :func:`square_homography` ``G``."""
    M = np.linalg.inv(K) @ G
    r1, r2, t = M[:, 0], M[:, 1], M[:, 2]
    n = np.cross(r1, r2)
    if np.linalg.norm(n) < 1e-12:
        return None
    n /= np.linalg.norm(n)
    # the plane passes through t (the square's corner 0), in front of the camera: n . t > 0
    if t[2] < 0:
        t = -t
    return n if n @ t > 0 else -n


def epipole_from_plane_pose(H_ab: np.ndarray, K_a: np.ndarray, K_b: np.ndarray,
                            x_a: np.ndarray | None = None, x_b: np.ndarray | None = None,
                            normal_a: np.ndarray | None = None) -> list[PoseEpipole] | Failed:
    """``e_b`` from the plane's pose: ``K_b^-1 H_ab K_a = R + t n^T / d`` decomposed
    (``cv2.decomposeHomographyMat``), ``e_b = K_b t`` (the image of C_A in B).

    Up to four solutions; kept are those that put nine tenths of the plane points ``x_a``
    (seen at ``x_b``, default ``H_ab x_a``) in front of both cameras; with
    ``normal_a`` (the plane's normal in A, e.g. :func:`square_normal`) only the one whose
    normal is nearest. Generally two remain otherwise: the caller picks (e.g. the one
    nearer the parallax fit).

    Args:
        H_ab: (3, 3) plane homography A -> B (pixels).
        K_a, K_b: (3, 3) intrinsics.
        x_a, x_b: optional (N, 2) plane points seen in A and B.
        normal_a: optional (3,) the plane's normal in A's camera frame (either sign).

    Returns:
        The physically valid solutions, the best first, or :class:`Failed`.
    """
    import cv2  # noqa: PLC0415

    K_a, K_b = np.asarray(K_a, np.float64), np.asarray(K_b, np.float64)
    Hn = np.linalg.inv(K_b) @ np.asarray(H_ab, np.float64) @ K_a
    Hn /= np.linalg.svd(Hn, compute_uv=False)[1]  # the middle singular value is the scale
    # oriented: a plane point seen in both views maps to a positive depth ratio
    probe = np.array([[0.0, 0.0, 1.0]]) if x_a is None or not len(x_a) else _h(np.asarray(x_a, np.float64)) @ np.linalg.inv(K_a).T
    if np.median((probe @ Hn.T)[:, 2]) < 0:
        Hn = -Hn
    count, Rs, ts, ns = cv2.decomposeHomographyMat(Hn, np.eye(3))
    keep = list(range(count))
    if x_a is not None and len(x_a):  # the plane points in front of both cameras
        xa = np.asarray(x_a, np.float64).reshape(-1, 2)
        ma = _h(xa) @ np.linalg.inv(K_a).T
        xb = _transfer(H_ab, xa)[0] if x_b is None else np.asarray(x_b, np.float64).reshape(-1, 2)
        mb = _h(xb) @ np.linalg.inv(K_b).T
        good = []
        for k in range(count):
            R, t, nk = np.asarray(Rs[k]), np.asarray(ts[k]).ravel(), np.asarray(ns[k]).ravel()
            da = ma @ nk  # X_a = m_a / (n . m_a) on the plane n . X = 1
            Xb = (ma / np.where(np.abs(da) > 1e-12, da, 1e-12)[:, None]) @ R.T + t
            # in front of A, in front of B, and B's ray agrees with the point
            ok = (da > 0) & (Xb[:, 2] > 0) & (mb @ (R @ nk) > 0)
            if ok.mean() > 0.9:
                good.append(k)
        keep = good
    if not keep:
        return Failed("no decomposition of the calibrated homography puts the plane in front of both cameras")
    sols = []
    for k in keep:
        t = np.asarray(ts[k], np.float64).ravel()
        if np.linalg.norm(t) < 1e-3:  # a baseline of a thousandth of the plane's distance: a rotation
            continue
        e = K_b @ t
        sols.append(PoseEpipole(e / np.linalg.norm(e), np.asarray(Rs[k]), t, np.asarray(ns[k], np.float64).ravel()))
    if not sols:
        return Failed("no parallax: the calibrated homography is a rotation (no translation between the cameras)")
    if normal_a is not None:
        na = np.asarray(normal_a, np.float64) / np.linalg.norm(normal_a)
        sols.sort(key=lambda p: -abs(p.normal @ na))
        sols = sols[:1]
    return sols
