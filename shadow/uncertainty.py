"""How much the shadow changes under the points' own noise: the warning for unstable geometry.

Near-degenerate input (reference points close to a line or to each other, too few
of them, a short baseline, noisy detections) does not stop the geometry from
being solved; it makes the answer unstable, and the shadow then comes out wrong
with no error raised. This module measures that instability directly, whatever
caused it: it perturbs every 2D point by the noise the data show, solves the
geometry and the exact visibility again, and reports the mean difference from the
run's own visibility over the shadow region: the same score the benchmarks use
against the truth, predicted without the truth.

The noise is the residuals' robust estimate (H&Z §4.2.7: a homography fitted to n
points leaves ``2n - 8`` degrees of freedom of residual, the epipole's lines ``V - 2``),
shrunk towards the detectors' stated noise. A parametric bootstrap rather than
first-order propagation, because the instability to be caught is where the
first-order terms fail (a homography that flips near its horizon, a lifted vertex
that crosses the light's height).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .render import view_visibility
from .scene import (
    CHI2_1_MEDIAN,
    CHI2_2_MEDIAN,
    Correspondences,
    GeometryError,
    ViewGeometry,
    lift_objects,
    pooled_noise_px,
    shrink_noise_px,
    shrunk_noise_px,
    solve_view,
    vertex_planes,
)

if TYPE_CHECKING:  # torch, which the refinement needs, is imported only by runs that refine
    from .refine import RefineResult

__all__ = ["Spread", "noise_estimate_px", "refined_noise_px", "perturbed", "scaled", "shadow_spread", "spread_warnings",
           "SPREAD_WARNING", "SHADOW_LEVEL"]

# Predicted shadow-region MAE that earns a warning; the stability study's breakdown
# level (BENCHMARKS.md §8), where the study also measures how often it is right.
SPREAD_WARNING = 0.3
# Visibility below which a pixel belongs to the shadow region (as pipeline.evaluate scores it).
SHADOW_LEVEL = 0.98
# After half the draws, a predicted MAE below this fraction of the limit ends the check.
EARLY_STOP_FRACTION = 1 / 3
# Larger images are bootstrapped at this many pixels on their long side (the study's
# 320 x 240 scale): the shadow-region MAE barely depends on the resolution, the time does.
BOOTSTRAP_SIDE = 320


@dataclass(frozen=True)
class Spread:
    """The bootstrap's verdict.

    Attributes:
        predicted_mae: mean over draws of the visibility change over the shadow region.
        noise_px: the per-point noise that was simulated.
        failed: the fraction of draws whose geometry could not be solved.
        draws: how many draws were made (half of those asked when the first half
            was far inside the limit).
    """

    predicted_mae: float
    noise_px: float
    failed: float
    draws: int


def noise_estimate_px(geom: ViewGeometry, sigma_px: float) -> float:
    """The noise the geometry's residuals show, shrunk towards the stated ``sigma_px``
    (:func:`shadow.scene.shrunk_noise_px`)."""
    return shrunk_noise_px(geom.plane_residuals_px, geom.epipole.residuals_px, sigma_px)


def refined_noise_px(result: RefineResult, corr: Correspondences, sigma_px: float) -> float:
    """The noise the refinement's corrections show (robust), shrunk towards ``sigma_px``.

    A plane point's correction (``|d_a|^2 + |d_b|^2``, both views) spans the two
    dimensions the model does not explain: ``sigma^2 chi2_2``; a free vertex's the one
    (its epipolar distance): ``sigma^2 chi2_1``. Medians, so that the points the robust
    loss down-weighted (mismatches) do not read as noise; unlike the residuals of a
    plain fit, which a mismatch drags everywhere.
    """
    plane_sq = [np.sum(np.square(c), axis=1) for c in result.plane_corrections_px]
    plane_sq = np.concatenate([v[np.isfinite(v)] for v in plane_sq]) if plane_sq else np.empty(0)
    free = [np.sum(np.square(c[vertex_planes(o) < 0]), axis=1) for c, o in zip(result.object_corrections_px, corr.objects)]
    free = np.concatenate([v[np.isfinite(v)] for v in free]) if free else np.empty(0)
    groups = []
    if plane_sq.size > 4 * len(result.plane_corrections_px):
        groups.append((plane_sq, CHI2_2_MEDIAN, 2, 2 * plane_sq.size - 8 * len(result.plane_corrections_px)))
    if free.size > 2:
        groups.append((free, CHI2_1_MEDIAN, 1, free.size - 2))
    return shrink_noise_px(*pooled_noise_px(groups), sigma_px)


def perturbed(corr: Correspondences, rng: np.random.Generator, sigma: float) -> Correspondences:
    """A copy with Gaussian noise of ``sigma`` px on every 2D point of both views."""

    def n(x):
        return x + rng.normal(0.0, sigma, x.shape)

    planes = tuple(replace(p, points_a=n(p.points_a), points_b=n(p.points_b)) for p in corr.planes)
    objects = tuple(replace(o, x_a=n(o.x_a), x_b=n(o.x_b)) for o in corr.objects)
    return Correspondences(planes, objects)


def scaled(corr: Correspondences, s: float) -> Correspondences:
    """Pixel coordinates of an image resized by ``s`` (pixel centres at integers)."""
    if s == 1.0:
        return corr

    def f(x):
        return None if x is None else (x + 0.5) * s - 0.5

    planes = tuple(replace(p, points_a=f(p.points_a), points_b=f(p.points_b), region_a=f(p.region_a),
                           region_b=f(p.region_b)) for p in corr.planes)
    objects = tuple(replace(o, x_a=f(o.x_a), x_b=f(o.x_b)) for o in corr.objects)
    return Correspondences(planes, objects)


def _exact(corr: Correspondences, rho: float, shape, mu_range) -> np.ndarray:
    geom = solve_view(corr, rho)
    objects, _ = lift_objects(geom, corr)
    return view_visibility(geom, corr, objects, shape, mu_range, "exact").visibility


def _small_visibility(corr: Correspondences, rho: float, shape, small, s: float, mu_range) -> np.ndarray:
    """The exact visibility at the bootstrap's size ``small`` (H, W).

    Solvability is judged at the run's own scale: the geometry's tolerances are in
    pixels (collinearity, the smallest parallax), so data that shrink below them are
    not degenerate. Where only the shrunk copy fails, the visibility is rendered at
    full size and averaged down.
    """
    if s == 1.0:
        return _exact(corr, rho, shape, mu_range)
    solve_view(corr, rho)  # raises when the draw itself is degenerate
    try:
        return _exact(scaled(corr, s), rho, small, mu_range)
    except GeometryError:
        full = _exact(corr, rho, shape, mu_range)
        return _area_resize(full, small)


def _area_resize(image: np.ndarray, small: tuple[int, int]) -> np.ndarray:
    """Mean over the source pixels whose centres fall in each target pixel (numpy; shadow has no cv2)."""
    h, w = image.shape
    rows = np.minimum((np.arange(h) * small[0]) // h, small[0] - 1)
    cols = np.minimum((np.arange(w) * small[1]) // w, small[1] - 1)
    cell = (rows[:, None] * small[1] + cols[None, :]).ravel()
    total = np.bincount(cell, weights=image.ravel().astype(np.float64), minlength=small[0] * small[1])
    count = np.bincount(cell, minlength=small[0] * small[1])
    return (total / count).reshape(small).astype(np.float32)


def _shadow_mae(pred: np.ndarray, ref: np.ndarray) -> float:
    region = (pred < SHADOW_LEVEL) | (ref < SHADOW_LEVEL)
    return float(np.abs(pred[region] - ref[region]).mean()) if region.any() else 0.0


def shadow_spread(corr: Correspondences, geom: ViewGeometry, rho: float, sigma_px: float, shape: tuple[int, int],
                  mu_range: tuple[float, float] = (0.0, 1.0), draws: int = 8, seed: int = 0, *,
                  reference: Correspondences | None = None,
                  prepare: Callable[[list[Correspondences]], list[Correspondences | None]] | None = None,
                  noise_px: float | None = None) -> Spread:
    """Bootstrap the exact visibility of view A under the data's own noise.

    Args:
        corr: the correspondences as measured.
        geom: ``solve_view(corr, rho)`` (its residuals give the noise).
        rho: the height ratio used.
        sigma_px: the detectors' stated per-point noise (px).
        shape: (H, W) of image A.
        mu_range: the light range, from camera A (0) to B (1).
        draws: bootstrap draws (each one exact visibility at :data:`BOOTSTRAP_SIDE`, 2-4 ms).
        reference: the correspondences the run drew its shadow from, when it changed
            them (the refined ones); default ``corr``.
        prepare: what the run did to the measured points before drawing (the
            refinement), applied to all perturbed draws at once so that the spread
            is the run's own; ``None`` for a draw it could not handle.
        noise_px: the per-point noise to simulate, when ``geom``'s residuals do not show it
            (default: :func:`noise_estimate_px`).

    Raises:
        GeometryError: ``reference`` itself cannot be solved.
    """
    noise = noise_estimate_px(geom, sigma_px) if noise_px is None else noise_px
    s = min(1.0, BOOTSTRAP_SIDE / max(shape))
    small = (max(1, round(shape[0] * s)), max(1, round(shape[1] * s)))
    ref = _small_visibility(reference or corr, rho, shape, small, s, mu_range)
    rng = np.random.default_rng(seed)
    drawn = [perturbed(corr, rng, noise) for _ in range(draws)]
    maes, failed, done = [], 0, 0
    # Half the draws first; a shadow far inside the limit after them needs no more
    # (the other half cannot move the mean past the limit unless they are ~5x worse).
    for batch in (drawn[: (draws + 1) // 2], drawn[(draws + 1) // 2:]):
        if maes and not failed and np.mean(maes) < SPREAD_WARNING * EARLY_STOP_FRACTION:
            break
        for d in (prepare(batch) if prepare and batch else batch):
            done += 1
            try:
                if d is None:
                    raise GeometryError("the run's preparation failed")
                maes.append(_shadow_mae(_small_visibility(d, rho, shape, small, s, mu_range), ref))
            except GeometryError:
                failed += 1
    predicted = float(np.mean(maes)) if maes else float("inf")
    return Spread(predicted, noise, failed / done if done else 0.0, done)


def spread_warnings(spread: Spread) -> list[str]:
    """The warning when the shadow is unstable under the data's own noise."""
    if spread.failed > 0.25:
        return [f"geometry unstable: {spread.failed:.0%} of re-solves with {spread.noise_px:.1f} px of point noise fail; "
                "the shadow is not reliable"]
    if not spread.predicted_mae <= SPREAD_WARNING:
        return [f"shadow unstable: {spread.noise_px:.1f} px of point noise changes the shadow by "
                f"{spread.predicted_mae:.2f} on average (limit {SPREAD_WARNING:g}); check the reference points' "
                "spread, their number and the baseline"]
    return []
