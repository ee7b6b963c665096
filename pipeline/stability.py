"""``shadowpair stability``: where each shadow method breaks, and whether it says so.

Every axis stresses one thing and leaves the rest of a physical synthetic scene
(``pipeline.synthetic``: random cameras, a box on the ground) as it is:

- ``noise``: Gaussian noise of sigma px on every detected 2D point, both views;
- ``points``: the number of reference points on the plane;
- ``collinear``: the reference points approach one line on the plane (the x value is
  their RMS distance from the best line in view A, px);
- ``close_pair``: two of five reference points approach each other (their distance
  in view A, px): the paper's pentagon degenerates, a homography of all five does not;
- ``baseline``: the angle between the cameras seen from the object shrinks;
- ``epipole``: camera B moves in front of camera A until the epipole lies inside
  image A (x value: the epipole's distance from image A's centre in half-widths);
- ``blur``, ``jpeg``, ``noise_image``: the photos of a rendered scene are degraded and
  the correspondences come from the automatic detection (``pipeline.auto``).

Each draw runs every method of :data:`METHODS` and scores it against the truth (the
analytic 3D visibility, or the renderer's). A cell (axis, method, level) is *broken*
when its median shadow-region MAE exceeds :data:`BREAK_MAE` (half the error of a
point light's hard shadow, about 0.5 on these scenes) or most of its draws fail;
the breakdown point of a method is the first broken level. A broken draw is
*flagged* when the run warned or stopped with a clear error; the study reports the
broken draws that were not flagged (silent failures) and the unbroken draws that
warned anyway (false alarms).

Writes ``stability.csv`` (one row per draw and method), ``breakdown.csv`` (one row
per axis and method) and ``stability.png`` (error against each axis, one panel per
axis, breakdown points marked).
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from shadow.scene import Correspondences, GeometryError
from shadow.uncertainty import perturbed

from . import synthetic as syn
from .config import Config, apply_overrides, resolve
from .evaluate import score_visibility
from .run import solve_pair

__all__ = ["METHODS", "AXES", "BREAK_MAE", "Case", "Axis", "run_study", "breakdowns", "breakdown_table", "write_chart",
           "ROW_FIELDS", "degrade"]

BREAK_MAE = 0.25
SIZE = (320, 240)
# Each method as config overrides of the balanced preset. "exact+refine" is the default run.
METHODS: dict[str, dict] = {
    "paper": {"shadow": {"method": "paper", "exact": False, "lights": 30}, "refine": {"enabled": False}},
    "sampled": {"shadow": {"method": "closed-form", "exact": False, "lights": 16}, "refine": {"enabled": False}},
    "exact": {"shadow": {"exact": True}, "refine": {"enabled": False}},
    "exact+refine": {},
}
ROW_FIELDS = ("axis", "level", "measured", "seed", "draw", "method", "status", "mae_shadow", "iou_shadow",
              "spread", "warned", "warnings")


@dataclass(frozen=True)
class Case:
    """One stressed input: clean correspondences, the truth, and the stress as measured."""

    corr: Correspondences
    truth: tuple[np.ndarray, np.ndarray]
    shapes: tuple[tuple[int, int], tuple[int, int]]
    measured: float
    intrinsics: dict | None = None
    warnings: tuple[str, ...] = ()  # from detection, where there is one


@dataclass(frozen=True)
class Axis:
    """A stress axis: levels in order of increasing stress, noise on the points, a case builder."""

    name: str
    label: str
    levels: tuple[float, ...]
    sigma: float
    build: Callable[[float, int], Case]
    seeds: int | None = None  # a fixed number of scenes (the rendered one: 1), else the study's


# --- synthetic cases -----------------------------------------------------------------------

_TRUTH: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _truth(scene: syn.Scene3D, key: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The analytic visibility of both views, memoised per scene (it takes about a second)."""
    if key not in _TRUTH:
        _TRUTH[key] = (syn.truth_visibility(scene, 0), syn.truth_visibility(scene, 1))
    return _TRUTH[key]


def _case(scene: syn.Scene3D, key: tuple, corr: Correspondences, measured: float) -> Case:
    shape = (SIZE[1], SIZE[0])
    intrinsics = {v: cam.K for v, cam in zip("ab", scene.cameras)}
    return Case(corr, _truth(scene, key), (shape, shape), float(measured), intrinsics)


