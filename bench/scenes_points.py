"""Score ``shadowpair run --points`` on every bundled scene against its rendered truth.

For each scene: the run with the scene's oracle correspondences (exact visibility,
the height ratio estimated from the cameras' intrinsics), the same with the default height ratio 1 (to show
what an unknown rho costs), the paper's method with 30 lights, and the hard
shadow of a point light at C_B (the baseline that shows what a linear light adds).
Run:

    python bench/scenes_points.py [--out bench/out/scenes]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pipeline.api import run_and_save
from pipeline.config import apply_overrides, resolve
from pipeline.evaluate import evaluate_run
from pipeline.scenes import list_scenes, load_scene

# rho comes from the cameras' intrinsics (as the demo does), except in the "rho = 1" row.
VARIANTS = {
    "exact": {},
    "exact, rho = 1": {"shadow": {"height_ratio": 1.0}},
    "paper, 30 lights": {"shadow": {"method": "paper", "exact": False, "lights": 30}},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench/out/scenes")
    args = parser.parse_args()
    print("| scene | method | view | MAE | MAE shadow | IoU umbra | IoU shadow | H err px (max) | time s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in list_scenes():
        scene = load_scene(name)
        baseline_printed = False
        for label, overrides in VARIANTS.items():
            config = apply_overrides(resolve(), overrides)
            out = Path(args.out) / name / label.replace(" ", "").replace(",", "_").replace("=", "")
            start = time.perf_counter()
            intrinsics = {v: scene.cameras[v].K for v in "ab"}
            run_and_save(scene.image_a_path, scene.image_b_path, out, scene.points_path, config, intrinsics)
            seconds = time.perf_counter() - start
            result = evaluate_run(out, scene)
            h_err = max(p["max"] for p in result["planes"].values()) if result.get("planes") else float("nan")
            for view in ("a", "b"):
                s = result["views"][view]
                print(
                    f"| {name} | {label} | {view} | {s['mae']:.4f} | {s['mae_shadow']:.4f} | {s['iou_umbra']:.3f} "
                    f"| {s['iou_shadow']:.3f} | {h_err:.3f} | {seconds:.2f} |"
                )
            if not baseline_printed and "baseline_point_b" in result:
                for view in ("a", "b"):
                    s = result["baseline_point_b"][view]
                    print(
                        f"| {name} | point light at C_B | {view} | {s['mae']:.4f} | {s['mae_shadow']:.4f} "
                        f"| {s['iou_umbra']:.3f} | {s['iou_shadow']:.3f} | | |"
                    )
                baseline_printed = True


if __name__ == "__main__":
    main()
