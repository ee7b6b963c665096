"""The README's picture: the bundled demo pair and the automatic run's shadow in view A.

    python bench/readme_figure.py [--scene box_markers] [--out docs/demo.jpg]

Three panels side by side, each 320 px wide: photo A, photo B, and photo A with the
shadow of the linear light from camera A's centre to camera B's, everything detected.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from pipeline import synthesize
from pipeline.scenes import load_scene

PANEL_WIDTH = 320


def _panel(image: np.ndarray, label: str) -> np.ndarray:
    h, w = image.shape[:2]
    out = cv2.resize(image, (PANEL_WIDTH, round(h * PANEL_WIDTH / w)), interpolation=cv2.INTER_AREA)
    cv2.putText(out, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="box_markers")
    ap.add_argument("--out", type=Path, default=Path("docs/demo.jpg"))
    args = ap.parse_args()
    scene = load_scene(args.scene)
    result = synthesize(scene.image_a_path, scene.image_b_path)
    a, b = cv2.imread(str(scene.image_a_path)), cv2.imread(str(scene.image_b_path))
    strip = np.hstack([_panel(a, "photo A"), _panel(b, "photo B"), _panel(result.shadowed[0], "A with the shadow")])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), strip, (cv2.IMWRITE_JPEG_QUALITY, 85))
    print(f"wrote {args.out} ({strip.shape[1]}x{strip.shape[0]})")


if __name__ == "__main__":
    main()
