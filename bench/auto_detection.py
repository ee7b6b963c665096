"""Where the automatic run stands on the bundled scenes, step by step, against the truth.

For each scene: the planes found (markers, matches) and the base plane's homography
error on the truth plane pixels, the object-mask IoU per view against the rendered
object ids, the epipole's direction error when one is found, the step where the run
stops, and the seconds per stage.

    python bench/auto_detection.py [--scenes box_markers room_corner ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from detectors.silhouettes import pair_objects
from pipeline.config import resolve
from pipeline.detection import AutoFailure, Detection
from pipeline.evaluate import score_homography
from pipeline.objects import base_plane, face_pairs, find_epipole, find_objects, object_regions
from pipeline.planes import find_planes, matched_exposure
from pipeline.scenes import list_scenes, load_scene


def _iou(a, b):
    return float((a & b).sum() / max((a | b).sum(), 1))


def _angle_deg(e, f, centre):
    d1, d2 = e[:2] - centre * e[2], f[:2] - centre * f[2]
    return float(np.degrees(np.arccos(min(1.0, abs(d1 @ d2) / np.linalg.norm(d1) / np.linalg.norm(d2)))))


def evaluate(name: str) -> dict:
    sc = load_scene(name)
    a, b = (np.ascontiguousarray(im[..., ::-1]) for im in sc.load_images())
    cfg, det, row, t = resolve(), Detection(), {"scene": name}, {}
    try:
        s = time.perf_counter()
        planes, layers = find_planes(a, b, cfg, det)
        b = matched_exposure(a, b, planes, det)  # as pipeline.auto does
        t["planes"] = time.perf_counter() - s
        row["planes"] = len(planes)
        s = time.perf_counter()
        la, lb, ev = find_objects(a, b, planes, cfg, det, layers)
        t["objects"] = time.perf_counter() - s
        base = base_plane(la, ev, len(planes))
        mask = sc.truth.plane_id_a == 0
        row["H0_median_px"] = score_homography(planes[base].H_ab, sc.planes[0].homography_ab, mask)["median"]
        row["iou_a"] = _iou(la > 0, sc.truth.object_id_a >= 0)
        row["iou_b"] = _iou(lb > 0, sc.truth.object_id_b >= 0)
        row["paired"] = len(pair_objects(la, lb, planes[base].H_ab))
        s = time.perf_counter()
        pairs = pair_objects(la, lb, planes[base].H_ab)
        regions = object_regions(la, lb, pairs)
        pairings = face_pairs(a, b, regions, planes[base].H_ab, det)
        e_b = find_epipole(a, b, planes, base, (la, lb), regions, pairings, cfg, det)
        t["epipole"] = time.perf_counter() - s
        truth = np.append(sc.cameras["b"].project(sc.cameras["a"].centre[None])[0], 1.0)
        row["epipole_deg"] = _angle_deg(e_b, truth, np.array([a.shape[1] / 2, a.shape[0] / 2]))
        row["stops_at"] = "- (epipole found; bench/auto_run.py scores the shadow)"
    except AutoFailure as exc:
        row["stops_at"] = str(exc)[:90]
    row["seconds"] = {k: round(v, 2) for k, v in t.items()}
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list_scenes())
    args = ap.parse_args()
    print("| scene | planes | H0 median px | object IoU a/b | paired | epipole err deg | stops at | s (planes/objects/epipole) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.scenes:
        r = evaluate(name)
        f = lambda k, fmt="{:.3f}", r=r: fmt.format(r[k]) if k in r else "-"  # noqa: E731
        secs = "/".join(str(v) for v in r["seconds"].values())
        print(f"| {name} | {r.get('planes', '-')} | {f('H0_median_px', '{:.2f}')} | {f('iou_a')}/{f('iou_b')} | "
              f"{r.get('paired', '-')} | {f('epipole_deg', '{:.1f}')} | {r['stops_at']} | {secs} |")


if __name__ == "__main__":
    main()
