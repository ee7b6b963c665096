"""The Python API: two photos in, the shadow out, nothing written unless asked.

    from pipeline import synthesize

    result = synthesize("a.png", "b.png")        # paths or arrays; points=..., config=...
    vis_a, vis_b = result.visibility             # (H, W) float32: the light's visible fraction
    shaded_a, shaded_b = result.shadowed         # the photos with the shadow drawn in
    print(result.report.warnings)
    result.save("out")                           # the files `shadowpair run` writes

The recipe, step by step (each step a function that returns its result):

    images -> [points given] correspondences -------------------------------+
           -> [detected]    detection images -> correspondences (pipeline.auto)
                                                                              |
    solve_geometry (refinement, height ratio, both views) <-------------------+
       -> render_views (visibility) -> composite, with the stability check beside
       -> ShadowResult (arrays, report)  -> .save(dir)

The command line (``run``, ``demo``, ``batch``) and the benchmarks all go through
:func:`synthesize` (:func:`run_and_save` is it plus the save).
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable, Iterator, Mapping
from contextlib import nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from detectors.parallel import beside, own_threads, per_view
from shadow.failure import Failed
from shadow.scene import Correspondences

from .config import Config, preset, to_dict, to_toml
from .detection import AutoFailure, plane_order
from .imageio import read_image, write_image
from .outputs import POINTS_RUN_OUTPUTS, RUN_OUTPUTS, check_output_folder, staged_output
from .points_io import InputError, PointsFile, parse_points, points_document, read_points
from .run import (
    PairSolution,
    Timer,
    check_points_in_images,
    composite,
    render_views,
    report_dict,
    solve_geometry,
    stability_beside,
    view_light_range,
    with_spread,
)

__all__ = ["synthesize", "run_and_save", "ShadowResult", "DetectionFailed", "Report", "PlaneReport", "ViewReport",
           "ObjectReport", "ImageInput"]

ImageInput = str | os.PathLike | np.ndarray
PointsInput = str | os.PathLike | Mapping | PointsFile | None


# ----------------------------------------------------------------------------- report

@dataclass(frozen=True)
class PlaneReport:
    """One plane of the run: its homography (A pixels to B pixels, ``H[2, 2] == 1``) and fit."""

    id: str
    homography_ab: np.ndarray
    reference_points: int
    residual_px_mean: float
    residual_px_max: float


@dataclass(frozen=True)
class ViewReport:
    """One view's shadow: its size and how much of it is shaded."""

    width: int
    height: int
    shadow_pixels: int     # visibility below 0.98
    umbra_pixels: int      # visibility below 0.5
    min_visibility: float


@dataclass(frozen=True)
class ObjectReport:
    id: str
    vertices: int


@dataclass(frozen=True, eq=False)
class Report(Mapping):
    """What a run found and did. The fields are the ones most uses need; the report is also a
    read-only mapping over every key of ``report.json`` (``report["refine"]``,
    ``report["detection"]``, ...), and :meth:`as_dict` gives a copy of it."""

    mode: str                                  # "points" (given) or "detected"
    method: str                                # "exact", "sampled" or "paper"
    planes: tuple[PlaneReport, ...]
    objects: tuple[ObjectReport, ...]
    views: tuple[ViewReport, ViewReport]
    epipole_a: np.ndarray                      # homogeneous, unit norm: the image of C_B in A
    epipole_b: np.ndarray
    height_ratio: float                        # h_B / h_A
    height_ratio_source: str
    warnings: tuple[str, ...]
    timings_s: Mapping[str, float]
    total_s: float
    data: Mapping[str, Any]

    @classmethod
    def from_dict(cls, data: dict) -> Report:
        planes = tuple(PlaneReport(p["id"], np.asarray(p["homography_ab"]), p["reference_points"],
                                   p["residual_px"]["mean"], p["residual_px"]["max"]) for p in data["planes"])
        views = tuple(ViewReport(*data["views"][v]["size"], data["views"][v]["shadow_pixels"],
                                 data["views"][v]["umbra_pixels"], data["views"][v]["min_visibility"]) for v in "ab")
        return cls(data["mode"], data["method"], planes, tuple(ObjectReport(o["id"], o["vertices"]) for o in data["objects"]),
                   views, np.asarray(data["epipole_a"]), np.asarray(data["epipole_b"]), data["height_ratio"],
                   data["height_ratio_source"], tuple(data["warnings"]), dict(data["timings_s"]), data["total_s"], data)

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def as_dict(self) -> dict:
        """A copy of the report as ``report.json`` holds it."""
        return copy.deepcopy(dict(self.data))


