"""How the automatic run degrades with the photos: blur, JPEG, sensor noise, and exposure.

Each bundled scene's pair is degraded (both views alike; the exposure kinds change B
only, as a second shot of a phone does: every channel scaled by a gain, or red and blue
moved apart by a white balance), run with no points given
(``run_and_save``, balanced preset) and scored against the rendered truth: any-shadow
IoU and shadow-region MAE per view, or the failure line when the run stops. The
point is where the detection breaks and whether it then says so (a failure or a
warning), rather than drawing a wrong shadow.

    python bench/auto_degradation.py [--scenes box_markers multi_objects] [--kinds gain_b ...] [--json FILE]
                                     [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.api import run_and_save
from pipeline.auto import AutoFailure
from pipeline.config import resolve
from pipeline.evaluate import evaluate_run
from pipeline.scenes import load_scene
from pipeline.stability import degrade as degrade_photo

LEVELS = {
    "blur_sigma_px": (0.0, 1.0, 2.0, 3.0),
    "jpeg_quality": (95, 75, 50, 25),
    "noise_sigma": (0.0, 4.0, 8.0, 16.0),
    "gain_b": (1.0, 1.1, 1.2, 1.3),
    "white_balance_b": (0.0, 0.05, 0.1, 0.15),
}


# This bench's names for the kinds of degrade (pipeline.stability.degrade's, and the two
# exposure kinds below).
KINDS = {"blur_sigma_px": "blur", "jpeg_quality": "jpeg", "noise_sigma": "noise", "gain_b": "gain",
         "white_balance_b": "warm"}
B_ONLY = ("gain", "warm")


def degrade(img, kind: str, level: float, seed: int):
    """A degraded copy of an 8-bit BGR image: ``pipeline.stability.degrade``'s kinds, ``gain``
    (every channel times ``level``) and ``warm`` (blue times 1 - level, red times 1 + level)."""
    if kind not in B_ONLY:
        return degrade_photo(img, kind, level, seed)
    gains = (level, level, level) if kind == "gain" else (1.0 - level, 1.0, 1.0 + level)
    return np.clip(img.astype(np.float64) * np.array(gains), 0, 255).round().astype(np.uint8)


def run_one(scene, kind: str, level: float, tmp: Path, assignments: list[str] = ()) -> dict:
    paths = []
    for k, src in enumerate((scene.image_a_path, scene.image_b_path)):
        p = tmp / f"{'ab'[k]}.png"
        img = cv2.imread(str(src))
        cv2.imwrite(str(p), img if k == 0 and KINDS[kind] in B_ONLY else degrade(img, KINDS[kind], level, seed=k))
        paths.append(p)
    out = tmp / "out"
    row = {"scene": scene.name, "kind": kind, "level": level}
    try:
        result = run_and_save(paths[0], paths[1], out, config=resolve(assignments=list(assignments)))
    except AutoFailure as exc:
        return {**row, "status": "failed", "message": str(exc)}
    views = evaluate_run(out, scene)["views"]
    row.update(status="ok", warnings=len(result.report["warnings"]),
               **{f"{m}_{v}": views[v][f"{m}_shadow"] for v in "ab" for m in ("iou", "mae")})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=["box_markers", "multi_objects"])
    ap.add_argument("--kinds", nargs="+", default=list(LEVELS), choices=list(LEVELS))
    ap.add_argument("--json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as shadowpair run's")
    args = ap.parse_args()
    rows = []
    print("| scene | degradation | level | any-shadow IoU a / b | shadow MAE a / b | warnings / failure |")
    print("|---|---|---|---|---|---|")
    for name in args.scenes:
        scene = load_scene(name)
        for kind in args.kinds:
            for level in LEVELS[kind]:
                with tempfile.TemporaryDirectory() as tmp:
                    r = run_one(scene, kind, level, Path(tmp), args.set)
                rows.append(r)
                if r["status"] == "ok":
                    print(f"| {name} | {kind} | {level:g} | {r['iou_a']:.3f} / {r['iou_b']:.3f} | "
                          f"{r['mae_a']:.3f} / {r['mae_b']:.3f} | {r['warnings']} warnings |", flush=True)
                else:
                    print(f"| {name} | {kind} | {level:g} | - | - | failed: {r['message'][:90]} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
