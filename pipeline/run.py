"""The shadow core's steps for a pair, shared by every run (``pipeline.api``):

    correspondences -> solve_geometry (refinement, height ratio, both views)
                    -> render_views (visibility) -> composite, beside check_stability
                    -> report_dict
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Iterator
from concurrent.futures import Future
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from detectors.parallel import beside
from shadow.composite import darken
from shadow.epipolar import fundamental_from_plane
from shadow.failure import Failed
from shadow.homography import fit_homography, height_ratio_from_intrinsics, transfer_error
from shadow.render import ViewResult, view_visibility
from shadow.scene import (
    Correspondences,
    GeometryError,
    ViewGeometry,
    base_point_warnings,
    check_plane_consistency,
    lift_objects,
    shrunk_noise_px,
    solve_view,
)
from shadow.uncertainty import Spread, refined_noise_px, shadow_spread, spread_warnings

from .config import Config, to_dict
from .imageio import to_dtype
from .points_io import PointsFile

if TYPE_CHECKING:
    from shadow.refine import RefineResult

__all__ = ["PairSolution", "Timer", "solve_pair", "solve_geometry", "render_views", "view_light_range", "with_stability",
           "with_spread", "check_stability", "stability_beside", "import_for", "composite", "report_dict",
           "check_points_in_images"]



class Timer:
    """Wall-clock seconds per named stage. A stage run in a thread beside others (the
    stability check) overlaps them: the stages can add up to more than the run."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        """Wall-clock seconds since the timer was made (the run so far)."""
        return time.perf_counter() - self.start

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


@dataclass(frozen=True)
class PairSolution:
    """Both views solved: geometry, visibility, and the height ratio used.

    :func:`solve_geometry` fills everything but ``views`` (empty) and ``stability``;
    :func:`render_views` and :func:`with_stability` add those.
    """

    geometry: tuple[ViewGeometry, ViewGeometry]
    views: tuple[ViewResult, ...]
    height_ratio: float
    height_ratio_source: str
    warnings: tuple[str, ...]
    refinement: RefineResult | None = None
    correspondences: Correspondences | None = None  # as used (refined when refinement is on)
    stability: Spread | None = None
    lifted: tuple[list, ...] = ()  # per view, the objects placed in its frame (shadow.scene.lift_objects)


def _method(config: Config) -> str:
    if config.shadow.method == "paper":
        return "paper"
    return "exact" if config.shadow.exact else "sampled"


def _height_ratio(config: Config, corr: Correspondences, intrinsics,
                  source_name: str = "intrinsics") -> tuple[float, str, list[str]]:
    if config.shadow.height_ratio > 0:
        return config.shadow.height_ratio, "config", []
    if intrinsics is None:
        return 1.0, "default (equal camera heights)", []
    H = fit_homography(corr.planes[0].points_a, corr.planes[0].points_b)
    if isinstance(H, Failed):
        return 1.0, "default", []  # solve_view reports why the plane failed
    rho = height_ratio_from_intrinsics(H, intrinsics["a"], intrinsics["b"])
    if not rho > 0:
        return 1.0, "default", [f"intrinsics give a height ratio of {rho:.3g}; using 1 (check the intrinsics)"]
    return float(rho), source_name, []


def solve_pair(
    corr: Correspondences,
    shapes: tuple[tuple[int, int], tuple[int, int]],
    config: Config,
    intrinsics: dict | None = None,
    timer: Timer | None = None,
    intrinsics_source: str = "intrinsics",
) -> PairSolution:
    """Geometry and visibility of both views from correspondences, and the shadow's stability.

    Args:
        corr: correspondences (A = first image).
        shapes: ((H_a, W_a), (H_b, W_b)).
        config: the run config.
        intrinsics: optional {"a": K_a, "b": K_b} to estimate the height ratio.
        intrinsics_source: what the intrinsics came from, for the report's
            ``height_ratio_source`` (the automatic run estimates them from marker squares).
    """
    timer = timer or Timer()
    solved = solve_geometry(corr, config, intrinsics, timer, intrinsics_source)
    return with_stability(render_views(solved, shapes, config, timer), corr, config, shapes[0], timer)


def solve_geometry(
    corr: Correspondences,
    config: Config,
    intrinsics: dict | None = None,
    timer: Timer | None = None,
    intrinsics_source: str = "intrinsics",
) -> PairSolution:
    """The refinement (when on), the height ratio and both views' geometry and lifted objects:
    :func:`solve_pair` up to the visibility (``views`` is empty)."""
    timer = timer or Timer()
    refinement, raw_warnings = None, []
    if config.refine.enabled:
        with timer.stage("refine"):
            # Refinement puts base points on their plane; a wrong base flag must be
            # reported from the raw data, before it is made consistent.
            raw_warnings = _raw_base_point_warnings(corr, config.refine.sigma_px)
            from shadow.refine import refine_correspondences  # torch: imported by the runs that refine only

            refinement = refine_correspondences(corr, config.refine.sigma_px, config.refine.max_iter, config.refine.loss)
        corr = refinement.correspondences
    rho, source, warnings = _height_ratio(config, corr, intrinsics, intrinsics_source)
    warnings = raw_warnings + [f"refine: {w}" for w in (refinement.warnings if refinement else ())] + warnings
    geoms, lifted = [], []
    for view, (c, r) in enumerate(((corr, rho), (corr.swapped(), 1.0 / rho))):
        with timer.stage("geometry"):
            geom = solve_view(c, r, config.refine.sigma_px)
            objects, lift_warnings = lift_objects(geom, c)
        warnings += [f"view {'ab'[view]}: " + w for w in (*geom.warnings, *lift_warnings)]
        if view == 0:
            warnings += check_plane_consistency(geom, c)
        geoms.append(geom)
        lifted.append(objects)
    return PairSolution(tuple(geoms), (), rho, source, tuple(dict.fromkeys(warnings)), refinement, corr,
                        lifted=tuple(lifted))


def view_light_range(light_range: tuple[float, float], view: int) -> tuple[float, float]:
    """The light's ``(mu0, mu1)`` measured from view ``view``'s own camera (0 at it, 1 at the other)."""
    mu0, mu1 = light_range
    return (mu0, mu1) if view == 0 else (1.0 - mu1, 1.0 - mu0)


def render_views(solved: PairSolution, shapes: tuple[tuple[int, int], tuple[int, int]], config: Config,
                 timer: Timer | None = None) -> PairSolution:
    """``solved`` (from :func:`solve_geometry`) with both views' visibility and its warnings."""
    timer = timer or Timer()
    corr = solved.correspondences
    views, warnings = [], list(solved.warnings)
    for view, c in enumerate((corr, corr.swapped())):
        mus = view_light_range(config.shadow.light_range, view)
        name = "ab"[view]
        with timer.stage(f"visibility_{name}"):
            result = view_visibility(solved.geometry[view], c, solved.lifted[view], shapes[view], mus, _method(config),
                                     config.shadow.lights)
        views.append(result)
        warnings += [f"view {name}: " + w for w in result.warnings]
    return replace(solved, views=tuple(views), warnings=tuple(dict.fromkeys(warnings)))


