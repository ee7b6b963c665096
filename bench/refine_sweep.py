"""Stability sweep: closed form, refined closed form, and the paper's five points under noise.

For physical synthetic scenes (``pipeline.synthetic``, 640x480, kinds box and wall,
several seeds) and every combination of

- noise sigma in {0, 0.5, 1, 2, 4} px, added to every detected 2D point (reference
  points and object vertices, both views, independently);
- n_points in {5, 8, 20, 100} reference points per plane,

it scores these methods against the exact 3D truth (``truth_visibility``) over all
receiving-plane pixels of both views and over the shadow region (pixels where the
truth or the prediction is below 0.98):

- ``closed-form``: ``solve_pair`` with the default shadow config (exact visibility)
  and ``refine.enabled = false`` (the pipeline now refines by default);
- ``refined``: the same after ``shadow.refine.refine_correspondences`` (sigma_px =
  the true sigma; 1 px for sigma = 0);
- ``paper``: ``shadow.method = paper``, 30 lights, unrefined;
- ``paper-refined`` (extra): the paper's method on the refined correspondences;
- ``floor`` and ``paper-floor``: refined, and the paper's method, on the same noisy object
  vertices with noise-free plane points. ``floor`` is close to the maximum-likelihood fit
  of the vertices to the exact plane and epipole (the exact plane points are still
  treated as measured): an empirical floor for what the vertices' own noise leaves.

The same reference points are used at every sigma of a (kind, seed, n_points) draw:
the noise-free correspondences are drawn once and the noise is added on top, so the
cells differ only by the noise. A draw that raises ``GeometryError`` is a failure
and counts in the failure rate; nothing is dropped. A paper run that skips a plane
(its five points are near-collinear) is counted as "skipped" (its visibility there
is 1, which is what the user would get).

It also times the refinement on 200-point pairs (median of repeats, one thread).

    OMP_NUM_THREADS=1 python bench/refine_sweep.py [--seeds 5] [--workers 2]

writes ``bench/charts/refine_sweep.csv`` (one row per draw and method),
``bench/charts/refine_sweep_<kind>.png`` and ``bench/charts/refine_timing.json``.
Truth maps are cached under ``--cache`` (default /tmp/shadowpair_refine_sweep).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from pipeline import synthetic as syn
from pipeline.config import apply_overrides, resolve
from pipeline.run import solve_pair
from pipeline.stability import add_noise
from shadow.refine import refine_correspondences
from shadow.scene import Correspondences, GeometryError

ROOT = Path(__file__).resolve().parents[1]
SIZE = (640, 480)
SIGMAS = (0.0, 0.5, 1.0, 2.0, 4.0)
N_POINTS = (5, 8, 20, 100)
KINDS = ("box", "wall")
METHODS = ("closed-form", "refined", "paper", "paper-refined", "floor", "paper-floor")
# "floor" and "paper-floor" get the same noisy object vertices but noise-free plane points: what
# refinement (or the paper's method) reaches when the plane points are exact, so their errors are
# the share of the error that the object vertices' own noise sets (an empirical floor: the
# refinement still treats the exact plane points as measured).
SHADOW_LEVEL = 0.98
CHARTS = ROOT / "bench" / "charts"


def cached_truth(scene: syn.Scene3D, kind: str, seed: int, cache: Path) -> tuple[np.ndarray, np.ndarray]:
    path = cache / f"truth_{kind}_{seed}_{SIZE[0]}x{SIZE[1]}.npz"
    if path.exists():
        data = np.load(path)
        return data["a"], data["b"]
    a, b = (syn.truth_visibility(scene, v) for v in (0, 1))
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, a=a, b=b)
    return a, b


def score(views, truth) -> tuple[float, float]:
    """MAE over valid pixels and over the shadow region, both views pooled."""
    err_all, err_shadow = [], []
    for pred, tru in zip(views, truth):
        valid = np.isfinite(tru)
        p, t = pred[valid].astype(np.float64), tru[valid]
        err = np.abs(p - t)
        err_all.append(err)
        err_shadow.append(err[(t < SHADOW_LEVEL) | (p < SHADOW_LEVEL)])
    all_, shadow = np.concatenate(err_all), np.concatenate(err_shadow)
    return float(all_.mean()), float(shadow.mean()) if shadow.size else 0.0


def run_method(method: str, corr: Correspondences, sigma: float, configs, truth) -> dict:
    shapes = ((SIZE[1], SIZE[0]), (SIZE[1], SIZE[0]))
    start = time.perf_counter()
    row = {"status": "ok", "reason": "", "refine_ms": "", "refine_iters": ""}
    try:
        if method in ("refined", "paper-refined", "floor"):
            res = refine_correspondences(corr, sigma_px=sigma if sigma > 0 else 1.0)
            row["refine_ms"], row["refine_iters"] = round(res.seconds * 1e3, 2), res.iterations
            corr = res.correspondences
        sol = solve_pair(corr, shapes, configs["paper" if method.startswith("paper") else "exact"])
        if sol.refinement is not None:
            raise RuntimeError("the pipeline refined again: check the refine.enabled override")
    except GeometryError as exc:
        row.update(status="failed", reason=str(exc), mae=np.nan, mae_shadow=np.nan)
        return row | {"seconds": time.perf_counter() - start}
    row["mae"], row["mae_shadow"] = score([v.visibility for v in sol.views], truth)
    if method.startswith("paper") and any("paper's method skipped" in w for w in sol.warnings):
        row.update(status="skipped", reason="; ".join(w for w in sol.warnings if "skipped" in w))
    return row | {"seconds": time.perf_counter() - start}


def scene_job(args: tuple[str, int, str]) -> list[dict]:
    kind, seed, cache = args
    # The pipeline refines by default now; every method here gets refinement off, and the
    # refined ones are refined here, with the true sigma.
    raw = {"refine": {"enabled": False}}
    configs = {
        "exact": apply_overrides(resolve(), raw),
        "paper": apply_overrides(resolve(), raw | {"shadow": {"method": "paper", "exact": False, "lights": 30}}),
    }
    scene = syn.make_scene(kind, seed, SIZE)
    truth = cached_truth(scene, kind, seed, Path(cache))
    rows = []
    for n_points in N_POINTS:
        clean = syn.correspondences(scene, np.random.default_rng(1000 * seed + n_points), 0.0, n_points)
        for sigma in SIGMAS:
            noisy = add_noise(clean, np.random.default_rng([seed, n_points, int(sigma * 10)]), sigma)
            vertex_noise_only = Correspondences(clean.planes, noisy.objects)
            for method in METHODS:
                corr = vertex_noise_only if method in ("floor", "paper-floor") else noisy
                row = run_method(method, corr, sigma, configs, truth)
                rows.append({"kind": kind, "seed": seed, "n_points": n_points, "sigma": sigma, "method": method} | row)
    return rows


def time_refinement(repeats: int) -> dict:
    """Median refinement time on 200-point pairs (one thread; see shadow.refine)."""
    cases = {"box: 192 plane points + 8 vertices": ("box", 192), "wall: 2 x 96 plane points + 8 vertices": ("wall", 96)}
    out = {}
    for label, (kind, n) in cases.items():
        times, iters, points = [], [], 0
        for seed in range(3):
            scene = syn.make_scene(kind, seed, SIZE)
            clean = syn.correspondences(scene, np.random.default_rng(seed), 0.0, n)
            corr = add_noise(clean, np.random.default_rng(seed + 1), 1.0)
            points = sum(len(p.point_ids) for p in corr.planes) + sum(len(o.vertex_ids) for o in corr.objects)
            refine_correspondences(corr)  # warm-up
            for _ in range(repeats):
                res = refine_correspondences(corr)
                times.append(res.seconds)
                iters.append(res.iterations)
        out[label] = {"points": points, "median_ms": 1e3 * statistics.median(times), "min_ms": 1e3 * min(times),
                      "max_ms": 1e3 * max(times), "median_iterations": statistics.median(iters), "runs": len(times)}
    return out


def aggregate(rows: list[dict]) -> list[dict]:
    cells = {}
    for r in rows:
        for kind in (r["kind"], "all"):
            cells.setdefault((kind, r["n_points"], r["sigma"], r["method"]), []).append(r)
    out = []
    for (kind, n, sigma, method), rs in sorted(
        cells.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2], METHODS.index(kv[0][3]))
    ):
        ok = [r for r in rs if r["status"] != "failed"]
        out.append({
            "kind": kind, "n_points": n, "sigma": sigma, "method": method, "draws": len(rs),
            "failure_rate": 1 - len(ok) / len(rs),
            "skipped": sum(r["status"] == "skipped" for r in rs),
            "mae": float(np.mean([r["mae"] for r in ok])) if ok else np.nan,
            "mae_shadow": float(np.mean([r["mae_shadow"] for r in ok])) if ok else np.nan,
            "mae_median": float(np.median([r["mae"] for r in ok])) if ok else np.nan,
            "mae_shadow_median": float(np.median([r["mae_shadow"] for r in ok])) if ok else np.nan,
            "median_s": float(np.median([r["seconds"] for r in rs])),
        })
    return out


def markdown_tables(agg: list[dict], kind: str, stat: str = "mean") -> str:
    lines = []
    suffix = "" if stat == "mean" else "_median"
    for metric, title in ((f"mae{suffix}", "MAE over all plane pixels"), (f"mae_shadow{suffix}", "MAE over the shadow region")):
        lines += [f"**{kind}: {title}, {stat} over draws** (x 1e-3; failure rate in brackets where > 0; "
                  "`sN` = the paper skipped a plane in N draws)", ""]
        head = "| n_points | method | " + " | ".join(f"sigma {s:g}" for s in SIGMAS) + " |"
        lines += [head, "|" + "---|" * (2 + len(SIGMAS))]
        for n in N_POINTS:
            for method in METHODS:
                cells = []
                for s in SIGMAS:
                    c = next(a for a in agg if (a["kind"], a["n_points"], a["sigma"], a["method"]) == (kind, n, s, method))
                    txt = "fail" if np.isnan(c[metric]) else f"{1e3 * c[metric]:.2f}"
                    if c["failure_rate"] > 0:
                        txt += f" [{100 * c['failure_rate']:.0f}%]"
                    if c["skipped"]:
                        txt += f" s{c['skipped']}"
                    cells.append(txt)
                lines.append(f"| {n} | {method} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def comparison_table(agg: list[dict], kinds, metric: str = "mae_shadow") -> str:
    """Ratios of mean MAE: how many times worse than refined each method is, and refined against its floor."""
    title = "MAE over the shadow region" if metric == "mae_shadow" else "MAE over all plane pixels"
    lines = [f"**{title} relative to refined** (closed-form / refined, paper / refined, refined / floor; "
             "> 1 in the first two means refined is better; the third is how far refined is above the vertex-noise floor)", ""]
    lines += ["| kind | n_points | " + " | ".join(f"sigma {s:g}" for s in SIGMAS if s > 0) + " |",
              "|" + "---|" * (2 + len(SIGMAS) - 1)]
    get = {(a["kind"], a["n_points"], a["sigma"], a["method"]): a for a in agg}
    for kind in (*kinds, "all"):
        for n in N_POINTS:
            cells = []
            for s in (s for s in SIGMAS if s > 0):
                ref = get[(kind, n, s, "refined")][metric]
                cf, pa, fl = (get[(kind, n, s, m)][metric] for m in ("closed-form", "paper", "floor"))
                cells.append(f"{cf / ref:.2f} / {pa / ref:.2f} / {ref / fl:.2f}")
            lines.append(f"| {kind} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_rows(path: Path) -> list[dict]:
    rows = []
    with open(path) as f:
        for r in csv.DictReader(f):
            r["seed"], r["n_points"], r["sigma"] = int(r["seed"]), int(r["n_points"]), float(r["sigma"])
            for key in ("mae", "mae_shadow", "seconds"):
                r[key] = float(r[key]) if r[key] not in ("", "nan") else np.nan
            rows.append(r)
    return rows


def charts(agg: list[dict], kinds) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for kind in (*kinds, "all"):
        fig, axes = plt.subplots(2, len(METHODS), figsize=(4.3 * len(METHODS), 7), sharey="row")
        for col, method in enumerate(METHODS):
            for row, (metric, label) in enumerate((("mae", "MAE, all plane pixels"), ("mae_shadow", "MAE, shadow region"))):
                ax = axes[row, col]
                for i, n in enumerate(N_POINTS):
                    cs = [a for a in agg if (a["kind"], a["n_points"], a["method"]) == (kind, n, method) and a["sigma"] > 0]
                    x = [c["sigma"] for c in cs]
                    ax.plot(x, [c[metric] for c in cs], marker="o", color=f"C{i}", label=f"n_points={n} (mean)")
                    ax.plot(x, [c[metric + "_median"] for c in cs], ls="--", color=f"C{i}", alpha=0.7,
                            label=f"n_points={n} (median)")
                ax.set_yscale("log")
                ax.grid(True, which="both", alpha=0.3)
                if row == 0:
                    ax.set_title(method)
                if row == 1:
                    ax.set_xlabel("noise sigma (px)")
                if col == 0:
                    ax.set_ylabel(label)
        axes[0, 0].legend(fontsize=8)
        fig.suptitle(f"visibility error vs noise sigma > 0, scenes: {kind} "
                     "(640x480; solid mean, dashed median over draws; failures excluded)")
        fig.tight_layout()
        path = CHARTS / f"refine_sweep_{kind}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=7, help="timing repeats per pair")
    ap.add_argument("--cache", default="/tmp/shadowpair_refine_sweep")
    ap.add_argument("--kinds", nargs="+", default=list(KINDS))
    ap.add_argument("--from-csv", type=Path, help="re-aggregate and re-chart an earlier sweep's CSV, without re-running it")
    ap.add_argument("--no-timing", action="store_true")
    args = ap.parse_args()
    CHARTS.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if args.from_csv:
        rows = read_rows(args.from_csv)
        args.kinds = sorted({r["kind"] for r in rows}, key=list(KINDS).index)
    else:
        jobs = [(k, s, args.cache) for k in args.kinds for s in range(args.seeds)]
        with Pool(args.workers) as pool:
            rows = [r for rs in pool.imap_unordered(scene_job, jobs) for r in rs]
        rows.sort(key=lambda r: (r["kind"], r["seed"], r["n_points"], r["sigma"], METHODS.index(r["method"])))
        with open(CHARTS / "refine_sweep.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    sweep_s = time.perf_counter() - start
    agg = aggregate(rows)
    tables = "\n".join(markdown_tables(agg, k) for k in (*args.kinds, "all"))
    tables += "\n" + markdown_tables(agg, "all", "median")
    tables += "".join("\n" + comparison_table(agg, args.kinds, m) for m in ("mae", "mae_shadow"))
    (CHARTS / "refine_sweep_tables.md").write_text(tables)
    charts(agg, args.kinds)
    print(tables)
    if not args.no_timing:
        meta = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
                "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.platform()}",
                "python": platform.python_version(), "sweep_seconds": None if args.from_csv else round(sweep_s, 1),
                "workers": args.workers, "seeds": args.seeds, "kinds": args.kinds,
                "omp_num_threads": os.environ.get("OMP_NUM_THREADS", "unset"), "timing": time_refinement(args.repeats)}
        (CHARTS / "refine_timing.json").write_text(json.dumps(meta, indent=2))
        print(json.dumps(meta, indent=2))


if __name__ == "__main__":
    main()