# ----------------------------------------------------------------------------- results

def _save_run(out_dir: str | os.PathLike, names: tuple[str, ...], inputs: tuple, overwrite: bool, report: Mapping,
              config: Config, overlays: tuple[np.ndarray, np.ndarray] | None,
              write_more: Callable[[Path], None] | None = None) -> Path:
    """Check ``out_dir`` for ``names`` (:func:`pipeline.outputs.check_output_folder`), then write,
    all at once: what ``write_more(scratch)`` writes, the overlays, ``config.toml`` and
    ``report.json``. What a finished run and a failed detection save alike."""
    out_dir = Path(out_dir)
    check_output_folder(out_dir, names, inputs, overwrite)
    with staged_output(out_dir, replace_previous=overwrite) as scratch:
        if write_more is not None:
            write_more(scratch)
        if overlays is not None:
            per_view(lambda name, image: write_image(scratch / f"overlay_{name}.png", image), *zip("ab", overlays))
        (scratch / "config.toml").write_text(to_toml(config))
        (scratch / "report.json").write_text(json.dumps(report, indent=2))
    return out_dir


@dataclass(frozen=True, eq=False)
class ShadowResult:
    """A run's result, in memory. :meth:`save` writes the files ``shadowpair run`` writes."""

    visibility: tuple[np.ndarray, np.ndarray]  # (H, W) float32 per view, 1 = the whole light is seen
    shadowed: tuple[np.ndarray, np.ndarray]    # the photos with the shadow darkened in, as given
    report: Report
    config: Config
    points: dict | None = None                 # detected correspondences in the points schema
    overlays: tuple[np.ndarray, np.ndarray] | None = None  # what detection saw, per view (BGR)
    inputs: tuple[Path, ...] = ()              # the input files, which save() never replaces

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.report.warnings

    def files(self) -> tuple[str, ...]:
        """The names :meth:`save` writes."""
        names = list(POINTS_RUN_OUTPUTS)
        if self.points is not None:
            names.append("points.json")
        if self.overlays is not None:
            names += ["overlay_a.png", "overlay_b.png"]
        return tuple(names)

    def save(self, out_dir: str | os.PathLike, overwrite: bool = False, protect: tuple = ()) -> Path:
        """Write the outputs into ``out_dir`` (made if missing), all at once or not at all.

        Refused with :class:`InputError` when an output would replace one of the run's inputs
        (or a path in ``protect``), and when ``out_dir`` holds a run's outputs already,
        unless ``overwrite``.
        """

        def write_arrays(folder: Path) -> None:
            def write_view(name: str, visibility: np.ndarray, image: np.ndarray) -> None:
                np.save(folder / f"visibility_{name}.npy", visibility.astype(np.float32, copy=False))
                write_image(folder / f"shadowed_{name}.png", image)

            per_view(write_view, *zip("ab", self.visibility, self.shadowed))  # PNG encoding releases the GIL
            if self.points is not None:
                (folder / "points.json").write_text(json.dumps(self.points, indent=1))

        return _save_run(out_dir, self.files(), (*self.inputs, *protect), overwrite, self.report.data, self.config,
                         self.overlays, write_arrays)


class DetectionFailed(AutoFailure):
    """A detection step could not succeed. The message is one line (what was found, what was
    needed); :meth:`save` writes the diagnostics: ``report.json`` (status ``failed``),
    ``config.toml`` and the overlays."""

    def __init__(self, message: str, report: dict, overlays: tuple[np.ndarray, np.ndarray], config: Config,
                 inputs: tuple[Path, ...] = ()) -> None:
        super().__init__(message)
        self.report, self.overlays, self.config, self.inputs = report, overlays, config, inputs

    def files(self) -> tuple[str, ...]:
        return ("report.json", "config.toml", "overlay_a.png", "overlay_b.png")

    def save(self, out_dir: str | os.PathLike, overwrite: bool = False, protect: tuple = ()) -> Path:
        """The diagnostics into ``out_dir``, refused as :meth:`ShadowResult.save` refuses."""
        return _save_run(out_dir, self.files(), (*self.inputs, *protect), overwrite, self.report, self.config,
                         self.overlays)