def with_stability(solution: PairSolution, raw: Correspondences, config: Config, shape: tuple[int, int],
                   timer: Timer | None = None) -> PairSolution:
    """``solution`` with the shadow's stability checked (view A, of ``shape``), and its warnings added.

    ``raw``: the correspondences as measured, before the refinement (:func:`solve_geometry`'s
    input). It needs only the geometry, so a run can draw and write its images meanwhile
    (:func:`stability_beside`).
    """
    return with_spread(solution, *check_stability(solution, raw, config, shape, timer))


def with_spread(solution: PairSolution, spread: Spread | None, added: list[str], first: tuple[str, ...] = ()) -> PairSolution:
    """``solution`` with a stability check's result (:func:`check_stability`); its warnings are
    ``first``, the solution's, then the check's, each once."""
    return replace(solution, stability=spread, warnings=tuple(dict.fromkeys((*first, *solution.warnings, *added))))


def check_stability(solution: PairSolution, raw: Correspondences, config: Config, shape: tuple[int, int],
                    timer: Timer | None = None) -> tuple[Spread | None, list[str]]:
    """The shadow's spread under the points' own noise (None when not checked), and its warnings."""
    with (timer or Timer()).stage("stability"):
        spread, unchecked = _stability(raw, solution.correspondences, solution.geometry[0], solution.height_ratio,
                                       shape, config, solution.refinement)
    return spread, (spread_warnings(spread) if spread else []) + unchecked