def _toward_cameras(scene: syn.Scene3D) -> tuple[np.ndarray, np.ndarray]:
    """Unit ground directions from the object to the cameras' midpoint, and across it."""
    mid = (scene.cameras[0].centre + scene.cameras[1].centre) / 2
    m = np.array([mid[0], mid[1], 0.0])
    m /= np.linalg.norm(m)
    return m, np.array([-m[1], m[0], 0.0])


def _with_reference_points(scene: syn.Scene3D, corr: Correspondences, pts3d: np.ndarray) -> Correspondences:
    """Plane 0's reference points replaced by these 3D points (those seen in both views)."""
    pts3d = pts3d[syn.visible_in_both(scene, 0, pts3d)]
    cam_a, cam_b = scene.cameras
    ids = tuple(f"g{i}" for i in range(len(pts3d)))
    plane = replace(corr.planes[0], point_ids=ids, points_a=cam_a.project(pts3d), points_b=cam_b.project(pts3d))
    return Correspondences((plane, *corr.planes[1:]), corr.objects)


def _noise_case(level: float, seed: int) -> Case:
    scene = syn.make_scene("box", seed, SIZE)
    corr = syn.correspondences(scene, np.random.default_rng(seed), 0.0, 8)
    return _case(scene, ("box", seed), corr, level)


def _points_case(level: float, seed: int) -> Case:
    scene = syn.make_scene("box", seed, SIZE)
    corr = syn.correspondences(scene, np.random.default_rng(seed), 0.0, int(level))
    return _case(scene, ("box", seed), corr, level)


def _collinear_case(level: float, seed: int) -> Case:
    """Eight ground points along a line in front of the object, ``level`` m off it at most."""
    scene = syn.make_scene("box", seed, SIZE)
    m, u = _toward_cameras(scene)
    t = np.linspace(-0.7, 0.7, 8)
    s = np.array([1, -0.6, 0.8, -1, 0.5, -0.8, 1, -0.5])
    pts = 0.9 * m + t[:, None] * u + (level * s)[:, None] * m
    corr = _with_reference_points(scene, syn.correspondences(scene, np.random.default_rng(seed), 0.0, 8), pts)
    xa = corr.planes[0].points_a
    spread = np.linalg.svd(xa - xa.mean(0), compute_uv=False)[-1] / np.sqrt(len(xa))
    return _case(scene, ("box", seed), corr, spread)


def _close_pair_case(level: float, seed: int) -> Case:
    """Five ground points on an arc around the object; the last moved to ``level`` m from the fourth."""
    scene = syn.make_scene("box", seed, SIZE)
    m, _ = _toward_cameras(scene)
    phi = np.arctan2(m[1], m[0]) + np.linspace(-1.2, 1.2, 5)
    pts = 0.9 * np.stack([np.cos(phi), np.sin(phi), np.zeros(5)], axis=1)
    pts[4] = pts[3] + level * (pts[4] - pts[3]) / np.linalg.norm(pts[4] - pts[3])
    corr = _with_reference_points(scene, syn.correspondences(scene, np.random.default_rng(seed), 0.0, 5), pts)
    xa = corr.planes[0].points_a
    return _case(scene, ("box", seed), corr, np.linalg.norm(xa[-1] - xa[-2]))


def _moved_camera_b(scene: syn.Scene3D, centre_b: np.ndarray) -> syn.Scene3D:
    cam_a = scene.cameras[0]
    target = np.array([0.0, 0.0, 0.2])
    cam_b = syn.look_at_camera(centre_b, target, float(cam_a.K[0, 0]), SIZE)
    return replace(scene, cameras=(cam_a, cam_b))


