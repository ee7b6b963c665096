"""``shadowpair bench``: speed against accuracy for every shadow method worth charting.

Over the bundled scenes (their oracle correspondences, so the comparison is about
the shadow methods, not detection), it runs

- the paper's five-point cross ratio with edge propagation, sampled with N lights;
- the closed form sampled with N in {2, 4, 8, 16, 32, 64, 128};
- the exact visibility;

each with the refinement on and off. It times the shadow stage (both views) and
the full run in-process, takes the median of repeats, scores each result against
the rendered truth, and writes ``bench.csv`` and two charts (time on a log axis
against the shadow-region error, Pareto front marked): one for the shadow stage,
one for the full pipeline.

The automatic-run sweep (:func:`run_auto_bench`) does the same for the whole
pipeline with nothing given but the photos: each feature backend under each preset
on each scene, ``run_and_save`` in-process into a scratch folder, the median wall time
of repeats and the median per-stage times from the report, both views scored
against the truth. A run that fails is a row with status ``failed`` and its reason.
It writes ``bench_auto.csv`` and ``chart_auto_pipeline.png``.
"""

from __future__ import annotations

import itertools
import math
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from detectors.registry import FEATURE_BACKENDS

from .api import run_and_save
from .auto import AutoFailure
from .config import PRESETS, Config, apply_overrides, preset, resolve
from .evaluate import evaluate_run, score_visibility
from .imageio import read_image
from .points_io import read_points
from .run import Timer, solve_pair
from .scenes import load_scene
from .stability import write_csv

__all__ = ["Variant", "variants", "run_bench", "pareto_front", "write_charts", "FIELDS",
           "AutoCombo", "AutoSummary", "auto_combos", "run_auto_bench", "summarise_auto", "auto_table",
           "write_auto_chart", "AUTO_BACKENDS", "AUTO_FIELDS"]

SAMPLED_LIGHTS = (2, 4, 8, 16, 32, 64, 128)
PAPER_LIGHTS = (8, 30)
SCORES = ("mae", "mae_shadow", "iou_umbra", "iou_shadow")
FIELDS = ("scene", "method", "lights", "refine", "shadow_s", "full_s", *SCORES)

# The feature backends charted by default for the automatic run (all of
# detectors.registry.FEATURE_BACKENDS can be asked for).
AUTO_BACKENDS = ("opencv_sift", "opencv_orb", "kornia_dog")
# Stages of the automatic run's report, in run order; "visibility" is both views together and
# "other" every stage the report has and this list does not name, except the stages that
# run beside the others (BESIDE_STAGES), which the stacked chart cannot show.
AUTO_STAGES = ("load", "planes", "objects", "faces", "epipole", "vertices", "refine", "geometry", "visibility", "composite",
               "other")
AUTO_FIELDS = ("scene", "backend", "preset", "status", "message", "full_s", *(f"{s}_s" for s in AUTO_STAGES), *SCORES)
# The stability check and the overlays run in threads beside the visibility and the writes
# (pipeline.run.stability_beside, pipeline.auto._draw_and_write), the objects' feet and
# polygons beside the faces and the epipole (pipeline.auto._feet_and_polygons).
BESIDE_STAGES = ("stability", "overlays", "outlines")


@dataclass(frozen=True)
class Variant:
    """One point of the chart: a shadow method, its light count, refinement on or off."""

    method: str  # "paper", "sampled" or "exact"
    lights: int
    refine: bool

    @property
    def label(self) -> str:
        name = "exact" if self.method == "exact" else f"{self.method} N={self.lights}"
        return f"{name}{'' if self.refine else ', no refine'}"

    def config(self, base: Config) -> Config:
        shadow = {"method": "paper" if self.method == "paper" else "closed-form", "exact": self.method == "exact"}
        if self.method != "exact":
            shadow["lights"] = self.lights
        return apply_overrides(base, {"shadow": shadow, "refine": {"enabled": self.refine}})


