"""Speed against accuracy of the automatic run: every config's speed ratio and how much of the accuracy targets it uses.

Each config of :data:`CONFIGS` (a preset and overrides, as ``shadowpair run --preset P
--set K=V``) is measured twice, in one process:

- **accuracy**: ``bench/auto_run.score`` on the scenes the targets cover (every bundled
  scene but curved and hard), scored against the rendered truth. A view's *target use*
  is the larger of ``MAE / MAE target`` and ``(1 - IoU) / (1 - IoU target)``, with the
  project's accuracy targets (IoU 0.9 and MAE 0.05; no_markers 0.85 and 0.075, its 1.5x); a
  config's is the largest over those scenes' views, so at most 1 meets every accuracy
  target, and a scene that fails counts as infinite. The worst scene is named.
- **speed**: ``run_and_save`` on the 800x600 pair of ``bench/auto_speed.py`` against its
  baseline (SIFT on both images, matching, MAGSAC). For ``--rounds`` rounds every config
  runs once, each right after a baseline of its own; a config's ratio is the median of
  its runs' ratios to those baselines, so load that drifts between rounds hits both
  sides of each ratio alike.

``checked`` says whether the config keeps what the default run promises beyond the
scores: the refinement (the design's torch stage) and the stability check (the warning
when the geometry is unstable). Writes ``tradeoff.csv`` and ``tradeoff.png`` (ratio
against target use, the box that meets both targets shaded) under ``--out``.

    python bench/auto_tradeoff.py [--rounds 5] [--configs NAME ...] [--out bench/charts]
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import tempfile
import time
from pathlib import Path

import cv2

# Sibling scripts: run as ``python bench/<script>.py``, bench/ is sys.path[0].
from auto_run import score
from auto_speed import baseline, write_pair

from pipeline.api import run_and_save
from pipeline.config import Config, resolve
from pipeline.run import import_for

# name: (preset, overrides). Every knob here is one a user can set; none is new.
CONFIGS: dict[str, tuple[str, tuple[str, ...]]] = {
    "balanced": ("balanced", ()),
    "accurate": ("accurate", ()),
    "balanced, colour models at 0.25": ("balanced", ("detect.regions.grabcut_model_scale=0.25",)),
    "balanced, no foot recut": ("balanced", ("detect.foot_band_px=0",)),
    "balanced, cut at half size": ("balanced", ("detect.regions.grabcut_scale=0.5",)),
    "balanced, 4 stability draws": ("balanced", ("shadow.stability_draws=4",)),
    "balanced, 3000 keypoints": ("balanced", ("detect.features.max_keypoints=3000",)),
    "balanced, ORB": ("balanced", ("detect.feature_backend=opencv_orb",)),
    "balanced, no refinement": ("balanced", ("refine.enabled=false",)),
    "fast": ("fast", ()),
    "fast, no check, models 0.25, no foot recut": (
        "fast", ("shadow.stability_draws=0", "detect.regions.grabcut_model_scale=0.25", "detect.foot_band_px=0")),
    "fast, no check, cut at half size, no foot recut": (
        "fast", ("shadow.stability_draws=0", "detect.regions.grabcut_scale=0.5", "detect.foot_band_px=0")),
}
# The accuracy targets per scene: (IoU at least, MAE at most). curved and hard are
# recorded, not targeted.
TARGETS: dict[str, tuple[float, float]] = {
    "box_markers": (0.9, 0.05), "multi_objects": (0.9, 0.05), "room_corner": (0.9, 0.05), "slab": (0.9, 0.05),
    "unequal_heights": (0.9, 0.05), "no_markers": (0.85, 0.075),
}
SPEED_TARGET = 2.5
FIELDS = ("config", "preset", "overrides", "checked", "ratio", "ratio_q1", "ratio_q3", "run_s", "baseline_s", "target_use",
          "worst", "failed", "mae_sum")


def config_of(name: str) -> Config:
    preset, overrides = CONFIGS[name]
    return resolve(preset, assignments=list(overrides))


def checked(config: Config) -> bool:
    """Whether ``config`` keeps the refinement and the stability check."""
    return config.refine.enabled and config.shadow.stability_draws > 0


def target_use(row: dict, scene: str) -> float:
    """The larger of MAE / target and IoU shortfall / allowed shortfall over both views (inf: failed)."""
    if "failed" in row:
        return math.inf
    iou_min, mae_max = TARGETS[scene]
    return max(max(row[f"mae_{v}"] / mae_max, (1.0 - row[f"iou_{v}"]) / (1.0 - iou_min)) for v in "ab")


def accuracy(name: str, out_root: Path) -> dict:
    """Target use (the worst scene's), the worst scene, failed scenes and summed MAE of one config."""
    preset, overrides = CONFIGS[name]
    uses, failed, mae = {}, [], 0.0
    for scene in TARGETS:
        row = score(scene, preset, out_root / name.replace(" ", "_").replace(",", ""), list(overrides))
        uses[scene] = target_use(row, scene)
        if "failed" in row:
            failed.append(scene)
        else:
            mae += row["mae_a"] + row["mae_b"]
    worst = max(uses, key=uses.get)
    return {"target_use": uses[worst], "worst": worst, "failed": " ".join(failed), "mae_sum": mae}


def speed(names: list[str], rounds: int, folder: Path) -> dict[str, dict]:
    """Per config, the median ratio of its runs to the baseline timed just before each, and the medians."""
    a, b = write_pair(folder)
    img_a, img_b = cv2.imread(str(a)), cv2.imread(str(b))
    configs = {n: config_of(n) for n in names}
    for c in configs.values():
        import_for(c)
    for _n, c in configs.items():  # warm every path once
        run_and_save(a, b, folder / "warm", config=c)
    times: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
    for r in range(rounds):
        for n, c in configs.items():
            t = time.perf_counter()
            baseline(img_a, img_b)
            base = time.perf_counter() - t
            t = time.perf_counter()
            run_and_save(a, b, folder / f"r{r}", config=c)
            times[n].append((time.perf_counter() - t, base))
    out = {}
    for n, ts in times.items():
        ratios = sorted(run / base for run, base in ts)
        q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
        out[n] = {"ratio": statistics.median(ratios), "ratio_q1": q[0], "ratio_q3": q[2],
                  "run_s": statistics.median(run for run, _ in ts), "baseline_s": statistics.median(b for _, b in ts)}
    return out


def write_chart(rows: list[dict], path: Path) -> Path:
    """Speed ratio (x, median and quartiles of the rounds) against target use (y, log); the box where
    both targets are met is shaded.
    Points are numbered in ``rows``' order, the key beside the axes; a config with a failed
    scene sits on the top edge."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, key) = plt.subplots(1, 2, figsize=(11, 5.5), gridspec_kw={"width_ratios": [3, 1.35]})
    finite = [r["target_use"] for r in rows if math.isfinite(r["target_use"])]
    top = max(finite + [2.0]) * 2.0
    left = min(1.8, min(r["ratio"] for r in rows) - 0.2)
    ax.add_patch(plt.Rectangle((left, 1e-3), SPEED_TARGET - left, 1.0 - 1e-3, color="tab:green", alpha=0.12, lw=0))
    ax.axvline(SPEED_TARGET, color="tab:green", ls=":", lw=1)
    ax.axhline(1.0, color="tab:green", ls=":", lw=1)
    lines = []
    for i, r in enumerate(rows, start=1):
        y = r["target_use"] if math.isfinite(r["target_use"]) else top
        colour = "k" if r["checked"] else "tab:red"
        ax.errorbar([r["ratio"]], [y], xerr=[[r["ratio"] - r["ratio_q1"]], [r["ratio_q3"] - r["ratio"]]], fmt="none",
                    ecolor=colour, alpha=0.4, lw=1)
        ax.scatter([r["ratio"]], [y], marker="o" if r["checked"] else "x", color=colour)
        ax.annotate(str(i), (r["ratio"], y), fontsize=8, xytext=(4, 3), textcoords="offset points")
        worst = f"fails {r['failed']}" if r["failed"] else f"{r['target_use']:.2f}, {r['worst']}"
        lines.append(f"{i:2d}  {r['config']}\n     {r['ratio']:.2f}x, {worst}")
    ax.set_xlim(left, max(r["ratio"] for r in rows) + 0.3)
    ax.set_yscale("log")
    ax.set_ylim(min([0.5] + [0.8 * u for u in finite]), top * 1.3)
    ax.set_xlabel("run time / baseline (SIFT + matching + MAGSAC), 800x600, same process")
    ax.set_ylabel("target use, worst scene and view (<= 1 meets)")
    ax.set_title("Automatic run, speed against accuracy (o: keeps refinement and stability check; x: drops one)",
                 fontsize=9)
    key.axis("off")
    key.text(0, 1, "\n".join(lines), va="top", family="monospace", fontsize=6.8, transform=key.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``tradeoff.csv``, typed as :func:`main` wrote them."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["checked"] = r["checked"] == "True"
        for k in ("ratio", "ratio_q1", "ratio_q3", "run_s", "baseline_s", "target_use", "mae_sum"):
            r[k] = float(r[k])
    return rows


def print_table(rows: list[dict]) -> None:
    print("| config | ratio (quartiles) | run s | baseline s | target use (worst scene) | checked |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        use = f"{r['target_use']:.2f} ({r['worst']})" if math.isfinite(r["target_use"]) else f"fails: {r['failed']}"
        print(f"| {r['config']} | {r['ratio']:.2f}x ({r['ratio_q1']:.2f}-{r['ratio_q3']:.2f}) | {r['run_s']:.3f} | "
              f"{r['baseline_s']:.3f} | {use} | {'yes' if r['checked'] else 'no'} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS), metavar="NAME")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "charts"),
                    help="where tradeoff.csv and tradeoff.png go (replaced; default: bench/charts)")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw the chart from --out's tradeoff.csv (--configs and --rounds unused)")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f"--rounds {args.rounds}: expected at least 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        rows = read_rows(out / "tradeoff.csv")
        write_chart(rows, out / "tradeoff.png")
        print_table(rows)
        return
    with tempfile.TemporaryDirectory() as tmp:
        scores = {n: accuracy(n, Path(tmp) / "acc") for n in args.configs}
        times = speed(args.configs, args.rounds, Path(tmp))
    rows = []
    for n in args.configs:
        preset, overrides = CONFIGS[n]
        rows.append({"config": n, "preset": preset, "overrides": " ".join(overrides), "checked": checked(config_of(n)),
                     **times[n], **scores[n]})
    with open(out / "tradeoff.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    write_chart(rows, out / "tradeoff.png")
    print_table(rows)


if __name__ == "__main__":
    main()
