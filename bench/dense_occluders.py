"""Dense occluders: cost against error of :mod:`shadow.dense`'s models on polyhedral scenes.

Each scene (``pipeline.synthetic.make_scene``: box, two_boxes, unequal, wall, slab, a few
seeds, 320x240) has an exact answer: the core run on the scene's exact polyhedral
correspondences (``view_inputs``), which equals the 3D truth to float precision
(tests/shadow/test_visibility.py). Its dense samples are what a perfect dense detector would
give: every pixel whose ray hits an object, with its gamma in the view's frame
(``surface_gamma``), all objects of the scene as one object (a detector's one blob; on
two_boxes and slab it is not convex). A receiving plane that is an object's face (the slab's
top) belongs to the object too: its pixels join the samples, labelled with their plane.

Models (:data:`MODELS`): ``convex``; ``tiles 8/16/32``, parts from tiles of that size, split
where not convex but not merged; ``parts``, split and merged from 64 px tiles (the default);
``mesh`` (steps 4 and 8 only: at 1 and 2 px it takes 15-30 s a scene); ``auto``, the model
:func:`shadow.dense.choose_model` picks. Per model and subsampling step (1, 2, 4, 8 px):

- **build ms**: :func:`shadow.dense.dense_objects` from the two maps;
- **visibility ms**: ``lift_objects`` and the exact ``view_visibility`` of both views
  (``time.perf_counter``, median of ``--repeats``);
- **error** against the exact polyhedral model's visibility over its receiving-plane pixels
  (both views together): MAE, MAE over the shadow region (either map below 0.98) and
  any-shadow IoU (visibility < 0.98).

Prints a markdown table (means over the scenes per model and step, with the worst scene's
IoU), one of IoU and visibility time per kind, and writes ``dense_occluders.png`` (time
against IoU, per model, convex and non-convex scenes apart) under ``--out``; ``--csv FILE``
also writes one row per scene, model and step. ``--detector`` adds ``convex``, ``parts`` and
``auto`` at step 1 on the maps a real matcher gives (``detectors.parallax`` on
``render_textured`` views, on the object pixels it measured), against the same exact model.

    python bench/dense_occluders.py [--quick] [--detector] [--repeats 3] [--kinds box slab] [--out bench/charts]
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import statistics
import time
from dataclasses import dataclass, replace
from datetime import date
from pathlib import Path

import numpy as np

from pipeline import synthetic as syn
from shadow.dense import GammaSamples, choose_model, dense_objects, gamma_samples
from shadow.render import OBJECT, view_visibility
from shadow.scene import Correspondences, SceneObject, ViewGeometry, lift_objects

KINDS = ("box", "two_boxes", "unequal", "wall", "slab")
CONVEX_KINDS = ("box", "rectified", "unequal", "wall")  # one convex object: the hull is exact
SEEDS = (0, 1, 2)
SIZE = (320, 240)
STEPS = (1, 2, 4, 8)
# label: (model, starting tile px, merge); "auto" is resolved per scene by choose_model.
MODELS: dict[str, tuple[str, float, bool]] = {
    "convex": ("convex", 64, True), "tiles 8": ("parts", 8, False), "tiles 16": ("parts", 16, False),
    "tiles 32": ("parts", 32, False), "parts": ("parts", 64, True), "mesh": ("mesh", 64, True), "auto": ("auto", 64, True),
}
# The mesh's triangles take the core's per-triangle path: 15-30 s a scene at steps 1 and 2.
MESH_STEPS = (4, 8)
SHADOW = 0.98
CHARTS = Path(__file__).resolve().parent / "charts"


@dataclass(frozen=True)
class Setup:
    """One scene's exact answer and its dense samples.

    Attributes:
        name: ``kind/seed``.
        geoms: both views' geometry (view_inputs); corr: view A's correspondences.
        shapes: (H, W) of each view.
        exact: both views' visibility of the exact polyhedral model.
        planes: both views' receiving-plane pixels (the ray caster's labels).
        maps: both views' gamma maps of the scene's object pixels and of the pixels of planes
            that are an object's face (labelled with their plane).
    """

    name: str
    geoms: tuple[ViewGeometry, ViewGeometry]
    corr: Correspondences
    shapes: tuple[tuple[int, int], tuple[int, int]]
    exact: tuple[np.ndarray, np.ndarray]
    planes: tuple[np.ndarray, np.ndarray]
    maps: tuple[GammaSamples, GammaSamples]

    @property
    def frames(self):
        return self.geoms[0].frame, self.geoms[1].frame


def occluding_planes(scene: syn.Scene3D) -> list[int]:
    """The receiving planes whose extent is a face of an object (every corner an object's vertex)."""
    def is_face(poly, obj):
        return all(np.linalg.norm(obj.vertices - corner, axis=1).min() < 1e-9 for corner in poly)

    return [k for k, plane in enumerate(scene.planes) if k > 0 and any(is_face(plane.polygon, o) for o in scene.objects)]


def scene_setup(kind: str, seed: int, size: tuple[int, int] = SIZE) -> Setup:
    """A scene's geometry from its exact correspondences (view_inputs), the exact model's
    visibility and the true gamma maps (surface_gamma), both views."""
    sc = syn.make_scene(kind, seed=seed, size=size)
    face_planes = occluding_planes(sc)
    shape = (size[1], size[0])
    geoms, exact, planes, maps, corr = [], [], [], [], None
    for view in (0, 1):
        geom, c, lifted = syn.view_inputs(sc, view, np.random.default_rng(seed))
        corr = c if view == 0 else corr
        exact.append(view_visibility(geom, c, lifted, shape, (0.0, 1.0)).visibility)
        labels, gamma = syn.surface_gamma(sc, view, geom)
        planes.append(labels >= 0)
        on_face = np.isin(labels, face_planes)
        maps.append(gamma_samples(gamma, (labels == OBJECT) | on_face, np.where(on_face, labels, -1)))
        geoms.append(geom)
    return Setup(f"{kind}/{seed}", tuple(geoms), corr, (shape, shape), tuple(exact), tuple(planes), tuple(maps))


def detector_setup(setup: Setup, min_confidence: float = 0.5) -> Setup:
    """The scene with the samples a real matcher gives instead of the true ones: the gamma
    maps of ``detectors.parallax`` on textured renders (``render_textured``), on the ray
    caster's object (and face) pixels that it measured with at least ``min_confidence``."""
    from detectors.parallax import gamma_map as measure_gamma

    kind, seed = setup.name.split("/")
    sc = syn.make_scene(kind, seed=int(seed), size=(setup.shapes[0][1], setup.shapes[0][0]))
    face_planes = occluding_planes(sc)
    images = [syn.render_textured(sc, view, seed=int(seed)) for view in (0, 1)]
    maps = []
    for view in (0, 1):
        frame = setup.geoms[view].frame
        found = measure_gamma(images[view], images[1 - view], frame.H, frame.e_other)
        if not found:
            raise RuntimeError(f"{setup.name}: the dense detector failed in view {'ab'[view]}: {found.reason}")
        labels, _ = syn.surface_gamma(sc, view, setup.geoms[view])
        on_face = np.isin(labels, face_planes)
        with np.errstate(invalid="ignore"):
            measured = np.isfinite(found.gamma) & (found.confidence >= min_confidence)
        maps.append(gamma_samples(found.gamma.astype(np.float64), ((labels == OBJECT) | on_face) & measured,
                                  np.where(on_face, labels, -1)))
    return replace(setup, maps=tuple(maps))


def shade(geoms, corr: Correspondences, objects: tuple[SceneObject, ...], shapes) -> tuple[np.ndarray, np.ndarray]:
    """Both views' exact visibility of the full light with ``objects`` for the scene's objects."""
    dense = replace(corr, objects=tuple(objects))
    out = []
    for view, c in enumerate((dense, dense.swapped())):
        lifted, _ = lift_objects(geoms[view], c)
        out.append(view_visibility(geoms[view], c, lifted, shapes[view], (0.0, 1.0)).visibility)
    return out[0], out[1]


def score(pred, exact, planes) -> dict:
    """Errors against the exact visibility over both views' receiving-plane pixels."""
    p = np.concatenate([v[m] for v, m in zip(pred, planes)]).astype(np.float64)
    t = np.concatenate([v[m] for v, m in zip(exact, planes)]).astype(np.float64)
    err = np.abs(p - t)
    shadow = (p < SHADOW) | (t < SHADOW)
    union = np.count_nonzero(shadow)
    return {"mae": float(err.mean()), "mae_shadow": float(err[shadow].mean()) if union else 0.0,
            "iou": float(np.count_nonzero((p < SHADOW) & (t < SHADOW)) / union) if union else 1.0}


def build(setup: Setup, label: str, step: int) -> tuple[tuple[SceneObject, ...], str]:
    """The label's objects for a scene, and the model used."""
    model, tile, merge = MODELS[label]
    if model == "auto":
        model = choose_model(setup.frames, *setup.maps)[0]
    return dense_objects(setup.frames, *setup.maps, model=model, step=step, tile_px=tile, merge=merge, ident="dense"), model


def measure(setup: Setup, label: str, step: int, repeats: int) -> dict:
    start = time.perf_counter()
    objects, model = build(setup, label, step)
    build_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        pred = shade(setup.geoms, setup.corr, objects, setup.shapes)
        times.append(time.perf_counter() - start)
    return {"scene": setup.name, "kind": setup.name.split("/")[0], "model": label, "used": model, "step": step,
            "objects": len(objects), "vertices": sum(len(o.vertex_ids) for o in objects),
            "build_s": build_s, "vis_s": statistics.median(times), **score(pred, setup.exact, setup.planes)}


def exact_seconds(setup: Setup, repeats: int) -> float:
    """Median seconds of the exact polyhedral model's visibility (both views, lift included)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        shade(setup.geoms, setup.corr, setup.corr.objects, setup.shapes)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def summary(rows: list[dict], keys=("model", "step")) -> list[dict]:
    """Means of the measures over the rows of each group."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, rs in groups.items():
        row = dict(zip(keys, key))
        for m in ("objects", "vertices", "build_s", "vis_s", "mae", "mae_shadow", "iou"):
            row[m] = float(np.mean([r[m] for r in rs]))
        row["worst_iou"] = min(r["iou"] for r in rs)
        out.append(row)
    return out


def table(rows: list[dict]) -> str:
    lines = ["| model | step px | objects | vertices | build ms | visibility ms | MAE | shadow MAE | IoU | worst IoU |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['step']} | {r['objects']:.0f} | {r['vertices']:.0f} | {r['build_s'] * 1e3:.0f} | "
                     f"{r['vis_s'] * 1e3:.0f} | {r['mae']:.4f} | {r['mae_shadow']:.3f} | {r['iou']:.3f} | {r['worst_iou']:.3f} |")
    return "\n".join(lines)


def kind_table(rows: list[dict]) -> str:
    """IoU per kind (columns) and model/step (rows)."""
    kinds = sorted({r["kind"] for r in rows}, key=lambda k: KINDS.index(k) if k in KINDS else len(KINDS))
    per = {(r["model"], r["step"], r["kind"]): r for r in summary(rows, ("model", "step", "kind"))}
    lines = ["| model | step px | " + " | ".join(f"{k} IoU / ms" for k in kinds) + " |",
             "|---|---|" + "---|" * len(kinds)]
    for model, step in dict.fromkeys((r["model"], r["step"]) for r in rows):
        cells = [f"{per[model, step, k]['iou']:.3f} / {per[model, step, k]['vis_s'] * 1e3:.0f}" for k in kinds]
        lines.append(f"| {model} | {step} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def chart(rows: list[dict], exact_ms: dict[str, float], path: Path) -> None:
    """Visibility time (log) against any-shadow IoU, one line per model through its steps, for
    the convex scenes and for the others; ``exact_ms``: the exact model's time per kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [("convex scenes (" + ", ".join(k for k in CONVEX_KINDS if k in exact_ms) + ")", CONVEX_KINDS),
              ("non-convex scenes (" + ", ".join(k for k in exact_ms if k not in CONVEX_KINDS) + ")", None)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, (title, kinds) in zip(axes, groups):
        picked = [r for r in rows if (r["kind"] in kinds if kinds else r["kind"] not in CONVEX_KINDS)]
        if not picked:
            ax.set_visible(False)
            continue
        agg = summary(picked)
        for model in dict.fromkeys(r["model"] for r in agg):
            rs = sorted((r for r in agg if r["model"] == model), key=lambda r: r["step"])
            line, = ax.plot([r["vis_s"] * 1e3 for r in rs], [r["iou"] for r in rs], "o-", label=model)
            for r in rs:
                ax.annotate(f"{r['step']}", (r["vis_s"] * 1e3, r["iou"]), fontsize=7, color=line.get_color(),
                            xytext=(3, 3), textcoords="offset points")
        ax.axvline(np.mean([exact_ms[r["kind"]] for r in picked]), color="grey", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("visibility ms, both views (labels: subsampling step px)")
        ax.set_ylabel("any-shadow IoU against the exact model")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Dense occluders from true gamma maps (means over scenes; dotted: the exact polyhedral model's time)",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_csv(rows: list[dict], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, steps 2 and 8, no 8 px tiles, one repeat")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per model and step (median)")
    ap.add_argument("--kinds", nargs="*", default=list(KINDS))
    ap.add_argument("--out", type=Path, default=CHARTS, help="folder of the chart")
    ap.add_argument("--csv", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--detector", action="store_true",
                    help="also convex, parts and auto at step 1 on the dense detector's maps of textured renders")
    args = ap.parse_args()
    seeds, steps, labels, repeats = SEEDS, STEPS, list(MODELS), args.repeats
    if args.quick:
        seeds, steps, labels, repeats = SEEDS[:1], (2, 8), [m for m in MODELS if m != "tiles 8"], 1
    rows, exact, detected = [], {}, []
    for kind in args.kinds:
        times = []
        for seed in seeds:
            setup = scene_setup(kind, seed)
            times.append(exact_seconds(setup, repeats))
            print(f"{setup.name}: auto picks {' - '.join(choose_model(setup.frames, *setup.maps))}", flush=True)
            for label in labels:
                for step in steps:
                    if label != "mesh" or step in MESH_STEPS:
                        rows.append(measure(setup, label, step, repeats))
            if args.detector:
                found = detector_setup(setup)
                detected += [measure(found, label, 1, repeats) for label in ("convex", "parts", "auto")]
        exact[kind] = float(np.mean(times)) * 1e3
    print(f"\n{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{date.today().isoformat()}; {len(args.kinds)} kinds x {len(seeds)} seeds at {SIZE[0]}x{SIZE[1]}\n")
    print("Exact polyhedral model, ms (both views, lift included): "
          + ", ".join(f"{k} {v:.0f}" for k, v in exact.items()) + "\n")
    print(table(summary(rows)))
    print()
    print(kind_table(rows))
    if detected:
        print("\nOn the dense detector's maps (detectors.parallax, textured renders), against the same exact model:\n")
        print(table(summary(detected)))
        print()
        print(kind_table(detected))
    chart(rows, exact, args.out / "dense_occluders.png")
    print(f"\nwrote {args.out / 'dense_occluders.png'}")
    if args.csv:
        write_csv(rows + [dict(r, model=f"{r['model']} (detector)") for r in detected], args.csv)
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