# ----------------------------------------------------------------------------- inputs

def _as_config(config: Config | str | None) -> Config:
    if config is None:
        return preset("balanced")
    if isinstance(config, str):
        return preset(config)
    if not isinstance(config, Config):
        raise InputError(f"config must be a pipeline Config or a preset name, got {type(config).__name__}")
    return config


def _image_label(image: ImageInput) -> str:
    if isinstance(image, np.ndarray):
        return f"<array {'x'.join(map(str, image.shape))} {image.dtype}>"
    return str(image)


def _as_image(image: ImageInput, name: str) -> np.ndarray:
    """An image path read (:func:`pipeline.imageio.read_image`), or an array checked as it would be."""
    if not isinstance(image, np.ndarray):
        if not isinstance(image, (str, os.PathLike)):
            raise InputError(f"image {name} must be a path or a numpy array, got {type(image).__name__}")
        return read_image(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise InputError(f"image {name} array has shape {image.shape}; expected (H, W), (H, W, 3) BGR or (H, W, 4) BGRA")
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"image {name} array has {image.dtype} pixels; expected uint8 or uint16")
    if min(image.shape[:2]) < 2:
        raise InputError(f"image {name} is {image.shape[1]}x{image.shape[0]}; expected at least 2x2 pixels")
    return image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image


def _as_points(points: PointsInput) -> PointsFile:
    if isinstance(points, PointsFile):
        return points
    if isinstance(points, Mapping):
        return parse_points(dict(points))
    return read_points(points)


def _input_files(*items: Any) -> tuple[Path, ...]:
    return tuple(Path(p) for p in items if isinstance(p, (str, os.PathLike)))


# ----------------------------------------------------------------------------- the run

def synthesize(image_a: ImageInput, image_b: ImageInput, points: PointsInput = None,
               config: Config | str | None = None, intrinsics: Mapping[str, np.ndarray] | None = None) -> ShadowResult:
    """The soft shadow of the linear light from camera A's centre to camera B's, in both photos.

    Args:
        image_a, image_b: the photos, as paths or arrays ((H, W) gray, (H, W, 3) BGR or
            (H, W, 4) BGRA, uint8 or uint16, as ``cv2.imread`` gives them). Arrays are
            not modified; the shadowed photos keep their channels and dtype.
        points: known correspondences (a points file's path, its parsed JSON, or a
            :class:`pipeline.points_io.PointsFile`); None detects everything.
        config: a :class:`pipeline.config.Config`, a preset name (``"fast"``,
            ``"balanced"``, ``"accurate"``), or None for ``balanced``.
        intrinsics: optional ``{"a": K_a, "b": K_b}`` (3x3, original pixels) that give the
            cameras' height ratio; they override a points file's and the marker squares'.

    Returns:
        :class:`ShadowResult`; nothing is written until its :meth:`~ShadowResult.save`.

    Raises:
        InputError: unusable images, points or config (one line).
        DetectionFailed: detection could not find what the shadow needs (one line; its
            ``save`` writes the diagnostics).
        shadow.scene.GeometryError: the correspondences give no usable geometry.
    """
    config = _as_config(config)
    with own_threads():  # the run splits its own work over the cores (detectors.parallel)
        timer = Timer()
        with timer.stage("load"):
            img_a, img_b = per_view(_as_image, (image_a, "A"), (image_b, "B"))  # decoding releases the GIL
            given = None if points is None else _as_points(points)
        inputs = {"image_a": _image_label(image_a), "image_b": _image_label(image_b),
                  "points": str(points) if isinstance(points, (str, os.PathLike)) else None}
        files = _input_files(image_a, image_b, points)
        if given is None:
            return _detected_run(img_a, img_b, config, intrinsics, inputs, files, timer)
        return _points_run(img_a, img_b, given, config, intrinsics, inputs, files, timer)


def run_and_save(image_a: ImageInput, image_b: ImageInput, out_dir: str | os.PathLike, points: PointsInput = None,
                 config: Config | str | None = None, intrinsics: Mapping[str, np.ndarray] | None = None,
                 overwrite: bool = False, protect: tuple = ()) -> ShadowResult:
    """:func:`synthesize`, then :meth:`ShadowResult.save` into ``out_dir``; when detection
    fails, its diagnostics are saved there before :class:`DetectionFailed` is raised.

    The output folder is checked before the run starts, so a refused folder costs nothing.
    """
    names = RUN_OUTPUTS if points is None else POINTS_RUN_OUTPUTS
    check_output_folder(out_dir, names, (*_input_files(image_a, image_b, points), *protect), overwrite)
    try:
        result = synthesize(image_a, image_b, points, config, intrinsics)
    except DetectionFailed as failure:
        failure.save(out_dir, overwrite, protect)
        raise
    result.save(out_dir, overwrite, protect)
    return result