def stability_beside(solution: PairSolution, raw: Correspondences, config: Config, shape: tuple[int, int],
                     timer: Timer) -> AbstractContextManager[Future]:
    """:func:`check_stability` in a thread beside the ``with`` block (``detectors.parallel.beside``):
    the block reads ``.result()``, and the check is joined when the block ends.

    The check is small-array work, and what the run does meanwhile (the visibility, the
    composites and PNG encoding) is mostly large-array work that releases the GIL: side
    by side they take about 0.1 s less on two cores (BENCHMARKS.md §7e).
    """
    return beside(check_stability, solution, raw, config, shape, timer)


def _raw_base_point_warnings(corr: Correspondences, sigma_px: float) -> list[str]:
    """The base-point check on the data as measured, with a tolerance from their own plane residuals."""
    homographies = [fit_homography(p.points_a, p.points_b) for p in corr.planes]
    residuals = [transfer_error(H, p.points_a, p.points_b)
                 for H, p in zip(homographies, corr.planes) if not isinstance(H, Failed)]
    return base_point_warnings(corr, homographies, shrunk_noise_px(residuals, (), sigma_px))


def _stability(raw: Correspondences, used: Correspondences, geom: ViewGeometry, rho: float, shape: tuple[int, int],
               config: Config, refinement: RefineResult | None) -> tuple[Spread | None, list[str]]:
    """The shadow's spread when the measured points are drawn again with their own noise and run the same way."""
    if config.shadow.stability_draws == 0:
        return None, []
    common = (rho, config.refine.sigma_px, shape, config.shadow.light_range, config.shadow.stability_draws)
    try:
        if raw is used:
            return shadow_spread(used, geom, *common), []
        # The refinement's corrections give the noise robustly (a mismatch it down-weighted
        # is not noise); the refined points' own residuals are zero by design.
        noise = refined_noise_px(refinement, raw, config.refine.sigma_px)
        try:
            raw_geom = solve_view(raw, rho, config.refine.sigma_px)
        except GeometryError:  # only the refined data can be solved: bootstrap those
            return shadow_spread(used, geom, *common, noise_px=noise), []
        from shadow.refine import refine_batch  # imported already: this run refined

        r = config.refine
        return shadow_spread(raw, raw_geom, *common, reference=used, noise_px=noise,
                             prepare=lambda cs: refine_batch(cs, r.sigma_px, r.max_iter, r.loss)), []
    except GeometryError as exc:
        return None, [f"stability not checked: {exc}"]


def import_for(config: Config) -> None:
    """Import the refinement, and torch with it (1.4 s), ahead of a run that refines, so that
    the run's own times do not include it; a run that does not refine never imports torch."""
    if config.refine.enabled:
        importlib.import_module("shadow.refine")


def composite(image: np.ndarray, visibility: np.ndarray, strength: float) -> np.ndarray:
    """``image`` (an integer dtype) with the shadow darkened in (``shadow.composite.darken``).

    Only pixels of visibility below 1 change (elsewhere the factor is exactly 1), so only
    they are converted to floats and back: the same values, and the shadow is a small part
    of the photo (36 ms for the whole of an 800x600 photo).
    """
    if visibility.shape != image.shape[:2]:
        raise ValueError(f"visibility {visibility.shape} does not match image {image.shape[:2]}")
    shaded = ~(visibility >= 1.0)  # NaN visibility counts as shaded, as darken treats it
    out = image.copy()
    out[shaded] = to_dtype(darken(image[shaded][:, None], visibility[shaded][:, None], strength)[:, 0], image.dtype)
    return out


