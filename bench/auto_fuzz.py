"""Fuzz the command line: ``shadowpair run A B`` on odd, damaged and unrelated photo pairs.

Each case is a source pair transformed by a few steps, built deterministically (a case's
random draws are seeded by its name) as ``<out>/cases/<case>/{a,b}.png``:

- sources: the bundled scenes (data/scenes), the real pairs (data/real), the Middlebury
  motorcycle (``skimage.data.stereo_motorcycle``), single ``skimage.data`` photos paired with
  themselves (a step then moves B), and flat, random and tiny synthetic images;
- steps (``OPS``, on both views, or on one with a ``_a`` / ``_b`` suffix, and ``PAIR_OPS``):
  scaling, rotation, flip, crops (``REGIONS``), a shift, a random perspective warp, JPEG,
  blur, noise, gain, pixel formats (gray, BGRA, 16 bit), swapping the views, B = A, B = A
  under the scene's plane homography, and B from another pair.

Every case runs in a fresh interpreter, ``python -m pipeline.cli run a.png b.png --out
<out>/runs/<case>`` with ``SHADOWPAIR_DEBUG=1`` (a bug shows its traceback), under a time limit,
and is classified (``classify``): ``ok``; ``failed`` (exit 2 or 4 and one error line on stderr,
the CLI's contract for bad input and failed detection); ``internal`` (exit 3 or any other
failing status, a traceback, any stderr line but warnings on exit 0, more than one on exit
2 or 4, or exit 0 with no readable report); ``silent_empty`` (exit 0 and a report whose views
A and B both have 0 shadow pixels); ``timeout``. It prints the counts per outcome and every
internal error, silent-empty result and timeout with its message, writes
``<out>/results.jsonl`` (one row a case, as it goes), and exits 1 when any case is internal or
silent-empty, else 0. Without ``--out`` everything is written to a temporary folder, removed
at the end.

``--quick``: ``QUICK``, one case for every op and every kind of source (18 cases, about a
minute on 2 cores). ``--cases``: only the cases whose names match one of the glob patterns.

    python bench/auto_fuzz.py [--out DIR] [--quick] [--timeout S] [--cases PATTERN ...] [--list]
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from pipeline.imageio import read_image
from pipeline.scenes import list_scenes, load_real_pair, load_scene

ROOT = Path(__file__).resolve().parents[1]
OUTCOMES = ("ok", "failed", "internal", "silent_empty", "timeout")
BAD = ("internal", "silent_empty")                  # these make the exit status 1
LISTED = ("internal", "silent_empty", "timeout")    # these are listed one by one

# ----------------------------------------------------------------------------
# sources: name -> () -> (a, b), 8-bit BGR (or gray) images
# ----------------------------------------------------------------------------

REAL_NAMES = {"mb_playtable_q": "middlebury2014_playtable_q", "mb_playtable": "middlebury2014_playtable",
              "tum": "tum_fr3_desk_cube"}
SKIMAGE_PHOTOS = ("astronaut", "coffee", "chelsea", "camera", "brick", "rocket", "coins", "checkerboard", "text",
                  "immunohistochemistry", "hubble_deep_field", "page")


def _scene_pair(name: str):
    sc = load_scene(name)
    return read_image(sc.image_a_path), read_image(sc.image_b_path)


def _real_pair(name: str):
    sc = load_real_pair(REAL_NAMES[name])
    return read_image(sc.image_a_path), read_image(sc.image_b_path)


def _motorcycle():
    import skimage.data

    left, right, _ = skimage.data.stereo_motorcycle()
    return np.ascontiguousarray(left[..., ::-1]), np.ascontiguousarray(right[..., ::-1])


def _skimage_photo(name: str):
    import skimage.data

    im = getattr(skimage.data, name)()
    im = np.ascontiguousarray(im[..., ::-1]) if im.ndim == 3 else im
    return im, im.copy()


def _flat_and_rectangle():
    a = np.full((480, 640, 3), 120, np.uint8)
    b = a.copy()
    cv2.rectangle(b, (300, 200), (340, 260), (0, 0, 255), -1)
    return a, b


def _random_pair():
    rng = np.random.default_rng(0)
    return tuple(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in "ab")


SOURCES: dict[str, Callable[[], tuple[np.ndarray, np.ndarray]]] = {
    **{n: functools.partial(_scene_pair, n) for n in list_scenes()},
    **{n: functools.partial(_real_pair, n) for n in REAL_NAMES},
    "moto": _motorcycle,
    **{f"sk_{n}": functools.partial(_skimage_photo, n) for n in SKIMAGE_PHOTOS},
    "blank": lambda: (np.full((480, 640, 3), 128, np.uint8), np.full((480, 640, 3), 128, np.uint8)),
    "flat_rect": _flat_and_rectangle,
    "random": _random_pair,
}


@functools.cache
def source_pair(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A source's two images (read once; the steps never write into them)."""
    return SOURCES[name]()