def _baseline_case(level: float, seed: int) -> Case:
    """Camera B beside camera A so that the cameras subtend ``level`` degrees at the object."""
    scene = syn.make_scene("box", seed, SIZE)
    ca = scene.cameras[0].centre
    target = np.array([0.0, 0.0, 0.2])
    dist = np.linalg.norm(ca - target)
    side = np.cross(target - ca, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    scene = _moved_camera_b(scene, ca + side * 2 * dist * np.tan(np.radians(level) / 2))
    corr = syn.correspondences(scene, np.random.default_rng(seed), 0.0, 8)
    return _case(scene, ("baseline", seed, level), corr, level)


def _epipole_case(level: float, seed: int) -> Case:
    """Camera B 0.9 m from camera A at ``level`` degrees off A's optical axis (inside A's view when small)."""
    scene = syn.make_scene("box", seed, SIZE)
    cam_a = scene.cameras[0]
    axis, right = cam_a.R[2], cam_a.R[0]
    a = np.radians(level)
    scene = _moved_camera_b(scene, cam_a.centre + 0.9 * (np.cos(a) * axis + np.sin(a) * right))
    corr = syn.correspondences(scene, np.random.default_rng(seed), 0.0, 8)
    e = cam_a.project(scene.cameras[1].centre[None])[0]
    offset = np.linalg.norm(e - np.array([SIZE[0] - 1, SIZE[1] - 1]) / 2) / (SIZE[0] / 2)
    return _case(scene, ("epipole", seed, level), corr, offset)


# --- detection on degraded photos ---------------------------------------------------------

DEGRADED_SCENE = "box_markers"


def degrade(img: np.ndarray, kind: str, level: float, seed: int) -> np.ndarray:
    """A degraded copy of an 8-bit BGR image: Gaussian blur (sigma px), JPEG (quality) or noise (sigma)."""
    import cv2

    if kind == "blur":
        return cv2.GaussianBlur(img, (0, 0), level) if level > 0 else img.copy()
    if kind == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(level)])
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)
    noise = np.random.default_rng(seed).normal(0.0, level, img.shape)
    return np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)


class DetectionFailed(Exception):
    """The automatic detection stopped (its one-line reason)."""


def _degraded_builder(kind: str) -> Callable[[float, int], Case]:
    def build(level: float, seed: int) -> Case:
        from .auto import AutoFailure, Detection, detect_correspondences
        from .imageio import read_image
        from .run import Timer
        from .scenes import load_scene

        scene = load_scene(DEGRADED_SCENE)
        imgs = [degrade(read_image(p), kind, level, seed + k) for k, p in enumerate((scene.image_a_path, scene.image_b_path))]
        det = Detection(scale=1.0)
        try:
            corr = detect_correspondences(imgs[0], imgs[1], resolve(), det, Timer())
        except AutoFailure as exc:
            raise DetectionFailed(str(exc)) from exc
        shapes = (imgs[0].shape[:2], imgs[1].shape[:2])
        return Case(corr, (scene.truth.vis_a, scene.truth.vis_b), shapes, level, None, tuple(det.warnings))

    return build


AXES: dict[str, Axis] = {a.name: a for a in (
    Axis("noise", "noise sigma on the points (px)", (0.0, 0.5, 1.0, 2.0, 4.0, 8.0), -1.0, _noise_case),
    Axis("points", "reference points on the plane", (100, 20, 8, 6, 5, 4), 1.0, _points_case),
    Axis("collinear", "reference points' RMS distance from one line (px, view A)",
         (0.4, 0.15, 0.05, 0.015, 0.005, 0.0015), 0.5, _collinear_case),
    Axis("close_pair", "distance between two of the five reference points (px, view A)",
         (0.3, 0.1, 0.03, 0.01, 0.003), 0.5, _close_pair_case),
    Axis("baseline", "baseline angle at the object (degrees)", (20.0, 10.0, 5.0, 2.0, 1.0, 0.5), 0.5, _baseline_case),
    Axis("epipole", "epipole's distance from image A's centre (half-widths)", (75.0, 60.0, 40.0, 25.0, 15.0), 0.5,
         _epipole_case),
    Axis("blur", "Gaussian blur of the photos (sigma px)", (0.0, 1.0, 2.0, 3.0), 0.0, _degraded_builder("blur"), 1),
    Axis("jpeg", "JPEG quality of the photos", (95, 75, 50, 25), 0.0, _degraded_builder("jpeg"), 1),
    Axis("noise_image", "sensor noise in the photos (sigma, 8-bit levels)", (0.0, 4.0, 8.0, 16.0), 0.0,
         _degraded_builder("noise"), 1),
)}
SYNTHETIC_AXES = ("noise", "points", "collinear", "close_pair", "baseline", "epipole")


# --- running --------------------------------------------------------------------------------


def add_noise(corr: Correspondences, rng: np.random.Generator, sigma: float) -> Correspondences:
    """Gaussian noise of sigma px on every 2D point of both views (none for sigma <= 0)."""
    return perturbed(corr, rng, sigma) if sigma > 0 else corr


def method_configs(base: Config | None = None) -> dict[str, Config]:
    base = base or resolve()
    return {name: apply_overrides(base, raw) for name, raw in METHODS.items()}


