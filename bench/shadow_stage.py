"""Benchmark of the shadow stage on an 800x600 pair with a box (8 vertices, 12 edges).

Times, per view and for both views, in one run on the same data:

- region generation: the 30 lights' shadow polygons (closed form; and the paper's
  five-point transfer with edge propagation);
- sampled accumulation: the run's sampled method end to end (regions, exact
  pixel-centre rasterisation into the intensity buffer);
- exact visibility: the analytic interval stage, with and without labelling the
  surfaces of the window the shadow can reach (the whole image's labelling is
  timed too, for reference);
- the naive baseline: one ``cv2.fillPoly`` per light, summed.

Each is the median of repeated runs. It also scores each result against the 3D
truth, so speed and accuracy sit side by side. Run:

    python bench/shadow_stage.py [--repeats 15] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import cv2
import numpy as np

from pipeline import synthetic as syn
from shadow import cross_ratio, render
from shadow.trajectory import propagate_edges, shadow_polygon, tau_from_mu

SIZE = (800, 600)
LIGHTS = 30


def median_ms(fn, repeats: int) -> tuple[float, object]:
    out = fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - start) * 1000)
    return statistics.median(times), out


def view_setup(sc, view):
    return syn.view_inputs(sc, view, np.random.default_rng(0))


def closed_form_regions(geom, lifted, mus):
    """Per light, the shadow polygons of the box's faces on the ground (closed form)."""
    obj = lifted[0]
    tris = obj.points[obj.triangles]
    return [[p for tri in tris if len(p := shadow_polygon(geom.frame, 0, tri, mu)) >= 3] for mu in mus]


def paper_regions(geom, corr, lifted, mus):
    """The paper's region generation: five-point transfer of X', then edge propagation per light."""
    plane, obj_in, obj = corr.planes[0], corr.objects[0], lifted[0]
    pick = cross_ratio.choose_five(plane.points_a)
    pent = cross_ratio.make_pentagon(plane.points_b[pick], plane.points_a[pick])
    far = obj_in.x_a.copy()
    moving = ~obj_in.base
    far[moving] = cross_ratio.transfer_points(pent, obj_in.x_b[moving])
    x = obj_in.x_a
    e = render._trajectory_epipole(x[moving], far[moving])
    seed, c = render._paper_seed(x, far, moving, e)
    edges = render._object_edges(obj)
    out = []
    for mu in mus:
        s = np.r_[x[seed], 1.0] + tau_from_mu(mu, geom.frame.rho) * c * e
        shadows = propagate_edges(x, far, obj_in.base, edges, seed, s[:2] / s[2])
        out.append([shadows[t] for t in obj.triangles])
    return out


def naive_fillpoly(polygons_per_light, shape):
    """Baseline: one cv2.fillPoly per light of the shadow's outline (the convex hull of the
    face shadows: the box is convex), summed. fillPoly's even-odd rule would cancel
    overlapping faces, so the faces are not passed one by one."""
    acc = np.zeros(shape, np.float32)
    mask = np.zeros(shape, np.uint8)
    for polys in polygons_per_light:
        mask[:] = 0
        hull = cv2.convexHull(np.concatenate(polys).astype(np.float32))
        cv2.fillPoly(mask, [np.round(hull * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        acc += mask
    return 1.0 - acc / len(polygons_per_light)


def errors(vis, truth):
    valid = np.isfinite(truth)
    err = np.abs(np.where(valid, vis, 1.0) - np.where(valid, truth, 1.0))[valid]
    return float(err.max()), float(err.mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    sc = syn.make_scene("box", seed=1, size=SIZE)
    shape = (SIZE[1], SIZE[0])
    mus = render.light_samples(0.0, 1.0, LIGHTS)
    rows = {}
    for view in (0, 1):
        geom, corr, lifted = view_setup(sc, view)
        truth = syn.truth_visibility(sc, view)
        view_mus = mus if view == 0 else 1.0 - mus
        r = {}
        reaches = render._reaches(geom.frame, 1, lifted, 0.0, 1.0, shape)
        window = render._union_window(reaches, shape)
        r["labels_full_image"], full = median_ms(
            lambda g=geom, c=corr, lf=lifted: render.surface_labels(g.frame, c, lf, shape), args.repeats
        )
        r["labels_shadow_window"], lm = median_ms(
            lambda g=geom, c=corr, lf=lifted, w=window: render.surface_labels(g.frame, c, lf, shape, w), args.repeats
        )
        labels = full.labels
        r["regions_closed_form"], regions = median_ms(
            lambda g=geom, lf=lifted, m=view_mus: closed_form_regions(g, lf, m), args.repeats
        )
        r["regions_paper"], paper = median_ms(
            lambda g=geom, c=corr, lf=lifted, m=view_mus: paper_regions(g, c, lf, m), args.repeats
        )
        r["sampled_30_view_total"], sampled_result = median_ms(
            lambda g=geom, c=corr, lf=lifted: render.view_visibility(g, c, lf, shape, (0.0, 1.0), "sampled", LIGHTS),
            args.repeats,
        )
        sampled = sampled_result.visibility
        r["naive_fillpoly_30"], naive = median_ms(lambda rg=regions: naive_fillpoly(rg, shape), args.repeats)

        def exact_only(geom=geom, lifted=lifted, lm=lm, reaches=reaches):
            vis = np.ones(shape, np.float32)
            render._exact_plane(geom.frame, 0, lifted, lm, reaches, 0.0, 1.0, vis)
            return vis

        r["exact_given_labels"], exact = median_ms(exact_only, args.repeats)
        r["exact_view_total"], _ = median_ms(
            lambda g=geom, c=corr, lf=lifted: render.view_visibility(g, c, lf, shape, (0.0, 1.0), "exact"), args.repeats
        )
        naive_on_plane = np.where(labels == 0, naive, 1.0)
        r["err_exact"] = errors(exact, truth)
        r["err_sampled_30"] = errors(sampled, truth)
        r["err_naive_30"] = errors(naive_on_plane, truth)
        r["fillpoly_extra_pixels"] = int(((naive_on_plane < 1) & (sampled == 1)).sum())
        rows["ab"[view]] = r
    both = {k: rows["a"][k] + rows["b"][k] for k in rows["a"] if not k.startswith(("err", "fillpoly"))}
    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"numpy {np.__version__}, cv2 {cv2.__version__}")
    print(f"scene: box, {SIZE[0]}x{SIZE[1]} per view, {LIGHTS} lights, median of {args.repeats}")
    print(f"{'stage':28s} {'view a':>9s} {'view b':>9s} {'both':>9s}  (ms)")
    for k, v in both.items():
        print(f"{k:28s} {rows['a'][k]:9.2f} {rows['b'][k]:9.2f} {v:9.2f}")
    print("exact (labels + intervals) / naive 30-light fillPoly, both views: "
          f"{both['exact_view_total'] / both['naive_fillpoly_30']:.2f}")
    for k in ("err_exact", "err_sampled_30", "err_naive_30"):
        print(f"{k:28s} max {rows['a'][k][0]:.2e} / {rows['b'][k][0]:.2e}   mean {rows['a'][k][1]:.2e} / {rows['b'][k][1]:.2e}")
    print(f"fillPoly pixels outside the exact 30-light shadow: {rows['a']['fillpoly_extra_pixels']} / "
          f"{rows['b']['fillpoly_extra_pixels']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"views": rows, "both": both}, fh, indent=2)


if __name__ == "__main__":
    main()
