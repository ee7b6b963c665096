"""How the automatic run scales with the photos' size: seconds and peak memory per pair.

For each case (the bundled ``box_markers`` pair resized to a size, or a real pair from
``data/real``), a fresh process warms up on the 640x480 pair (imports, caches) and then
times one run of the case (``pipeline.run_and_save``, outputs written), reporting its
seconds and the process's peak resident memory. The cases alternate, round by round, so
that load that drifts hits each; the table gives the medians and each size's ratio to
the first case's seconds.

    python bench/auto_scaling.py [--rounds 3] [--cases 640x480,4000x3000,playtable]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

from pipeline.scenes import load_real_pair, load_scene

REAL_PAIRS = {"playtable": "middlebury2014_playtable", "playtable_q": "middlebury2014_playtable_q",
              "tum": "tum_fr3_desk_cube"}

# the child: warm up, then time one run of the case and print seconds, peak RSS and status
_CHILD = """
import json, resource, sys, time
from pipeline import DetectionFailed, run_and_save
warm_a, warm_b, a, b, out = sys.argv[1:6]
try:
    run_and_save(warm_a, warm_b, out + "/warm")
except DetectionFailed:
    pass
start = time.perf_counter()
try:
    run_and_save(a, b, out + "/run")
    status = "ok"
except DetectionFailed as exc:
    status = "failed: " + str(exc)[:120]
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "status": status}))
"""


def resized_pair(folder: Path, width: int, height: int) -> tuple[Path, Path]:
    """box_markers resized to ``width`` x ``height`` (``cv2.INTER_CUBIC``), written into ``folder``."""
    scene = load_scene("box_markers")
    paths = []
    for name, src in zip("ab", (scene.image_a_path, scene.image_b_path)):
        path = folder / f"{name}_{width}x{height}.png"
        cv2.imwrite(str(path), cv2.resize(cv2.imread(str(src)), (width, height), interpolation=cv2.INTER_CUBIC))
        paths.append(path)
    return paths[0], paths[1]


def case_pair(case: str, folder: Path) -> tuple[Path, Path]:
    """The two photos of a case: ``WxH`` (box_markers resized) or a real pair's short name."""
    if case in REAL_PAIRS:
        pair = load_real_pair(REAL_PAIRS[case])
        return pair.image_a_path, pair.image_b_path
    try:
        width, height = (int(v) for v in case.split("x"))
    except ValueError:
        raise SystemExit(f"unknown case {case!r}: expected WxH or one of {', '.join(REAL_PAIRS)}") from None
    return resized_pair(folder, width, height)


def time_case(pair: tuple[Path, Path], warm: tuple[Path, Path], out: Path) -> dict:
    """One fresh process's warmed-up run of ``pair``: ``{"seconds", "peak_mb", "status"}``."""
    done = subprocess.run([sys.executable, "-c", _CHILD, str(warm[0]), str(warm[1]), str(pair[0]), str(pair[1]),
                           str(out)], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cases", default="640x480,4000x3000,playtable")
    args = ap.parse_args()
    cases = args.cases.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        warm = resized_pair(tmp, 640, 480)
        pairs = {case: case_pair(case, tmp) for case in cases}
        runs: dict[str, list[dict]] = {case: [] for case in cases}
        for r in range(args.rounds):
            for case in cases:
                runs[case].append(time_case(pairs[case], warm, tmp / f"{case}_{r}"))
    first = statistics.median(run["seconds"] for run in runs[cases[0]])
    print(f"| case | seconds (median of {args.rounds}) | / {cases[0]} | peak MB | status |")
    print("|---|---|---|---|---|")
    for case in cases:
        seconds = statistics.median(run["seconds"] for run in runs[case])
        peak = max(run["peak_mb"] for run in runs[case])
        print(f"| {case} | {seconds:.2f} | {seconds / first:.2f}x | {peak:.0f} | {runs[case][-1]['status']} |")


if __name__ == "__main__":
    main()