def score_case(case: Case, corr: Correspondences, config: Config) -> dict:
    """One method on one (noisy) case: status, shadow-region MAE and IoU (mean of views), warnings."""
    try:
        sol = solve_pair(corr, case.shapes, config, case.intrinsics)
    except GeometryError as exc:
        return {"status": "error", "mae_shadow": float("nan"), "iou_shadow": float("nan"), "spread": float("nan"),
                "warned": True, "warnings": str(exc)}
    scores = [score_visibility(v.visibility, t) for v, t in zip(sol.views, case.truth)]
    warnings = (*case.warnings, *sol.warnings)
    mae = [s["mae_shadow"] for s in scores if np.isfinite(s["mae_shadow"])]
    return {"status": "ok", "mae_shadow": float(np.mean(mae)) if mae else 0.0,
            "iou_shadow": float(np.mean([s["iou_shadow"] for s in scores])),
            "spread": sol.stability.predicted_mae if sol.stability else float("nan"), "warned": bool(warnings),
            "warnings": " | ".join(dict.fromkeys(warnings))}


def run_axis(axis: Axis, seeds: int, draws: int, configs: dict[str, Config], levels=None,
             progress: Callable[[str], None] | None = None) -> list[dict]:
    """Every (level, seed, draw, method) of one axis, as CSV rows."""
    rows = []
    for level in levels or axis.levels:
        for seed in range(seeds):
            base = {"axis": axis.name, "level": level, "seed": seed}
            try:
                case = axis.build(level, seed)
            except DetectionFailed as exc:
                rows += [base | {"measured": level, "draw": 0, "method": m, "status": "error", "mae_shadow": float("nan"),
                                 "iou_shadow": float("nan"), "spread": float("nan"), "warned": True,
                                 "warnings": str(exc)} for m in configs]
                continue
            sigma = level if axis.sigma < 0 else axis.sigma
            for draw in range(draws if sigma > 0 else 1):
                noisy = add_noise(case.corr, np.random.default_rng([seed, draw, 7]), sigma)
                for method, config in configs.items():
                    row = base | {"measured": case.measured, "draw": draw, "method": method}
                    rows.append(row | score_case(case, noisy, config))
            if progress:
                progress(f"{axis.name} {level:g} seed {seed}")
    return rows


def _levels(cells: list[dict]):
    """Per level of one axis and method, in order: the level, its rows, and each row's error
    (a failed draw counts 1.0, the worst score)."""
    for level in dict.fromkeys(r["level"] for r in cells):
        rs = [r for r in cells if r["level"] == level]
        yield level, rs, [1.0 if r["status"] != "ok" else float(r["mae_shadow"]) for r in rs]


def _median_measured(rows: list[dict]) -> float:
    return statistics.median(float(r["measured"]) for r in rows)


def breakdowns(rows: list[dict]) -> list[dict]:
    """Per axis and method: the breakdown level, and the silent failures and false alarms."""
    out = []
    keys = dict.fromkeys((r["axis"], r["method"]) for r in rows)
    for axis, method in keys:
        cells = [r for r in rows if r["axis"] == axis and r["method"] == method]
        first, first_x, curve = None, "", []
        broken_draws = silent = alarms = unbroken = 0
        for level, rs, errs in _levels(cells):
            median = statistics.median(errs)
            curve.append((level, median))
            failed = sum(r["status"] != "ok" for r in rs)
            if first is None and (median > BREAK_MAE or failed > len(rs) / 2):
                first, first_x = level, f"{_median_measured(rs):.3g}"
            for r, e in zip(rs, errs):
                if e > BREAK_MAE:
                    broken_draws += 1
                    silent += not _flag(r["warned"])
                else:
                    unbroken += 1
                    alarms += _flag(r["warned"])
        out.append({"axis": axis, "method": method, "breakdown": "" if first is None else first, "breakdown_x": first_x,
                    "broken_draws": broken_draws, "silent": silent, "unbroken_draws": unbroken, "false_alarms": alarms,
                    "median_mae_by_level": " ".join(f"{lv:g}:{m:.3f}" for lv, m in curve)})
    return out


