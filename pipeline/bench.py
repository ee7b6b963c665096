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
"""

from __future__ import annotations

import csv
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, apply_overrides, resolve
from .evaluate import score_visibility
from .imageio import read_image
from .points_io import read_points
from .run import Timer, solve_pair
from .scenes import load_scene

__all__ = ["Variant", "variants", "run_bench", "pareto_front", "write_charts", "FIELDS"]

SAMPLED_LIGHTS = (2, 4, 8, 16, 32, 64, 128)
PAPER_LIGHTS = (8, 30)
FIELDS = ("scene", "method", "lights", "refine", "shadow_s", "full_s", "mae", "mae_shadow", "iou_umbra", "iou_shadow")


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

        def full():
            timer = Timer()
            return solve_pair(pf.correspondences, shapes, config, intrinsics, timer), timer

        full_s, (solution, timer) = _median_time(full, repeats)
        shadow_s = timer.seconds.get("visibility_a", 0.0) + timer.seconds.get("visibility_b", 0.0)
        scores = [score_visibility(v.visibility, t) for v, t in zip(solution.views, (scene.truth.vis_a, scene.truth.vis_b))]
        row = {"scene": name, "method": variant.method, "lights": variant.lights, "refine": variant.refine,
               "shadow_s": shadow_s, "full_s": full_s}
        for key in ("mae", "mae_shadow", "iou_umbra", "iou_shadow"):
            row[key] = float(np.mean([s[key] for s in scores]))
        rows.append(row)
    return rows


def run_bench(out_dir: str | Path, scenes: list[str], chosen: list[Variant], repeats: int = 3, base: Config | None = None, charts: bool = True) -> Path:
    """Run the sweep, write ``bench.csv`` (and the charts) into ``out_dir``; return the CSV path."""
    base = base or resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [row for name in scenes for row in _bench_scene(name, chosen, repeats, base)]
    path = out_dir / "bench.csv"
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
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


def write_charts(rows: list[dict], out_dir: Path) -> list[Path]:
    """Time (log x) against the shadow-region MAE, Pareto front marked: shadow stage and full run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    summary = _summarise(rows)
    chosen = list(summary)
    paths = []
    for column, title, name in ((0, "shadow stage (both views)", "chart_shadow_stage.png"), (1, "full run in-process (refine, geometry, shadow)", "chart_full_run.png")):
        pts = [(summary[v][column], summary[v][2]) for v in chosen]
        fig, ax = plt.subplots(figsize=(7.5, 5))
        styles = {"paper": ("s", "tab:red"), "sampled": ("o", "tab:blue"), "exact": ("*", "tab:green")}
        names = {"paper": "paper (5-point cross ratio, edge propagation)", "sampled": "closed form, N sampled lights", "exact": "exact visibility"}
        for v, (t, e) in zip(chosen, pts):
            marker, colour = styles[v.method]
            label = f"{names[v.method]}{'' if v.refine else ', no refinement'}"
            ax.scatter(t, max(e, 1e-5), marker=marker, color=colour, alpha=1.0 if v.refine else 0.35,
                       s=120 if v.method == "exact" else 40, label=label)
            if v.refine and v.method != "exact":
                ax.annotate(f"N={v.lights}", (t, max(e, 1e-5)), fontsize=7, xytext=(4, 4), textcoords="offset points")
        front = pareto_front(pts)
        ax.plot([pts[i][0] for i in front], [max(pts[i][1], 1e-5) for i in front], "k--", lw=1)
        ax.scatter([pts[i][0] for i in front], [max(pts[i][1], 1e-5) for i in front], s=260, facecolors="none",
                   edgecolors="k", label="Pareto front")
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("seconds (median over scenes of the median of repeats)")
        ax.set_ylabel("visibility MAE over the shadow region")
        ax.set_title(f"Speed against accuracy: {title}")
        ax.legend(unique.values(), unique.keys(), loc="upper right", fontsize=7)
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
