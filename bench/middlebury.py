"""The automatic run on the Middlebury motorcycle pair (skimage.data), scored against its disparity.

Floor: the run's floor homography (fitted to its floor points in ``points.json``)
against the floor plane of the ground-truth disparity (``pipeline.scenes.load_middlebury``),
median transfer error over the truth floor pixels. The issue asks for <= 1 px.

Shadow: the pair is rectified, so a light at fraction ``mu`` of the baseline from A's
centre sees A's pixel (x, y) of disparity d at column ``x - mu d`` of a virtual view,
and a pixel is lit when no pixel of the same row with a larger disparity lands on the
same column (a z-buffer of the forward-warped disparity). The truth visibility of each
floor pixel of A is the fraction of ``--lights`` values of mu in [0, 1] that see it.
This truth is itself approximate: it knows only the surfaces A sees (an occluder hidden
from A casts nothing) and pixels without disparity are left out; it samples the light,
which the run does not, and its columns are whole pixels (one pixel of parallax).
Scores as ``pipeline.evaluate.score_visibility`` (any-shadow IoU
at 0.98, shadow-region MAE) over A's truth floor pixels.

    python bench/middlebury.py [--set KEY=VALUE ...] [--out DIR] [--lights 64]
    python bench/middlebury.py --outline-sweep 1.5 3 5 8     # speed against accuracy, with a chart
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline.api import run_and_save
from pipeline.auto import AutoFailure
from pipeline.config import resolve
from pipeline.evaluate import score_homography, score_visibility
from pipeline.scenes import load_middlebury
from shadow.homography import fit_homography


def disparity_visibility(disp: np.ndarray, lights: int) -> np.ndarray:
    """(H, W) fraction of lights mu in [0, 1] along the baseline that see each pixel of the left view.

    The z-buffer is widened by the largest disparity, so that a pixel whose ray leaves the
    image's columns is still judged by what lands beside it, not dropped."""
    h, w = disp.shape
    finite = np.isfinite(disp)
    d = np.where(finite, disp, 0.0).astype(np.float64)
    pad = int(np.ceil(d.max(initial=0.0))) + 1
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    seen = np.zeros((h, w))
    for mu in np.linspace(0.0, 1.0, lights):
        col = np.rint(np.arange(w)[None, :] - mu * d).astype(np.int64) + pad
        zbuf = np.full((h, w + pad), -np.inf)
        np.maximum.at(zbuf, (rows[finite], col[finite]), d[finite])
        seen += finite & (d >= zbuf[rows, col] - 0.5)   # half a pixel of disparity: the same surface
    return seen / lights


def run(assignments: list[str], out: Path, lights: int) -> dict:
    sc = load_middlebury()
    floor = sc.truth.plane_id_a == 0
    with tempfile.TemporaryDirectory() as tmp:
        pa, pb = Path(tmp) / "left.png", Path(tmp) / "right.png"
        cv2.imwrite(str(pa), sc.images[0][..., ::-1])
        cv2.imwrite(str(pb), sc.images[1][..., ::-1])
        start = time.perf_counter()
        try:
            result = run_and_save(pa, pb, out, config=resolve("balanced", assignments=assignments))
        except AutoFailure as exc:
            return {"failed": str(exc), "seconds": time.perf_counter() - start}
        seconds = time.perf_counter() - start
    doc = json.loads((out / "points.json").read_text())
    plane = doc["planes"][0]
    ids = sorted(set(plane["points"]["a"]) & set(plane["points"]["b"]))
    xa = np.array([plane["points"]["a"][k] for k in ids], float)
    xb = np.array([plane["points"]["b"][k] for k in ids], float)
    floor_err = score_homography(fit_homography(xa, xb), sc.planes[0].homography_ab, floor)
    truth = np.where(floor & np.isfinite(sc.meta["disparity"]),
                     disparity_visibility(sc.meta["disparity"], lights), np.nan)
    np.save(out / "truth_visibility_a.npy", truth.astype(np.float32))
    scores = score_visibility(np.load(out / "visibility_a.npy"), truth)
    det = result.report["detection"]
    return {"seconds": seconds, "floor_median_px": floor_err["median"], "floor_mean_px": floor_err["mean"],
            "floor_pixels": floor_err["n"], "planes": det["planes"], "layers": det["layers"],
            "epipole": det["epipole"].get("source"), "objects": [o for o in det["objects"] if o.get("vertices", 0) >= 4],
            "warnings": len(result.warnings), **{k: scores[k] for k in ("iou_shadow", "mae_shadow", "n_shadow")}}


def outline_sweep(values: list[float], assignments: list[str], lights: int, chart: Path) -> list[dict]:
    """Speed against accuracy of the layer object's outline tolerance (``detect.layer_outline_px``):
    one run per value, its seconds (whole run, and visibility + stability) and its scores."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for v in values:
            row = run([*assignments, f"detect.layer_outline_px={v}"], Path(tmp) / f"run{v}", lights)
            stages = json.loads((Path(tmp) / f"run{v}" / "report.json").read_text())["timings_s"] if "failed" not in row else {}
            row.update(tol_px=v, shadow_s=sum(stages.get(k, 0.0) for k in ("visibility_a", "visibility_b", "stability")),
                       vertices=max((o["vertices"] for o in row.get("objects", [])), default=0))
            rows.append(row)
            print(f"| {v} | {row['vertices']} | {row['seconds']:.1f} | {row['shadow_s']:.1f} | "
                  f"{row.get('iou_shadow', float('nan')):.3f} | {row.get('mae_shadow', float('nan')):.3f} |", flush=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if "failed" not in r]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot([r["seconds"] for r in ok], [r["iou_shadow"] for r in ok], "o-")
    for r in ok:
        ax.annotate(f"{r['tol_px']:g} px, {r['vertices']} v", (r["seconds"], r["iou_shadow"]), fontsize=8)
    ax.set_xlabel("run seconds (2-core CPU)")
    ax.set_ylabel("any-shadow IoU on the floor (disparity truth)")
    ax.set_title("Middlebury motorcycle: layer outline tolerance")
    fig.tight_layout()
    chart.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(chart, dpi=120)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    ap.add_argument("--out", type=Path, default=None, help="keep the run here (default: a temporary folder)")
    ap.add_argument("--lights", type=int, default=64, help="light positions of the disparity truth")
    ap.add_argument("--outline-sweep", type=float, nargs="*", metavar="PX",
                    help="instead: one run per detect.layer_outline_px value, a table and a chart")
    ap.add_argument("--chart", type=Path, default=Path(__file__).parent / "charts" / "middlebury_outline.png")
    args = ap.parse_args()
    if args.outline_sweep:
        print("| outline tol px | vertices | run s | visibility + stability s | any-shadow IoU | shadow MAE |")
        print("|---|---|---|---|---|---|")
        outline_sweep(args.outline_sweep, args.set, args.lights, args.chart)
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "run"
        print(json.dumps(run(args.set, out, args.lights), indent=1, default=float))


if __name__ == "__main__":
    main()
