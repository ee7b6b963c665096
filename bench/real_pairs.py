"""The automatic run on the real photo pairs of data/real, scored where a pair has truth.

Every pair (``pipeline.scenes.list_real_pairs``): ``run_auto`` on ``a.png`` / ``b.png``
(the balanced preset, no points), its status (ok, or the one-line failure) and the shadow
pixels it drew per view. A pair with a ``gt.npz`` (``middlebury2014_playtable_q``: the
Middlebury 2014 PlaytableP quarter-size pair, whose floor visibility was ray-marched in
both views from the GT disparity, see its README.txt) is scored as the motorcycle is
(``bench/middlebury.py``) and the rendered scenes are (``pipeline.evaluate.evaluate_run``):
any-shadow IoU (visibility < 0.98) and shadow-region MAE per view over the truth's floor
pixels, and the floor homography's median transfer error (B px) under the run's plane that
fits it best. The truth's limits (data/README.md): it knows only the surfaces the GT
disparity sees, its floor continues under the occluders, and the photos' own soft shadows
under the table are not in it; the band-shaped shadows of thin legs are 2-12 px wide.
The half-size ``middlebury2014_playtable`` (1362 x 924) is the same photo pair at twice the
size (its 2 x 2 pixel means are the quarter-size images to 1.2 grey levels in 255): its
run's visibility is averaged over 2 x 2 pixels and scored against the quarter-size truth,
its floor homography under ``x_half = 2 x_quarter + 0.5``.

    python bench/real_pairs.py [--pair middlebury2014_playtable_q ...] [--set KEY=VALUE] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline.api import run_and_save
from pipeline.auto import AutoFailure
from pipeline.config import resolve
from pipeline.evaluate import evaluate_run, score_homography, score_visibility
from pipeline.scenes import list_real_pairs, load_real_pair

SCORED = "middlebury2014_playtable_q"
# a pair scored against another pair's truth, the same photos at an integer multiple of its size
TRUTH_OF = {"middlebury2014_playtable": ("middlebury2014_playtable_q", 2)}


def _scaled_scores(out: Path, truth_scene, factor: int) -> dict:
    """``evaluate_run``'s views and planes for a run ``factor`` times the truth's size."""
    h, w = truth_scene.height, truth_scene.width
    report = json.loads((out / "report.json").read_text())
    views = {}
    for v in "ab":
        vis = np.load(out / f"visibility_{v}.npy").astype(np.float32)[: h * factor, : w * factor]
        small = cv2.resize(vis, (w, h), interpolation=cv2.INTER_AREA)  # the mean of each factor x factor block
        views[v] = score_visibility(small, truth_scene.truth.get("vis", v))
    S = np.array([[factor, 0.0, 0.5 * (factor - 1)], [0.0, factor, 0.5 * (factor - 1)], [0.0, 0.0, 1.0]])
    preds = {str(p["id"]): np.linalg.inv(S) @ np.asarray(p["homography_ab"], float) @ S
             for p in report.get("planes", []) if p.get("homography_ab") is not None}
    planes = {}
    for k, pl in enumerate(truth_scene.planes):
        mask = truth_scene.truth.plane_id_a == k
        best = min(((score_homography(H, pl.homography_ab, mask), pid) for pid, H in preds.items()),
                   key=lambda t: t[0]["median"], default=(None, None))
        planes[pl.id] = {**best[0], "found_as": best[1]} if best[0] is not None else {"missing": True}
    return {"views": views, "planes": planes}


def score(name: str, out: Path, assignments: list[str] = (), preset: str = "balanced") -> dict:
    """One pair's run: its status, shadow pixels and (with truth) its scores."""
    sc = load_real_pair(name)
    start = time.perf_counter()
    try:
        run_and_save(sc.image_a_path, sc.image_b_path, out, config=resolve(preset, assignments=list(assignments)))
    except AutoFailure as exc:
        return {"pair": name, "failed": str(exc), "seconds": time.perf_counter() - start}
    seconds = time.perf_counter() - start
    report = json.loads((out / "report.json").read_text())
    row = {"pair": name, "seconds": seconds, "shadow_pixels": {v: report["views"][v]["shadow_pixels"] for v in "ab"},
           "objects": len(report["detection"]["objects"]), "warnings": len(report.get("warnings", []))}
    scored = None
    if sc.truth.vis_a is not None:
        scored = evaluate_run(out, sc)
    elif name in TRUTH_OF:
        truth_name, factor = TRUTH_OF[name]
        scored = _scaled_scores(out, load_real_pair(truth_name), factor)
        row["truth"] = f"{truth_name} (run averaged over {factor}x{factor} px)"
    if scored is not None:
        for v in "ab":
            s = scored["views"][v]
            row[f"iou_{v}"], row[f"mae_{v}"], row[f"n_shadow_{v}"] = s["iou_shadow"], s["mae_shadow"], s["n_shadow"]
        row["floor_median_px"] = {k: p.get("median") for k, p in scored["planes"].items()}
        row["floor_found_as"] = {k: p.get("found_as", k) for k, p in scored["planes"].items() if not p.get("missing")}
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pair", nargs="*", default=[SCORED], help=f"pairs of data/real (default {SCORED}; 'all': every pair)")
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    ap.add_argument("--out", type=Path, default=None, help="keep each pair's run under this (default: a temporary folder)")
    args = ap.parse_args()
    names = list_real_pairs() if args.pair == ["all"] else args.pair
    print("| pair | status | shadow px a / b | any-shadow IoU a / b | shadow MAE a / b | floor H median px | s |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            r = score(name, (args.out or Path(tmp)) / name, args.set, args.preset)
            if "failed" in r:
                print(f"| {name} | failed: {r['failed']} | - | - | - | - | {r['seconds']:.1f} |", flush=True)
                continue
            px = f"{r['shadow_pixels']['a']} / {r['shadow_pixels']['b']}"
            iou = f"{r['iou_a']:.3f} / {r['iou_b']:.3f}" if "iou_a" in r else "-"
            mae = f"{r['mae_a']:.3f} / {r['mae_b']:.3f}" if "mae_a" in r else "-"
            floor = ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} missing"
                              for k, v in r.get("floor_median_px", {}).items()) or "-"
            print(f"| {name} | ok | {px} | {iou} | {mae} | {floor} | {r['seconds']:.1f} |", flush=True)
            print(json.dumps(r, default=float), file=sys.stderr)


if __name__ == "__main__":
    main()
