"""How the automatic run degrades with the photos: blur, JPEG and sensor noise.

Each bundled scene's pair is degraded (both views alike), run with no points given
(``run_auto``, balanced preset) and scored against the rendered truth: any-shadow
IoU and shadow-region MAE per view, or the failure line when the run stops. The
point is where the detection breaks and whether it then says so (a failure or a
warning), rather than drawing a wrong shadow.

    python bench/auto_degradation.py [--scenes box_markers multi_objects] [--json FILE] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.auto import AutoFailure, run_auto  # noqa: E402
from pipeline.config import resolve  # noqa: E402
from pipeline.evaluate import evaluate_run  # noqa: E402
from pipeline.scenes import load_scene  # noqa: E402
from pipeline.stability import degrade  # noqa: E402

LEVELS = {
    "blur_sigma_px": (0.0, 1.0, 2.0, 3.0),
    "jpeg_quality": (95, 75, 50, 25),
    "noise_sigma": (0.0, 4.0, 8.0, 16.0),
}


# This bench's names for pipeline.stability.degrade's kinds.
KINDS = {"blur_sigma_px": "blur", "jpeg_quality": "jpeg", "noise_sigma": "noise"}


def run_one(scene, kind: str, level: float, tmp: Path, assignments: list[str] = ()) -> dict:
    paths = []
    for k, src in enumerate((scene.image_a_path, scene.image_b_path)):
        p = tmp / f"{'ab'[k]}.png"
        cv2.imwrite(str(p), degrade(cv2.imread(str(src)), KINDS[kind], level, seed=k))
        paths.append(p)
    out = tmp / "out"
    row = {"scene": scene.name, "kind": kind, "level": level}
    try:
        result = run_auto(paths[0], paths[1], out, resolve(assignments=list(assignments)))
    except AutoFailure as exc:
        return {**row, "status": "failed", "message": str(exc)}
    views = evaluate_run(out, scene)["views"]
    row.update(status="ok", warnings=len(result.report["warnings"]),
               **{f"{m}_{v}": views[v][f"{m}_shadow"] for v in "ab" for m in ("iou", "mae")})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=["box_markers", "multi_objects"])
    ap.add_argument("--json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as shadowpair run's")
    args = ap.parse_args()
    rows = []
    print("| scene | degradation | level | any-shadow IoU a / b | shadow MAE a / b | warnings / failure |")
    print("|---|---|---|---|---|---|")
    for name in args.scenes:
        scene = load_scene(name)
        for kind, levels in LEVELS.items():
            for level in levels:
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
