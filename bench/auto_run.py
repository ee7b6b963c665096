"""The automatic run, end to end, on the bundled scenes: shadow scores against the truth.

For each scene: ``run_and_save`` on ``a.png`` and ``b.png`` with no points (the balanced
preset), then ``pipeline.evaluate.evaluate_run`` against the rendered truth: any-shadow
IoU and shadow-region MAE per view; each truth plane's homography error under the
run's plane that fits it best (the median transfer error in B over its pixels of A,
``evaluate_run``'s ``planes``); the epipole's source and its direction error; the
seconds per stage. A scene whose run fails prints the failure line.

    python bench/auto_run.py [--scenes box_markers hard ...] [--preset balanced] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.api import run_and_save
from pipeline.auto import AutoFailure
from pipeline.config import resolve
from pipeline.evaluate import evaluate_run
from pipeline.scenes import list_scenes, load_scene


def _epipole_error_deg(report: dict, scene) -> float:
    """Direction error at the image centre between the run's e_b (report) and the cameras' truth."""
    e = np.asarray(report["epipole_b"], float) if "epipole_b" in report else None
    if e is None or e.shape != (3,):
        return float("nan")
    truth = np.append(scene.cameras["b"].project(scene.cameras["a"].centre[None])[0], 1.0)
    c = np.array([scene.width / 2, scene.height / 2])
    d1, d2 = e[:2] - c * e[2], truth[:2] - c * truth[2]
    return float(np.degrees(np.arccos(min(1.0, abs(d1 @ d2) / np.linalg.norm(d1) / np.linalg.norm(d2)))))


def score(name: str, preset: str, out_root: Path, assignments: list[str] = ()) -> dict:
    sc = load_scene(name)
    out = out_root / name
    start = time.perf_counter()
    try:
        result = run_and_save(sc.image_a_path, sc.image_b_path, out, config=resolve(preset, assignments=list(assignments)))
    except AutoFailure as exc:
        return {"scene": name, "failed": str(exc), "seconds": time.perf_counter() - start}
    row = {"scene": name, "seconds": time.perf_counter() - start, "stages": result.report.get("timings_s", {}),
           "epipole": result.report["detection"]["epipole"].get("source", "-"),
           "epipole_deg": _epipole_error_deg(result.report, sc)}
    scored = evaluate_run(out, sc)
    views = scored["views"]
    row["plane_px"] = [p.get("median", float("nan")) for p in scored["planes"].values()]
    for v in "ab":
        row[f"iou_{v}"], row[f"mae_{v}"] = views[v]["iou_shadow"], views[v]["mae_shadow"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list_scenes())
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--out", help="keep each scene's run folder under this (default: a temporary folder)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as shadowpair run's (e.g. refine.enabled=false)")
    args = ap.parse_args()
    rows = []
    print("| scene | any-shadow IoU a / b | shadow MAE a / b | planes' H px | epipole (source, error deg) | "
          "s total | s per stage |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            r = score(name, args.preset, Path(args.out or tmp), args.set)
            rows.append(r)
            if "failed" in r:
                print(f"| {name} | failed: {r['failed'][:100]} | | | | {r['seconds']:.1f} | |")
                continue
            stages = ", ".join(f"{k} {v:.2f}" for k, v in r["stages"].items() if v >= 0.05)
            planes = ", ".join(f"{e:.2f}" for e in r["plane_px"])
            print(f"| {name} | {r['iou_a']:.3f} / {r['iou_b']:.3f} | {r['mae_a']:.3f} / {r['mae_b']:.3f} | {planes} | "
                  f"{r['epipole']}, {r['epipole_deg']:.2f} | {r['seconds']:.1f} | {stages} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
