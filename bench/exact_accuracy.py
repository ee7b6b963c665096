"""Accuracy of the exact visibility against 3D truth on physical synthetic scenes.

For each scene kind (one plane, several planes, epipole finite and at infinity,
unequal camera heights, a low wall that shades the floor behind it) and each view: the maximum absolute error per pixel
against the analytic 3D truth, away from shadow edges and within 1 px of them
(reported separately), and the check of that truth against 2048 shadow rays per
pixel on a sample of penumbra pixels. Exact correspondences, so any error is the
method's. Run:

    python bench/exact_accuracy.py [--seeds 3] [--size 320x240]
"""

from __future__ import annotations

import argparse

import numpy as np

from pipeline import synthetic as syn
from shadow.render import view_visibility


def evaluate(kind: str, seed: int, size: tuple[int, int], view: int) -> dict:
    sc = syn.make_scene(kind, seed=seed, size=size)
    geom, corr, lifted = syn.view_inputs(sc, view, np.random.default_rng(seed))
    vis = view_visibility(geom, corr, lifted, (size[1], size[0]), (0.0, 1.0), "exact").visibility
    truth = syn.truth_visibility(sc, view)
    valid = np.isfinite(truth)
    err = np.abs(vis - np.where(valid, truth, 1.0))
    band = syn.shadow_edge_band(truth)
    labels, pts = syn.ray_cast(sc, view)
    rows, cols = np.nonzero(valid & (truth > 0.001) & (truth < 0.999))
    pick = np.random.default_rng(0).choice(len(rows), min(100, len(rows)), replace=False)
    ray_err = 0.0
    for k in range(len(sc.planes)):
        sel = pick[labels[rows[pick], cols[pick]] == k]
        if len(sel):
            dense = syn.sampled_visibility(sc, k, pts[rows[sel], cols[sel]], (0.0, 1.0), 2048)
            ray_err = max(ray_err, float(np.abs(dense - truth[rows[sel], cols[sel]]).max()))
    return {
        "interior": float(err[valid & ~band].max()),
        "edge": float(err[valid & band].max()) if (valid & band).any() else 0.0,
        "labels_differ": int(((vis < 1) & ~valid).sum()),
        "shadow_px": int((truth[valid] < 0.98).sum()),
        "truth_vs_rays": ray_err,
        "epipole_w": float(abs(geom.frame.e_other[2]) / np.linalg.norm(geom.frame.e_other)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--size", default="320x240")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    print(f"{'scene':10s} {'view':4s} {'max err interior':>17s} {'max err edge':>13s} "
          f"{'truth vs 2048 rays':>19s} {'shadow px':>10s}  epipole |w|")
    for kind in syn.SCENE_KINDS + syn.PLANE_OCCLUDER_KINDS:
        for view in (0, 1):
            rows = [evaluate(kind, seed, size, view) for seed in range(args.seeds)]
            print(
                f"{kind:10s} {'ab'[view]:4s} {max(r['interior'] for r in rows):17.1e} {max(r['edge'] for r in rows):13.1e}"
                f" {max(r['truth_vs_rays'] for r in rows):19.1e} {sum(r['shadow_px'] for r in rows):10d}"
                f"  {max(r['epipole_w'] for r in rows):.1e}"
            )


if __name__ == "__main__":
    main()