# ----------------------------------------------------------------------------
# steps: (op, arg); an op of OPS acts on both views, "<op>_a" / "<op>_b" on one
# ----------------------------------------------------------------------------

# crop regions: (h, w) -> (row slice, column slice)
REGIONS: dict[str, Callable[[int, int], tuple[slice, slice]]] = {
    "low": lambda h, w: (slice(h // 2, h), slice(0, w)),
    "low2": lambda h, w: (slice(h // 3, h), slice(0, w)),
    "low3": lambda h, w: (slice(2 * h // 3, h), slice(0, w)),
    "left": lambda h, w: (slice(0, h), slice(0, w // 2)),
    "right": lambda h, w: (slice(0, h), slice(w // 2, w)),
    "tl": lambda h, w: (slice(0, h // 2), slice(0, w // 2)),
    "tr": lambda h, w: (slice(0, h // 2), slice(w // 2, w)),
    "bl": lambda h, w: (slice(h // 2, h), slice(0, w // 2)),
    "br": lambda h, w: (slice(h // 2, h), slice(w // 2, w)),
    "c": lambda h, w: (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4)),
    "c_low": lambda h, w: (slice(h // 4, h), slice(w // 4, 3 * w // 4)),
    "upper_mid": lambda h, w: (slice(0, 2 * h // 3), slice(w // 5, 4 * w // 5)),
    "c256": lambda h, w: (slice(max(h // 2 - 128, 0), h // 2 + 128), slice(max(w // 2 - 128, 0), w // 2 + 128)),
    "low64": lambda h, w: (slice(max(h - 64, 0), h), slice(w // 2, w // 2 + 64)),
    "tl16": lambda h, w: (slice(0, 16), slice(0, 16)),
    "px1": lambda h, w: (slice(0, 1), slice(0, 1)),
    "rows4": lambda h, w: (slice(h // 2 - 2, h // 2 + 2), slice(0, w)),
    "band80": lambda h, w: (slice(max(h // 2 - 40, 0), h // 2 + 40), slice(0, w)),
    "col60": lambda h, w: (slice(0, h), slice(max(w // 2 - 30, 0), w // 2 + 30)),
}
ROTATIONS = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


def scale(img, f: float, rng=None):
    return cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)


def crop(img, region: str, rng=None):
    rows, cols = REGIONS[region](*img.shape[:2])
    return np.ascontiguousarray(img[rows, cols])


def gain(img, g: float, rng=None):
    """Every channel times ``g``; a 16-bit image stays 16-bit."""
    top = 65535 if img.dtype == np.uint16 else 255
    return np.clip(img.astype(np.float64) * g, 0, top).round().astype(img.dtype)


def noise(img, sigma: float, rng):
    return np.clip(img + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8)


def jpeg(img, quality: int, rng=None):
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


def perspective_warp(img, amount: float, rng):
    """The image under a random homography moving each corner by up to ``amount`` of the size."""
    h, w = img.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = (src + rng.uniform(-amount, amount, (4, 2)) * [w, h]).astype(np.float32)
    return cv2.warpPerspective(img, cv2.getPerspectiveTransform(src, dst), (w, h), borderMode=cv2.BORDER_REFLECT)


def pixel_format(img, fmt: str, rng=None):
    """``gray`` (one channel), ``gray3`` (gray in three channels), ``bgra`` or ``16bit``."""
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    if fmt == "gray":
        return gray
    if fmt == "gray3":
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    if fmt == "bgra":
        return cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    if fmt == "16bit":
        return img.astype(np.uint16) * 257
    raise ValueError(f"unknown pixel format {fmt!r}")


# per-image ops: (image, arg, rng) -> image
OPS: dict[str, Callable] = {
    "x": scale,
    "rot": lambda img, k, rng=None: cv2.rotate(img, ROTATIONS[k]),
    "flip": lambda img, arg=None, rng=None: cv2.flip(img, 1),
    "crop": crop,
    "shift": lambda img, px, rng=None: np.roll(img, px, axis=1),
    "warp": perspective_warp,
    "jpeg": jpeg,
    "blur": lambda img, sigma, rng=None: cv2.GaussianBlur(img, (0, 0), sigma),
    "noise": noise,
    "gain": gain,
    "fmt": pixel_format,
}


def plane_warp(a, b, arg, source: str):
    """B = A under the source scene's first plane homography (every pixel on that plane)."""
    H = np.asarray(load_scene(source).planes[0].homography_ab, float)
    return a, cv2.warpPerspective(a, H, (a.shape[1], a.shape[0]), borderMode=cv2.BORDER_REFLECT)


def other_b(a, b, other: str, source: str):
    """B replaced by another source's B, resized to A's size."""
    return a, cv2.resize(source_pair(other)[1], (a.shape[1], a.shape[0]))


# pair ops: (a, b, arg, source name) -> (a, b)
PAIR_OPS: dict[str, Callable] = {
    "swap": lambda a, b, arg, source: (b, a),
    "same": lambda a, b, arg, source: (a, a.copy()),
    "planewarp": plane_warp,
    "vs": other_b,
}


def step_label(op: str, arg) -> str:
    """A step's part of a case name: ``x0.5``, ``rot90``, ``crop_low``, ``gain1.4_b``, ``swap``."""
    base, _, side = op.partition("_") if op.endswith(("_a", "_b")) else (op, "", "")
    if base in ("crop", "vs"):
        text = f"{base}_{arg}"
    elif base == "fmt":
        text = str(arg)
    elif arg is None:
        text = base
    else:
        text = f"{base}{arg:g}" if isinstance(arg, float) else f"{base}{arg}"
    return f"{text}_{side}" if side else text


def case_name(source: str, steps: tuple) -> str:
    return "_".join([source, *(step_label(op, arg) for op, arg in steps)])


def build_pair(source: str, steps: tuple, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The source's pair with the steps applied in order; random steps draw from ``seed``."""
    rng = np.random.default_rng(seed)
    a, b = source_pair(source)
    for op, arg in steps:
        if op in PAIR_OPS:
            a, b = PAIR_OPS[op](a, b, arg, source)
            continue
        base, side = (op[:-2], op[-1]) if op.endswith(("_a", "_b")) else (op, "ab")
        fn = OPS[base]
        a = fn(a, arg, rng) if "a" in side else a
        b = fn(b, arg, rng) if "b" in side else b
    return a, b


def case_seed(name: str) -> int:
    """A case's seed: from its name, so a case is the same alone, in --quick or in the full set."""
    return zlib.crc32(name.encode())


# ----------------------------------------------------------------------------
# the case table: name -> (source, steps)
# ----------------------------------------------------------------------------

def _grid(sources, step_lists) -> list[tuple[str, tuple]]:
    return [(s, tuple(steps)) for s in sources for steps in step_lists]


def _x(*fs, side=""):
    return [[(f"x{side}", f)] for f in fs]


SCENES = ("box_markers", "multi_objects", "slab", "room_corner", "hard", "curved", "no_markers", "unequal_heights")
ROWS: list[tuple[str, tuple]] = [
    # the sources as they are
    *_grid([*SCENES, *REAL_NAMES, "moto", "blank", "random", "flat_rect"], [[]]),
    # real pairs: scale, rotate, swap, flip B, crop
    *_grid(["mb_playtable_q", "tum"], [*_x(0.5, 0.75, 1.5), [("rot", 90)], [("swap", None)], [("flip_b", None)],
                                       [("crop", "low")], [("crop", "tl")], [("crop", "c")]]),
    *_grid(["mb_playtable_q"], [*_x(0.6, 0.7, 0.8, 0.85, 0.9, 1.2), [("rot", 180)], [("crop", "right")],
                                [("crop", "c_low")]]),
    *_grid(["mb_playtable"], [*_x(0.7), [("crop", "low2")], [("crop", "upper_mid")], [("rot", 90)]]),
    # the motorcycle
    *_grid(["moto"], [*_x(0.5, 0.6, 0.75, 0.8, 0.85, 0.9, 0.95, 1.1, 1.25, 1.5, 2.0), *([("rot", k)] for k in ROTATIONS),
                      *([("crop", r)] for r in ("left", "low", "low3", "tl", "tr", "bl", "br", "c256", "low64")),
                      [("flip_b", None)], [("swap", None)], [("same", None)], [("fmt", "gray")],
                      [("same", None), ("warp_b", 0.06)], [("warp_a", 0.06)]]),
    # single photos against a warped or shifted copy
    *_grid([f"sk_{n}" for n in SKIMAGE_PHOTOS], [[("warp_b", 0.06)]]),
    *_grid([f"sk_{n}" for n in SKIMAGE_PHOTOS[:6]], [[("warp_b", 0.03)], [("warp_b", 0.1)]]),
    *_grid([f"sk_{n}" for n in SKIMAGE_PHOTOS[:4]], [[("shift_b", 12)]]),
    # box_markers: scales, rotations, pixel formats, one view changed
    *_grid(["box_markers"], [*_x(0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.65, 0.7, 0.8, 0.9, 2.0),
                             [("rot", 90)], [("rot", 180)], [("flip_b", None)], [("swap", None)], [("same", None)],
                             [("crop", "tl")], [("crop", "c")], [("x_b", 0.9)], [("fmt", "gray")], [("fmt", "bgra")],
                             [("fmt", "16bit")], [("vs", "moto")], [("jpeg", 10)], [("rot_b", 180)],
                             [("shift_b", 30)], [("crop_a", "left")], [("gain_b", 0.0)], [("gain", 3.0)],
                             [("x", 0.025), ("crop", "tl16")], [("crop", "rows4")]]),
    # the other scenes: scale, crop, rotate, B = A under the plane
    *_grid(SCENES[1:], [*_x(0.4, 0.6, 1.5), [("crop", "low2")], [("rot", 270)], [("rot", 90)]]),
    *_grid(SCENES, [[("planewarp", None)]]),
    *_grid(["multi_objects", "slab", "room_corner"], _x(0.3, 0.5, 0.8)),
    # photo damage and one-view changes on four pairs
    *_grid(["moto", "mb_playtable_q", "tum", "box_markers"],
           [[("jpeg", 20)], [("blur", 2.0)], [("noise", 12.0)], [("gain_b", 1.4)], [("gain_b", 0.5)], [("x_b", 0.5)],
            [("crop", "band80")], [("crop", "col60")], [("fmt", "gray3")]]),
    # degenerate inputs
    ("random", (("crop", "tl16"),)),
    ("blank", (("crop", "px1"),)),
]
CASES: dict[str, tuple[str, tuple]] = {case_name(s, steps): (s, steps) for s, steps in ROWS}

# one case for every op and every kind of source
QUICK = ("box_markers", "moto_x0.5", "box_markers_rot90", "mb_playtable_q_flip_b", "moto_crop_low", "tum_jpeg20",
         "mb_playtable_q_blur2", "box_markers_noise12", "box_markers_gain1.4_b", "box_markers_gray",
         "sk_astronaut_warp0.06_b", "sk_coffee_shift12_b", "moto_swap", "box_markers_same", "multi_objects_planewarp",
         "box_markers_vs_moto", "flat_rect", "box_markers_x0.025_crop_tl16")


def select_cases(quick: bool = False, patterns: list[str] | None = None) -> list[str]:
    """Case names, in table order: all (or QUICK's), those matching a glob pattern when given."""
    names = [n for n in CASES if not quick or n in QUICK]
    if patterns:
        names = [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns)]
    return names


def write_case(name: str, folder: Path) -> tuple[Path, Path]:
    """Build a case's pair and write it as ``folder/a.png`` and ``folder/b.png``."""
    source, steps = CASES[name]
    folder.mkdir(parents=True, exist_ok=True)
    paths = (folder / "a.png", folder / "b.png")
    for p, img in zip(paths, build_pair(source, steps, case_seed(name))):
        if not cv2.imwrite(str(p), img):
            raise RuntimeError(f"case {name}: cannot write {p} ({img.shape} {img.dtype})")
    return paths


# ----------------------------------------------------------------------------
# running and classifying
# ----------------------------------------------------------------------------

def _problem_lines(stderr: str) -> list[str]:
    """stderr's non-empty lines that are not ``shadowpair: warning:`` lines."""
    return [ln.strip() for ln in stderr.splitlines() if ln.strip() and not ln.startswith("shadowpair: warning:")]


def classify(returncode: int | None, stderr: str, report: dict | None) -> tuple[str, str]:
    """(outcome, one-line message) of one CLI run; ``returncode`` None: it ran out of time;
    ``report``: report.json's content, or None when it is missing or unreadable."""
    lines = _problem_lines(stderr)
    last = lines[-1] if lines else ""
    if returncode is None:
        return "timeout", "no exit within the time limit"
    if "Traceback (most recent call last)" in stderr:
        return "internal", f"exit {returncode}, traceback: {last}"
    if returncode == 3:
        return "internal", last or "exit 3"
    if returncode in (2, 4):
        if len(lines) == 1:
            return "failed", lines[0]
        return "internal", f"exit {returncode} with {len(lines)} error lines on stderr: " + " | ".join(lines)[:300]
    if returncode != 0:
        return "internal", f"exit {returncode}: {last}"
    if lines:
        return "internal", f"exit 0 with {len(lines)} non-warning lines on stderr: " + " | ".join(lines)[:300]
    try:
        pixels = [int(report["views"][v]["shadow_pixels"]) for v in "ab"]
    except (TypeError, KeyError, ValueError):
        return "internal", "exit 0 without a readable report.json (views a and b with shadow_pixels)"
    if pixels == [0, 0]:
        n = len(report.get("warnings", []))
        return "silent_empty", f"exit 0 and 0 shadow pixels in both views ({n} warnings)"
    return "ok", f"shadow pixels {pixels[0]} / {pixels[1]}"


def run_cli(a: Path, b: Path, out: Path, timeout_s: float) -> tuple[int | None, str]:
    """``python -m pipeline.cli run a b --out out`` in its own process group: (exit status or None
    on timeout, stderr). On timeout the whole group is killed."""
    env = {**os.environ, "SHADOWPAIR_DEBUG": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "run", str(a), str(b), "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
        return proc.returncode, stderr
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate()
        return None, stderr


def _read_report(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_case(name: str, root: Path, timeout_s: float) -> dict:
    """Build one case under ``root/cases``, run it into ``root/runs`` and classify it: its results row."""
    a, b = write_case(name, root / "cases" / name)
    out = root / "runs" / name
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    returncode, stderr = run_cli(a, b, out, timeout_s)
    seconds = time.perf_counter() - start
    report = _read_report(out / "report.json") if returncode == 0 else None
    outcome, message = classify(returncode, stderr, report)
    if outcome == "timeout":
        message = f"no exit within {timeout_s:g} s"
    row = {"case": name, "source": CASES[name][0], "steps": [list(s) for s in CASES[name][1]], "outcome": outcome,
           "message": message, "returncode": returncode, "seconds": round(seconds, 2)}
    if report is not None:
        row["warnings"] = len(report.get("warnings", []))
    if outcome == "internal":
        row["stderr_tail"] = stderr.strip().splitlines()[-40:]
    return row


def summarize(rows: list[dict]) -> str:
    """The table of counts per outcome, then every listed (bad or timed-out) case with its message."""
    counts = {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES}
    lines = ["| outcome | cases |", "|---|---|", *(f"| {o} | {n} |" for o, n in counts.items()),
             f"| total | {len(rows)} |"]
    listed = [r for r in rows if r["outcome"] in LISTED]
    if listed:
        lines += ["", "internal errors, silent empty results and timeouts:"]
        lines += [f"- {r['case']} ({r['outcome']}): {r['message']}" for r in listed]
    return "\n".join(lines)


def run_all(names: list[str], root: Path, timeout_s: float) -> list[dict]:
    rows = []
    with (root / "results.jsonl").open("w") as f:
        for k, name in enumerate(names, 1):
            row = run_case(name, root, timeout_s)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"[{k}/{len(names)}] {name}: {row['outcome']} ({row['seconds']:.1f} s) {row['message'][:110]}", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="keep the cases, runs and results.jsonl here "
                                                           "(default: a temporary folder, removed at the end)")
    ap.add_argument("--quick", action="store_true", help=f"only the {len(QUICK)} cases of QUICK")
    ap.add_argument("--timeout", type=float, default=120.0, metavar="S", help="seconds per case (default 120)")
    ap.add_argument("--cases", nargs="+", metavar="PATTERN", help="only cases matching a glob pattern, e.g. 'moto_*'")
    ap.add_argument("--list", action="store_true", help="print the selected case names and stop")
    args = ap.parse_args()
    names = select_cases(args.quick, args.cases)
    if args.list:
        print("\n".join(names))
        return 0
    if not names:
        print("no case matches", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        rows = run_all(names, root, args.timeout)
        print(f"\n{len(rows)} cases in {time.perf_counter() - start:.0f} s; results in {root / 'results.jsonl'}"
              + ("" if args.out else " (temporary, removed)"))
        print(summarize(rows))
    return 1 if any(r["outcome"] in BAD for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