def variants(sampled=SAMPLED_LIGHTS, paper=PAPER_LIGHTS, refine=(True, False)) -> list[Variant]:
    out = []
    for r in refine:
        out += [Variant("paper", n, r) for n in paper]
        out += [Variant("sampled", n, r) for n in sampled]
        out.append(Variant("exact", 0, r))
    return out


def _median_time(fn, repeats: int):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def _bench_scene(name: str, chosen: list[Variant], repeats: int, base: Config) -> list[dict]:
    scene = load_scene(name)
    images = [read_image(p) for p in (scene.image_a_path, scene.image_b_path)]
    pf = read_points(scene.points_path)
    shapes = tuple(img.shape[:2] for img in images)
    intrinsics = {v: scene.cameras[v].K for v in "ab"} if scene.cameras else None
    rows = []
    for variant in chosen:
        config = variant.config(base)

        def full(config=config):
            timer = Timer()
            return solve_pair(pf.correspondences, shapes, config, intrinsics, timer), timer

        full_s, (solution, timer) = _median_time(full, repeats)
        shadow_s = timer.seconds.get("visibility_a", 0.0) + timer.seconds.get("visibility_b", 0.0)
        scores = [score_visibility(v.visibility, t) for v, t in zip(solution.views, (scene.truth.vis_a, scene.truth.vis_b))]
        row = {"scene": name, "method": variant.method, "lights": variant.lights, "refine": variant.refine,
               "shadow_s": shadow_s, "full_s": full_s}
        row.update(_mean_scores(scores))
        rows.append(row)
    return rows


def _mean_scores(scores: list[dict]) -> dict[str, float]:
    """The mean over the views of each score the bench keeps."""
    return {key: float(np.mean([s[key] for s in scores])) for key in SCORES}


def run_bench(out_dir: str | Path, scenes: list[str], chosen: list[Variant], repeats: int = 3, base: Config | None = None,
              charts: bool = True) -> Path:
    """Run the sweep, write ``bench.csv`` (and the charts) into ``out_dir``; return the CSV path."""
    base = base or resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [row for name in scenes for row in _bench_scene(name, chosen, repeats, base)]
    path = write_csv(out_dir / "bench.csv", rows, FIELDS)
    if charts:
        write_charts(rows, out_dir)
    return path