def _points_run(img_a: np.ndarray, img_b: np.ndarray, pf: PointsFile, config: Config, intrinsics, inputs: dict,
                files: tuple[Path, ...], timer: Timer) -> ShadowResult:
    """The shadow from known correspondences."""
    shapes = (img_a.shape[:2], img_b.shape[:2])
    solved = solve_geometry(pf.correspondences, config, intrinsics or pf.intrinsics, timer)
    first = (*pf.warnings, *check_points_in_images(pf, shapes))
    solution, shadowed, spread, _ = _render_with_stability(solved, pf.correspondences, (img_a, img_b), config, timer)
    if not any(_shadow_pixels(v.visibility) for v in solution.views):
        first += ("no shadow drawn: the objects shade no receiving-plane pixel in either view (check the points, "
                  "the light range and the planes' regions)",)
    solution = with_spread(solution, *spread, first=first)
    report = _report(solution, pf.correspondences, inputs, config, timer, mode="points")
    return ShadowResult(tuple(v.visibility for v in solution.views), tuple(shadowed), report, config, inputs=files)


def _render_with_stability(solved: PairSolution, raw: Correspondences, images: tuple, config: Config, timer: Timer,
                           visibility_mask: Callable | None = None, alongside: Callable | None = None) -> tuple:
    """Both views' visibility (``visibility_mask(view, visibility)`` applied when given) and
    composites, with the stability check and ``alongside()`` in threads beside them: the
    check needs only the geometry, and both are joined before this returns (under the
    run's BLAS limit). Returns ``(solution, shadowed, (spread, warnings), alongside's result)``."""
    with stability_beside(solved, raw, config, images[0].shape[:2], timer) as checked, \
            (beside(alongside) if alongside is not None else nullcontext()) as side:
        solution = render_views(solved, tuple(img.shape[:2] for img in images), config, timer)
        if visibility_mask is not None:
            solution = replace(solution, views=tuple(replace(v, visibility=visibility_mask(k, v.visibility))
                                                     for k, v in enumerate(solution.views)))
        with timer.stage("composite"):
            shadowed = [composite(img, v.visibility, config.shadow.strength) for img, v in zip(images, solution.views)]
        drawn = side.result() if side is not None else None
        spread = checked.result()
    return solution, shadowed, spread, drawn


def _shadow_pixels(visibility: np.ndarray) -> int:
    """Pixels the shadow darkens visibly (visibility below 0.98), as ``report.json`` counts them."""
    return int(np.count_nonzero(visibility < 0.98))


def _report(solution: PairSolution, corr: Correspondences, inputs: dict, config: Config, timer: Timer, mode: str,
            detection: dict | None = None) -> Report:
    data = report_dict(solution, solution.correspondences or corr, inputs, config, timer.seconds)
    data = {"shadowpair": data.pop("shadowpair"), "status": "ok", "mode": mode, **data}
    if detection is not None:
        data["detection"] = detection
    data["total_s"] = round(timer.elapsed(), 6)
    return Report.from_dict(data)


