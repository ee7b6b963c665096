#!/usr/bin/env python
"""Print a Markdown table of the bundled scenes: render times, shadow fractions,
marker reprojection errors and sizes (the numbers quoted in data/README.md).

    python data/summary.py
"""
from __future__ import annotations

import numpy as np

from pipeline.scenes import SCENES_DIR, list_scenes, load_scene, marker_reprojection


def main():
    rows = ["| scene | planes | objects | markers | h_B/h_A | baseline m | render s (a/b) | truth s | "
            "shadow px % (a/b) | reproj. err px, linear (a/b) | reproj. err px, sRGB (a/b) | size kB |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    total = 0
    for name in list_scenes():
        s = load_scene(name)
        r = s.meta["render"]
        size = sum(f.stat().st_size for f in s.path.iterdir())
        total += size
        sh = []
        for v in "ab":
            vis = s.truth.get("vis", v)
            sh.append(100.0 * np.sum(np.isfinite(vis) & (vis < 0.98)) / vis.size)
        err = {}
        for lin in (True, False):
            res = marker_reprojection(s, linearise=lin)
            err[lin] = "/".join(f"{res[v]['errors'].mean():.3f}" if len(res[v]["errors"]) else "-" for v in "ab")
        base = np.linalg.norm(s.cameras["a"].centre - s.cameras["b"].centre)
        rows.append(f"| {name} | {', '.join(s.plane_ids)} | {', '.join(o['id'] for o in s.objects)} | "
                    f"{len(s.markers)} | {s.height_ratio:.3f} | {base:.2f} | "
                    f"{r['render_seconds']['a']:.1f}/{r['render_seconds']['b']:.1f} | {r['truth_seconds']:.1f} | "
                    f"{sh[0]:.2f}/{sh[1]:.2f} | {err[True]} | {err[False]} | {size / 1024:.0f} |")
    print("\n".join(rows))
    print(f"\ntotal {total / 2**20:.1f} MiB in {SCENES_DIR}")


if __name__ == "__main__":
    main()
