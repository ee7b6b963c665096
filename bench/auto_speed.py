"""Speed of the automatic run on an 800x600 pair, against SIFT + matching + MAGSAC alone.

The bundled ``box_markers`` pair is resized to 800x600 (``cv2.INTER_CUBIC``) and
written to a temporary folder. In one process, alternating so that load drifts hit
both alike, it times (median of ``--repeats``):

- ``baseline``: OpenCV SIFT detect on both images, ratio-test matching
  (``detectors.registry.detect_and_match``) and ``cv2.findHomography`` with
  ``cv2.USAC_MAGSAC``: what any plane-based tool pays at least;
- ``run_and_save``: the whole automatic run with the given preset, outputs written, and its
  process CPU time (all threads), which the machine's load moves less than the wall time.

Then the cold CLI time: ``shadowpair run A B --out DIR`` in a fresh interpreter
(imports included), median of three.

    python bench/auto_speed.py [--preset balanced] [--repeats 5] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from detectors.features import FeatureOptions
from detectors.registry import detect_and_match
from pipeline.api import run_and_save
from pipeline.config import resolve
from pipeline.scenes import load_scene

# OpenCV's own SIFT defaults (its contrast threshold 0.04, not the run's 0.01), 4000 keypoints
BASELINE_FEATURES = FeatureOptions(max_keypoints=4000, contrast_threshold=0.04)


def baseline(img_a: np.ndarray, img_b: np.ndarray) -> int:
    _, _, m = detect_and_match(img_a, img_b, "opencv_sift", BASELINE_FEATURES)
    H, inliers = cv2.findHomography(m.xy_a, m.xy_b, cv2.USAC_MAGSAC, 2.0)
    return int(inliers.sum()) if inliers is not None else 0


def write_pair(folder: Path) -> list[Path]:
    """The bundled box_markers pair resized to 800x600 (``cv2.INTER_CUBIC``), written into ``folder``."""
    sc = load_scene("box_markers")
    paths = []
    for name, src in zip("ab", (sc.image_a_path, sc.image_b_path)):
        p = folder / f"{name}.png"
        cv2.imwrite(str(p), cv2.resize(cv2.imread(str(src)), (800, 600), interpolation=cv2.INTER_CUBIC))
        paths.append(p)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for the run (the baseline keeps OpenCV's defaults)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = write_pair(tmp)
        imgs = [cv2.imread(str(p)) for p in paths]
        config = resolve(args.preset, assignments=args.set)
        run_and_save(paths[0], paths[1], tmp / "warm", config=config)  # imports, caches
        base_t, auto_t, auto_cpu, stages = [], [], [], []
        for k in range(args.repeats):
            t = time.perf_counter()
            baseline(*imgs)
            base_t.append(time.perf_counter() - t)
            t, c = time.perf_counter(), time.process_time()
            result = run_and_save(paths[0], paths[1], tmp / f"out{k}", config=config)
            auto_t.append(time.perf_counter() - t)
            auto_cpu.append(time.process_time() - c)
            stages.append(result.report["timings_s"])
        cold = []
        for k in range(3):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(paths[0]), str(paths[1]), "--out",
                            str(tmp / f"cold{k}"), "--preset", args.preset, *[f"--set={a}" for a in args.set]],
                           check=True, capture_output=True,
                           cwd=Path(__file__).resolve().parents[1])
            cold.append(time.perf_counter() - t)
    b, a = statistics.median(base_t), statistics.median(auto_t)
    print(f"800x600 box_markers, preset {args.preset}, median of {args.repeats}")
    print(f"baseline SIFT + match + MAGSAC: {b:.3f} s")
    print(f"run_and_save in-process:       {a:.3f} s  ({a / b:.1f}x the baseline)")
    print(f"run CPU time (all threads): {statistics.median(auto_cpu):.3f} s per run")
    keys = stages[0].keys()
    print("stages (median s): " + ", ".join(f"{k} {statistics.median(s[k] for s in stages):.3f}" for k in keys))
    print(f"cold CLI (python -m pipeline.cli run ...): {statistics.median(cold):.2f} s (median of 3)")


if __name__ == "__main__":
    main()