def breakdown_table(path: str | Path) -> str:
    """``breakdown.csv`` as a markdown table."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    lines = ["| axis | method | breaks at (level; measured) | broken draws | silent | unbroken draws | false alarms |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        at = f"{r['breakdown']}; {r['breakdown_x']}" if r["breakdown"] else "does not break"
        lines.append(f"| {r['axis']} | {r['method']} | {at} | {r['broken_draws']} | {r['silent']} | "
                     f"{r['unbroken_draws']} | {r['false_alarms']} |")
    return "\n".join(lines)


def _flag(value) -> bool:
    return value is True or str(value) == "True"


def write_csv(path: Path, rows: list[dict], fields) -> Path:
    """``rows`` under the header ``fields`` (a missing key is an empty cell); returns ``path``."""
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_chart(rows: list[dict], path: Path) -> Path:
    """One panel per axis: median shadow-region MAE (failures count 1) against the measured stress."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_present = list(dict.fromkeys(r["axis"] for r in rows))
    cols = 3
    fig, grid = plt.subplots((len(axes_present) + cols - 1) // cols, cols, figsize=(13, 3.6 * ((len(axes_present) + 2) // 3)),
                             squeeze=False)
    styles = {"paper": ("s", "tab:red"), "sampled": ("o", "tab:blue"), "exact": ("^", "tab:green"),
              "exact+refine": ("*", "k")}
    summary = {(b["axis"], b["method"]): b["breakdown"] for b in breakdowns(rows)}
    for ax, name in zip(grid.flat, axes_present):
        for method in dict.fromkeys(r["method"] for r in rows):
            xs, ys, fails = _curve([r for r in rows if r["axis"] == name and r["method"] == method])
            marker, colour = styles.get(method, ("x", "grey"))
            ax.plot(xs, ys, marker=marker, color=colour, label=method, lw=1)
            bad = summary.get((name, method))
            if bad != "":
                i = [lv for lv in dict.fromkeys(r["level"] for r in rows if r["axis"] == name)].index(bad)
                ax.scatter([xs[i]], [ys[i]], s=200, facecolors="none", edgecolors=colour, lw=2)
            for x, f in zip(xs, fails):
                if f:
                    ax.annotate(f"{f:.0%} fail", (x, 1.0), fontsize=6, color=colour)
        ax.axhline(BREAK_MAE, color="grey", ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 1.5)
        ax.set_xlabel(AXES[name].label if name in AXES else name, fontsize=8)
        ax.set_ylabel("shadow-region MAE", fontsize=8)
        ax.set_title(name, fontsize=9)
        if _log_x(name):
            ax.set_xscale("log")
        if name in ("points", "baseline", "collinear", "close_pair", "epipole", "jpeg"):
            ax.invert_xaxis()  # stress grows to the right
    for ax in list(grid.flat)[len(axes_present):]:
        ax.axis("off")
    grid.flat[0].legend(fontsize=7)
    fig.suptitle(f"Stability: median over draws; circle = breakdown (MAE > {BREAK_MAE:g} or most draws fail)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _log_x(name: str) -> bool:
    return name in ("points", "collinear", "close_pair", "baseline")


def _curve(cells: list[dict]) -> tuple[list[float], list[float], list[float]]:
    """Per level: the median measured stress, the median error (failures = 1), the failure fraction."""
    xs, ys, fails = [], [], []
    for _, rs, errs in _levels(cells):
        xs.append(_median_measured(rs))
        ys.append(max(statistics.median(errs), 1e-3))
        fails.append(sum(r["status"] != "ok" for r in rs) / len(rs))
    return xs, ys, fails


def run_study(out_dir: str | Path, axes: list[str], seeds: int = 3, draws: int = 2, quick: bool = False,
              progress: Callable[[str], None] | None = None) -> tuple[Path, Path, Path]:
    """Run the chosen axes; write stability.csv, breakdown.csv and stability.png into ``out_dir``.

    ``quick`` keeps the mildest and the harshest level of each axis, one seed and one draw.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    configs = method_configs()
    rows = []
    for name in axes:
        axis = AXES[name]
        levels = (axis.levels[0], axis.levels[-1]) if quick else None
        n_seeds = 1 if quick else (axis.seeds or seeds)
        rows += run_axis(axis, n_seeds, 1 if quick else draws, configs, levels, progress)
    table = breakdowns(rows)
    return (write_csv(out_dir / "stability.csv", rows, ROW_FIELDS),
            write_csv(out_dir / "breakdown.csv", table, list(table[0])),
            write_chart(rows, out_dir / "stability.png"))