def _detected_run(orig_a: np.ndarray, orig_b: np.ndarray, config: Config, intrinsics, inputs: dict,
                  files: tuple[Path, ...], timer: Timer) -> ShadowResult:
    """The shadow from correspondences found in the photos (:mod:`pipeline.auto`)."""
    from .auto import detect_pair, draw_overlays, lit_off_the_model, marker_intrinsics
    from .dense import with_dense_sheet

    found = detect_pair(orig_a, orig_b, config, timer)
    if isinstance(found.failure, AutoFailure):
        raise _failure(found, inputs, config, files, timer) from None
    shapes = (orig_a.shape[:2], orig_b.shape[:2])
    if intrinsics is None:
        intrinsics, source = marker_intrinsics(found.det, shapes), "marker squares"
    else:
        source = "intrinsics given"
    solved = solve_geometry(found.correspondences, config, intrinsics, timer, intrinsics_source=source)
    frame = solved.geometry[0].frame

    def overlays():
        with timer.stage("overlays"):
            return draw_overlays(found, (frame.e_own, frame.e_other))

    sheets = _dense_sheets(found, solved, config, timer)

    def unmodelled_lit(view: int, visibility: np.ndarray) -> np.ndarray:
        visibility = lit_off_the_model(visibility, found.det.labels[view], found.det.modelled[view])
        if sheets is None or isinstance(sheets[view], Failed):
            return visibility
        mus = view_light_range(config.shadow.light_range, view)
        with timer.stage(f"sheet_{'ab'[view]}"):
            return with_dense_sheet(visibility, sheets[view], solved.geometry[view].frame, mus, config.shadow.lights,
                                    config.detect.dense)

    solution, shadowed, spread, drawn = _render_with_stability(solved, found.correspondences, (orig_a, orig_b), config,
                                                               timer, unmodelled_lit, overlays)
    if not any(_shadow_pixels(v.visibility) for v in solution.views):
        ids = [o.id for o in found.correspondences.objects]
        nothing = AutoFailure(f"no shadow drawn: {len(ids)} object(s) modelled ({', '.join(ids)}), but none shades a "
                              "receiving-plane pixel in either view (see overlay_a/b.png)")
        raise _failure(replace(found, failure=nothing), inputs, config, files, timer) from None
    solution = with_spread(solution, *spread, first=tuple(found.det.warnings))
    detection = found.det.report()
    if sheets is None:
        detection["dense"] = {"used": False, "why": "off (detect.dense.enabled)" if not config.detect.dense.enabled
                              else "every object found is a polyhedron (from its corners or its gamma)"}
    else:
        detection["dense"] = {"used": True, **{v: ({"failed": sh.reason} if isinstance(sh, Failed) else sh.report())
                                               for v, sh in zip("ab", sheets)}}
    report = _report(solution, found.correspondences, inputs, config, timer, mode="detected", detection=detection)
    document = points_document(solution.correspondences or found.correspondences)
    return ShadowResult(tuple(v.visibility for v in solution.views), tuple(shadowed), report, config, document,
                        tuple(drawn), files)


def _dense_sheets(found, solved: PairSolution, config: Config, timer: Timer) -> tuple | None:
    """Both views' :class:`pipeline.dense.DenseSheet` (or the reason one failed), None when off."""
    from .dense import measure_sheets

    if not config.detect.dense.enabled:
        return None
    det = found.det
    sheet = any(not o.solid for o in found.correspondences.objects)
    n_found = max(det.counts.get(k, 0) for k in ("objects_a", "objects_b", "objects_paired"))  # paired or not
    if not sheet and len(det.polyhedra[0]) + len(det.parallax_objects[0]) >= n_found:
        return None  # every object found is a polyhedron: nothing left for a sheet
    polyhedra = tuple((np.isin(det.labels[v], det.polyhedra[v]) & (det.labels[v] > 0))
                      | np.any(np.array(det.parallax_objects[v] or [np.zeros(det.labels[v].shape, bool)]), axis=0)
                      for v in (0, 1))
    index = np.argsort(plane_order(det.base_plane, len(det.planes)))  # found plane -> correspondences' index
    others = tuple(np.where(lab >= 0, index[np.maximum(lab, 0)], -1) for lab in det.plane_labels)
    confirmed = tuple(lab == det.base_plane for lab in det.confirmed_labels) if det.confirmed_labels else None
    objects = tuple((det.labels[v] > 0) | polyhedra[v] for v in (0, 1))
    with timer.stage("dense"):
        return measure_sheets(found.images, (solved.geometry[0].frame, solved.geometry[1].frame), det.scale,
                              polyhedra, others, config.detect.dense, confirmed, objects)


def _failure(found, inputs: dict, config: Config, files: tuple[Path, ...], timer: Timer) -> DetectionFailed:
    """The failed detection as an exception that carries its diagnostics."""
    from .auto import draw_overlays

    det = found.det
    report = {"shadowpair": "report/1", "status": "failed", "mode": "detected", "error": str(found.failure),
              "inputs": inputs, "detection": det.report(), "warnings": det.warnings,
              "timings_s": {k: round(v, 6) for k, v in timer.seconds.items()}, "total_s": round(timer.elapsed(), 6),
              "config": to_dict(config)}
    return DetectionFailed(str(found.failure), report, tuple(draw_overlays(found, None)), config, files)