def report_dict(solution: PairSolution, corr: Correspondences, inputs: dict, config: Config, timings: dict) -> dict:
    geom_a, geom_b = solution.geometry
    planes = []
    for k, plane in enumerate(corr.planes):
        H = geom_a.homographies[k] / geom_a.homographies[k][2, 2]
        res = geom_a.plane_residuals_px[k]
        planes.append(
            {
                "id": plane.id,
                "homography_ab": H.tolist(),
                "reference_points": len(plane.point_ids),
                "residual_px": {"mean": float(res.mean()), "max": float(res.max())},
                "height_ratio": geom_a.frame.plane_height_ratio(k),
            }
        )
    views = {}
    for name, result in zip("ab", solution.views):
        vis = result.visibility
        views[name] = {
            "size": [int(vis.shape[1]), int(vis.shape[0])],
            "shadow_pixels": int((vis < 0.98).sum()),
            "umbra_pixels": int((vis < 0.5).sum()),
            "min_visibility": float(vis.min()),
        }
    return {
        "shadowpair": "report/1",
        "inputs": inputs,
        "method": _method(config),
        "planes": planes,
        "epipole_a": (geom_a.frame.e_own / np.linalg.norm(geom_a.frame.e_own)).tolist(),
        "epipole_b": (geom_a.frame.e_other / np.linalg.norm(geom_a.frame.e_other)).tolist(),
        "fundamental_ab": fundamental_from_plane(geom_a.homographies[0], geom_a.frame.e_other).tolist(),
        "epipole_residual_px": {"median": float(np.median(geom_a.epipole.residuals_px)),
                                "max": float(geom_a.epipole.residuals_px.max())},
        "height_ratio": solution.height_ratio,
        "height_ratio_source": solution.height_ratio_source,
        "light_range": list(config.shadow.light_range),
        "objects": [{"id": o.id, "vertices": len(o.vertex_ids)} for o in corr.objects],
        "views": views,
        "refine": _refine_report(solution.refinement),
        "stability": _stability_report(solution.stability),
        "timings_s": {k: round(v, 6) for k, v in timings.items()},
        "warnings": list(solution.warnings),
        "config": to_dict(config),
    }


def _stats(values) -> dict:
    v = np.concatenate([np.ravel(x) for x in values]) if isinstance(values, tuple) else np.ravel(values)
    v = v[np.isfinite(v)]
    return {"median": float(np.median(v)), "max": float(v.max())} if len(v) else {"median": None, "max": None}


def _stability_report(spread: Spread | None) -> dict:
    if spread is None:
        return {"checked": False}

    def finite(v):
        return float(v) if np.isfinite(v) else None

    return {"checked": True, "predicted_mae_shadow": finite(spread.predicted_mae), "noise_px": finite(spread.noise_px),
            "failed_fraction": spread.failed, "draws": spread.draws}


def _refine_report(result: RefineResult | None) -> dict:
    if result is None:
        return {"enabled": False}
    return {
        "enabled": True,
        "plane_residual_px_before": _stats(result.plane_residuals_px_before),
        "plane_residual_px_after": _stats(result.plane_residuals_px_after),
        "parallax_residual_px_before": _stats(result.parallax_residuals_px_before),
        "parallax_residual_px_after": _stats(result.parallax_residuals_px_after),
        "corrections_px": _stats((*result.plane_corrections_px, *result.object_corrections_px)),
        "cost_before": result.cost_before,
        "cost_after": result.cost_after,
        "iterations": result.iterations,
        "converged": result.converged,
        "condition": result.condition,
        "seconds": result.seconds,
        "warnings": list(result.warnings),
    }


def check_points_in_images(pf: PointsFile, shapes) -> list[str]:
    out = []
    for plane in pf.correspondences.planes:
        for name, pts, (h, w) in (("a", plane.points_a, shapes[0]), ("b", plane.points_b, shapes[1])):
            outside = (pts[:, 0] < -0.5) | (pts[:, 0] > w - 0.5) | (pts[:, 1] < -0.5) | (pts[:, 1] > h - 0.5)
            if outside.any():
                out.append(f"plane '{plane.id}': {outside.sum()} reference points lie outside image {name} ({w}x{h})")
    return out
