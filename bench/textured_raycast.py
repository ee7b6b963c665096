"""The automatic run on textured ray-cast scenes: any-shadow IoU and shadow MAE against the exact truth.

Each scene kind of ``pipeline.synthetic`` (``SCENE_KINDS``, ``CURVED_KINDS``, ``PLANE_OCCLUDER_KINDS``) is built at
640x480 with seed 4 (or each of ``--seeds``: other layouts, cameras and object sizes) and
rendered with ``render_textured`` (texture seed 5, noise 1.5), the style in which the
objects' faces do not pair by colour. The run is ``synthesize`` with the balanced preset,
fully automatic; the truth is ``truth_visibility`` (analytic in 3D), scored by
``pipeline.evaluate.score_visibility`` on the truth's receiving-plane pixels. Each row
gives the model each object got (``report.json``'s ``detection.objects[].model``: ``gamma``,
a polyhedron from its silhouettes and dense gamma; ``corners``; ``layer``; ``sheet``, shaded
by the dense step) and the run's seconds (the truth's time is not counted).

    python bench/textured_raycast.py [--kinds box wall ...] [--seeds 1 2 4] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pipeline.api import synthesize
from pipeline.auto import AutoFailure
from pipeline.config import resolve
from pipeline.evaluate import score_visibility
from pipeline.synthetic import CURVED_KINDS, PLANE_OCCLUDER_KINDS, SCENE_KINDS, make_scene, render_textured, truth_visibility

SIZE = (640, 480)


def score(kind: str, seed: int = 4) -> dict:
    scene = make_scene(kind, seed, size=SIZE)
    a, b = render_textured(scene, 0, seed=5, noise=1.5), render_textured(scene, 1, seed=5, noise=1.5)
    start = time.perf_counter()
    try:
        result = synthesize(a, b, config=resolve("balanced"))
    except AutoFailure as exc:
        return {"kind": kind, "seed": seed, "failed": str(exc), "seconds": time.perf_counter() - start}
    seconds = time.perf_counter() - start
    row = {"kind": kind, "seed": seed, "seconds": seconds,
           "models": [o.get("model", "-") for o in result.report["detection"]["objects"]]}
    for view, name in enumerate("ab"):
        truth = truth_visibility(scene, view)
        s = score_visibility(np.where(np.isfinite(truth), result.visibility[view], 1.0), truth)
        row[f"iou_{name}"], row[f"mae_{name}"] = s["iou_shadow"], s["mae_shadow"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", nargs="+", default=list(SCENE_KINDS + CURVED_KINDS + PLANE_OCCLUDER_KINDS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[4], help="scene seeds (layout, cameras, sizes)")
    ap.add_argument("--json", default=None, help="write the rows here")
    args = ap.parse_args()
    rows = []
    print("| kind | seed | any-shadow IoU a / b | shadow MAE a / b | models | s |")
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        for kind in args.kinds:
            r = score(kind, seed)
            rows.append(r)
            if "failed" in r:
                print(f"| {kind} | {seed} | failed: {r['failed'][:100]} | | | {r['seconds']:.1f} |")
            else:
                print(f"| {kind} | {seed} | {r['iou_a']:.3f} / {r['iou_b']:.3f} | {r['mae_a']:.3f} / {r['mae_b']:.3f} | "
                      f"{', '.join(r['models'])} | {r['seconds']:.1f} |", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