def _summarise(rows: list[dict]) -> dict[Variant, tuple[float, float, float]]:
    """Per variant, the median over scenes of (shadow time, full time, shadow-region MAE)."""
    groups: dict[Variant, list[dict]] = {}
    for r in rows:
        groups.setdefault(Variant(r["method"], int(r["lights"]), bool(r["refine"])), []).append(r)
    return {
        v: tuple(float(np.median([float(r[k]) for r in rs])) for k in ("shadow_s", "full_s", "mae_shadow"))
        for v, rs in groups.items()
    }


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both time and error (lower is better)."""
    front = []
    for i, (t, e) in enumerate(points):
        if not any((t2 <= t and e2 <= e) and (t2 < t or e2 < e) for j, (t2, e2) in enumerate(points) if j != i):
            front.append(i)
    return sorted(front, key=lambda i: points[i][0])


@dataclass(frozen=True)
class _Point:
    """One marker of a speed-against-accuracy chart."""

    seconds: float
    error: float
    marker: str
    colour: str
    label: str  # legend entry; points may share one
    note: str = ""  # a few words beside the marker
    alpha: float = 1.0
    size: float = 40
    front: bool = True  # may be on the Pareto front


MEDIAN_OF_REPEATS = "seconds (median over scenes of the median of repeats)"


def _speed_accuracy_chart(points: list[_Point], title: str, path: Path, footnote: str = "", xlabel: str = MEDIAN_OF_REPEATS,
                          log_y: bool = True, legend_outside: bool = False, front_label: str = "Pareto front") -> Path:
    """Seconds (log x) against the shadow-region MAE (log y unless ``log_y`` is false), the Pareto
    front of the points that may be on it dashed and circled; ``legend_outside`` puts the legend
    right of the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(10.5, 5) if legend_outside else (7.5, 5))
    pts = [(p.seconds, p.error) for p in points]
    for p in points:
        y = max(p.error, 1e-5)
        ax.scatter(p.seconds, y, marker=p.marker, color=p.colour, alpha=p.alpha, s=p.size, label=p.label)
        if p.note:
            ax.annotate(p.note, (p.seconds, y), fontsize=7, xytext=(4, 4), textcoords="offset points")
    if points:
        eligible = [i for i, p in enumerate(points) if p.front]
        front = [eligible[j] for j in pareto_front([pts[i] for i in eligible])]
        ax.plot([pts[i][0] for i in front], [max(pts[i][1], 1e-5) for i in front], "k--", lw=1)
        ax.scatter([pts[i][0] for i in front], [max(pts[i][1], 1e-5) for i in front], s=260, facecolors="none",
                   edgecolors="k", label=front_label)
        ax.set_xscale("log")
        if log_y:
            ax.set_yscale("log")
        seconds = [t for t, _ in pts]
        if max(seconds) < 10 * min(seconds):  # under a decade: plain numbers on every tick
            ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        else:
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        where = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)} if legend_outside else {"loc": "upper right"}
        ax.legend(unique.values(), unique.keys(), fontsize=7, **where)
    else:
        ax.text(0.5, 0.5, "nothing to plot", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("visibility MAE over the shadow region")
    ax.set_title(f"Speed against accuracy: {title}")
    if footnote:
        fig.text(0.01, 0.01, footnote, fontsize=7, ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.03, 1, 1) if footnote else (0, 0, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_charts(rows: list[dict], out_dir: Path) -> list[Path]:
    """Time (log x) against the shadow-region MAE, Pareto front marked: shadow stage and full run."""
    summary = _summarise(rows)
    styles = {"paper": ("s", "tab:red"), "sampled": ("o", "tab:blue"), "exact": ("*", "tab:green")}
    names = {"paper": "paper (5-point cross ratio, edge propagation)", "sampled": "closed form, N sampled lights",
             "exact": "exact visibility"}
    paths = []
    for column, title, name in ((0, "shadow stage (both views)", "chart_shadow_stage.png"),
                                (1, "full run in-process (refine, geometry, shadow)", "chart_full_run.png")):
        points = [_Point(medians[column], medians[2], *styles[v.method],
                         label=f"{names[v.method]}{'' if v.refine else ', no refinement'}",
                         note=f"N={v.lights}" if v.refine and v.method != "exact" else "",
                         alpha=1.0 if v.refine else 0.35, size=120 if v.method == "exact" else 40)
                  for v, medians in summary.items()]
        paths.append(_speed_accuracy_chart(points, title, out_dir / name))
    return paths


# --- the automatic run: feature backend x preset ---------------------------------------------

@dataclass(frozen=True)
class AutoCombo:
    """One point of the automatic-run chart: a feature backend under a named preset."""

    backend: str  # a name from detectors.registry.FEATURE_BACKENDS
    preset: str  # a name from pipeline.config.PRESETS

    @property
    def label(self) -> str:
        return f"{self.backend}, {self.preset}"

    def config(self) -> Config:
        return apply_overrides(preset(self.preset), {"detect": {"feature_backend": self.backend}})


def auto_combos(backends=AUTO_BACKENDS, presets=tuple(PRESETS)) -> list[AutoCombo]:
    """Every backend under every preset, backend by backend."""
    return [AutoCombo(b, p) for b in backends for p in presets]


def _one_line(text: str, limit: int = 300) -> str:
    """``text`` on one line, at most ``limit`` characters (a CSV cell, a log line)."""
    return " ".join(text.split())[:limit]


def _guarded_run_auto(scene, config: Config, out: Path) -> tuple[dict | None, str]:
    """``run_and_save`` into ``out``: ``(timings_s, "")``, or ``(None, the failure line)`` when it fails."""
    try:
        result = run_and_save(scene.image_a_path, scene.image_b_path, out, config=config)
    except AutoFailure as exc:
        return None, _one_line(str(exc))
    except Exception as exc:  # a failing run is a row of the sweep, never its end
        return None, _one_line(f"{type(exc).__name__}: {exc}")
    return result.report["timings_s"], ""


def _stage_seconds(timings: list[dict]) -> dict[str, float]:
    """Per stage of ``AUTO_STAGES`` (columns ``<stage>_s``), the median over repeats; 0 where it did not run."""
    def seconds(t: dict, stage: str) -> float:
        if stage == "visibility":
            return t.get("visibility_a", 0.0) + t.get("visibility_b", 0.0)
        if stage == "other":
            return sum(v for k, v in t.items()
                       if k not in AUTO_STAGES and k not in ("visibility_a", "visibility_b", *BESIDE_STAGES))
        return t.get(stage, 0.0)

    return {f"{stage}_s": statistics.median(seconds(t, stage) for t in timings) for stage in AUTO_STAGES}


def _auto_scores(out: Path, scene) -> dict[str, float]:
    """Views A and B of the run in ``out`` against the scene's truth, averaged."""
    views = evaluate_run(out, scene)["views"]
    return _mean_scores([views[v] for v in "ab"])


def _warm_up(backend: str) -> None:
    """Detect once on a small noise image, untimed, so that a backend's lazy imports (torch and
    kornia take seconds) are not charged to its first timed run."""
    image = np.random.default_rng(0).integers(0, 256, (96, 128), dtype=np.uint8)
    try:
        FEATURE_BACKENDS[backend].detect(image)
    except Exception:  # a backend that cannot run fails in its own rows, with its reason
        pass


def _auto_row(scene, combo: AutoCombo, repeats: int) -> dict:
    """One scene under one combination: median wall time of ``repeats`` runs, stage times, scores or failure."""
    config = combo.config()
    row = {"scene": scene.name, "backend": combo.backend, "preset": combo.preset}
    with tempfile.TemporaryDirectory(prefix="shadowpair-bench-") as tmp:
        outs = (Path(tmp) / f"run{k}" for k in itertools.count())
        attempts = []

        def once():
            out = next(outs)
            attempts.append(_guarded_run_auto(scene, config, out))
            return out

        row["full_s"], out = _median_time(once, repeats)
        failures = [reason for timings, reason in attempts if timings is None]
        if failures:
            return {**row, "status": "failed", "message": failures[-1]}
        try:
            scores = _auto_scores(out, scene)
        except ValueError as exc:  # e.g. non-finite visibility: the run's fault, not the sweep's
            return {**row, "status": "failed", "message": _one_line(f"scoring: {exc}")}
    return {**row, "status": "ok", "message": "", **_stage_seconds([t for t, _ in attempts]), **scores}


def run_auto_bench(out_dir: str | Path, scenes: list[str], combos: list[AutoCombo], repeats: int = 1,
                   charts: bool = True, log: Callable[[str], None] | None = None) -> Path:
    """Run every combination on every scene automatically; write ``bench_auto.csv`` (and the chart)
    into ``out_dir``; return the CSV path. ``log`` gets one line per run (scene and combination)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loaded = [load_scene(name) for name in scenes]
    rows = []
    for backend in dict.fromkeys(c.backend for c in combos):
        _warm_up(backend)
    for scene in loaded:  # all combinations scene by scene, so that a spell of load spreads over them
        for combo in combos:
            row = _auto_row(scene, combo, repeats)
            rows.append(row)
            if log:
                log(f"{scene.name}, {combo.label}: {row['status']} in {row['full_s']:.1f} s"
                    + (f" ({row['message']})" if row["message"] else ""))
    path = write_csv(out_dir / "bench_auto.csv", rows, AUTO_FIELDS)
    if charts:
        write_auto_chart(rows, out_dir)
    return path


@dataclass(frozen=True)
class AutoSummary:
    """One combination over the scenes: medians over the successful runs, and the scenes that failed."""

    full_s: float
    mae_shadow: float
    iou_shadow: float
    scenes: int
    failed: tuple[str, ...]

    @property
    def any_ok(self) -> bool:
        return len(self.failed) < self.scenes


def summarise_auto(rows: list[dict]) -> dict[AutoCombo, AutoSummary]:
    """Per combination (in the rows' order), the median over the scenes whose run succeeded."""
    groups: dict[AutoCombo, list[dict]] = {}
    for r in rows:
        groups.setdefault(AutoCombo(r["backend"], r["preset"]), []).append(r)
    out = {}
    for combo, rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]

        def median(key: str, ok: list[dict] = ok) -> float:
            return float(np.median([float(r[key]) for r in ok])) if ok else math.nan

        out[combo] = AutoSummary(median("full_s"), median("mae_shadow"), median("iou_shadow"), len(rs),
                                 tuple(r["scene"] for r in rs if r["status"] != "ok"))
    return out


def auto_table(rows: list[dict]) -> str:
    """The summary as a Markdown table (BENCHMARKS.md §4b)."""
    lines = ["| backend | preset | full run in-process (s) | MAE over the shadow region | any-shadow IoU | failed scenes |",
             "| --- | --- | --- | --- | --- | --- |"]
    for combo, s in summarise_auto(rows).items():
        failed = f"{len(s.failed)} of {s.scenes}" + (f" ({', '.join(s.failed)})" if s.failed else "")
        if s.any_ok:
            lines.append(f"| {combo.backend} | {combo.preset} | {s.full_s:.2f} | {s.mae_shadow:.4f} | "
                         f"{s.iou_shadow:.3f} | {failed} |")
        else:
            lines.append(f"| {combo.backend} | {combo.preset} | - | - | - | {failed} |")
    return "\n".join(lines)


AUTO_MARKERS = ("o", "s", "^", "D", "v", "P")
PRESET_COLOURS = ("tab:orange", "tab:blue", "tab:purple", "tab:gray")


def write_auto_chart(rows: list[dict], out_dir: Path) -> Path:
    """Full automatic run (log x) against the shadow-region MAE per backend and preset, the Pareto
    front of the combinations that succeeded on every scene marked."""
    summary = summarise_auto(rows)
    backends = list(dict.fromkeys(c.backend for c in summary))
    marker = dict(zip(backends, itertools.cycle(AUTO_MARKERS)))
    colour = dict(zip(PRESETS, itertools.cycle(PRESET_COLOURS)))
    points, none_ok = [], []
    for combo, s in summary.items():
        if not s.any_ok:
            none_ok.append(combo.label)
            continue
        # A combination that fails on some scenes is a median over the others (often the easy
        # ones): drawn faded and kept off the front.
        failed = f" ({len(s.failed)} of {s.scenes} scenes failed)" if s.failed else ""
        points.append(_Point(s.full_s, s.mae_shadow, marker[combo.backend], colour.get(combo.preset, "k"),
                             label=f"{combo.label}{failed}", alpha=0.4 if s.failed else 1.0, size=60,
                             front=not s.failed))
    footnote = f"no successful run: {'; '.join(none_ok)}" if none_ok else ""
    return _speed_accuracy_chart(points, "automatic run in-process (detection and shadow)",
                                 Path(out_dir) / "chart_auto_pipeline.png", footnote,
                                 xlabel="seconds (median over the scenes whose run succeeded of the median of repeats)",
                                 log_y=False,
                                 legend_outside=True, front_label="Pareto front of the combinations with no failed scene")
