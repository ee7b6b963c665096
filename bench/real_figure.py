"""A figure of the automatic run on the real pairs that have a truth: photo A with the run's shadow
beside photo A with the truth's.

The Middlebury motorcycle (``bench/middlebury.py``: its run and its disparity truth, 64
lights) and the Middlebury Playtable at full and quarter size (``bench/real_pairs.py``; the
full-size pair's truth is the quarter-size one's, upscaled 2x). Both shadows are tinted magenta in proportion to the
light they hide; the truth is lit where it knows no floor. Each row's caption gives the
any-shadow IoU of view A.

    python bench/real_figure.py [--out bench/charts/real_pairs.jpg]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2
import middlebury
import numpy as np
import real_pairs

from pipeline.scenes import load_middlebury, load_real_pair

ROW_HEIGHT = 320


# The shadow is tinted this colour (BGR), in proportion to the light it hides: a darkened
# floor that is dark already (Playtable's carpet) shows no shadow at figure size.
TINT = np.array([255.0, 0.0, 255.0])


def _panel(image_rgb: np.ndarray, visibility: np.ndarray, caption: str) -> np.ndarray:
    """Photo A (RGB) with ``visibility`` tinted in, scaled to :data:`ROW_HEIGHT`, captioned; BGR."""
    vis = np.where(np.isfinite(visibility), visibility, 1.0).astype(np.float32)
    alpha = (0.75 * (1.0 - np.clip(vis, 0.0, 1.0)))[..., None]
    tinted = (image_rgb[..., ::-1].astype(np.float32) * (1 - alpha) + TINT * alpha).astype(np.uint8)
    scale = ROW_HEIGHT / tinted.shape[0]
    out = cv2.resize(tinted, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    cv2.rectangle(out, (0, 0), (out.shape[1], 30), (255, 255, 255), -1)
    cv2.putText(out, caption, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _motorcycle(tmp: Path) -> list[np.ndarray]:
    row = middlebury.run([], tmp / "moto", 64)
    image = load_middlebury().images[0]
    if "failed" in row:
        return [_panel(image, np.ones(image.shape[:2]), f"motorcycle: {row['failed'][:60]}")]
    run = np.load(tmp / "moto" / "visibility_a.npy")
    truth = np.load(tmp / "moto" / "truth_visibility_a.npy")
    return [_panel(image, run, f"motorcycle, run (IoU {row['iou_shadow']:.2f})"),
            _panel(image, truth, "motorcycle, disparity truth")]


def _playtable(tmp: Path, name: str, label: str) -> list[np.ndarray]:
    row = real_pairs.score(name, tmp / name)
    sc = load_real_pair(name)
    image = cv2.imread(str(sc.image_a_path))[..., ::-1]
    if "failed" in row:
        return [_panel(image, np.ones(image.shape[:2]), f"{label}: {row['failed'][:60]}")]
    run = np.load(tmp / name / "visibility_a.npy")
    quarter = load_real_pair("middlebury2014_playtable_q").truth.get("vis", "a")
    truth = cv2.resize(quarter, (image.shape[1], image.shape[0]), interpolation=cv2.INTER_NEAREST)
    return [_panel(image, run, f"{label}, run (IoU {row['iou_a']:.2f})"), _panel(image, truth, f"{label}, truth")]


def _montage(rows: list[list[np.ndarray]]) -> np.ndarray:
    width = max(sum(p.shape[1] for p in r) for r in rows)
    out = []
    for r in rows:
        line = np.hstack(r)
        out.append(np.pad(line, ((0, 4), (0, width - line.shape[1]), (0, 0)), constant_values=255))
    return np.vstack(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "charts" / "real_pairs.jpg")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        figure = _montage([_motorcycle(Path(tmp)),
                           _playtable(Path(tmp), "middlebury2014_playtable", "Playtable 1362x924"),
                           _playtable(Path(tmp), "middlebury2014_playtable_q", "Playtable 681x462")])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), figure, [cv2.IMWRITE_JPEG_QUALITY, 85])
    print(f"wrote {args.out} ({figure.shape[1]}x{figure.shape[0]})")


if __name__ == "__main__":
    main()
