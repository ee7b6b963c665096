"""``shadowpair batch DIR --out OUT``: many pairs, one row each in a summary table.

A pair is a folder holding ``a.*`` and ``b.*`` images (png, jpg, tif) and, if you
have them, correspondences in ``points.json``; a pair without one (or every pair,
with ``--detect``) is run by the automatic detection. Every pair runs on its own; a
failing pair is reported in its row (status ``error``, ``detection failed`` or
``internal error``) and never stops the batch. ``--workers N`` runs pairs in
parallel processes.
"""

from __future__ import annotations

import csv
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from shadow.scene import GeometryError

from .config import Config, ConfigError
from .outputs import POINTS_RUN_OUTPUTS, RUN_OUTPUTS, check_output_folder
from .points_io import InputError

__all__ = ["PairJob", "find_pairs", "run_batch", "SUMMARY_FIELDS"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
SUMMARY_FIELDS = (
    "pair",
    "status",
    "message",
    "seconds",
    "mode",
    "t_detection",
    "t_geometry",
    "t_visibility_a",
    "t_visibility_b",
    "planes",
    "matches",
    "objects",
    "shadow_pixels_a",
    "shadow_pixels_b",
    "warnings",
)


@dataclass(frozen=True)
class PairJob:
    name: str
    image_a: Path
    image_b: Path
    points: Path | None


def _image(folder: Path, stem: str) -> Path | None:
    for suffix in IMAGE_SUFFIXES:
        for candidate in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def find_pairs(root: str | Path) -> list[PairJob]:
    """Every subfolder of ``root`` (and ``root`` itself) that holds an ``a`` and a ``b`` image."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"batch folder '{root}' not found")
    jobs = []
    for folder in [root, *sorted(p for p in root.iterdir() if p.is_dir())]:
        a, b = _image(folder, "a"), _image(folder, "b")
        if a and b:
            points = folder / "points.json"
            jobs.append(PairJob(folder.name if folder != root else root.name, a, b, points if points.is_file() else None))
    if not jobs:
        raise InputError(f"no pairs in '{root}': expected subfolders with a.png and b.png (points.json optional)")
    return jobs


DETECTION_STAGES = ("planes", "objects", "faces", "epipole", "vertices")


def _run_one(job: PairJob, out_root: Path, config: Config, detect: bool = False, overwrite: bool = False,
             protect: tuple = ()) -> dict:
    from .api import DetectionFailed, run_and_save
    from .run import import_for

    import_for(config)  # a pair's seconds are its own, not the first pair's imports
    row = {f: "" for f in SUMMARY_FIELDS}
    row["pair"] = job.name
    automatic = detect or job.points is None
    row["mode"] = "detected" if automatic else "points"
    start = time.perf_counter()
    try:
        result = run_and_save(job.image_a, job.image_b, out_root / job.name, None if automatic else job.points, config,
                              overwrite=overwrite, protect=protect)
    except DetectionFailed as exc:
        row.update(status="detection failed", message=str(exc))
    except (InputError, ConfigError, GeometryError, OSError) as exc:
        row.update(status="error", message=str(exc))
    except Exception as exc:  # one bad pair never stops the batch
        row.update(status="internal error", message=f"{type(exc).__name__}: {exc}")
    else:
        report = result.report
        t = report.timings_s
        detection = report.get("detection", {})
        row.update(
            status="ok",
            t_detection=f"{sum(t.get(k, 0) for k in DETECTION_STAGES):.4f}" if automatic else "",
            matches=detection.get("counts", {}).get("matches", ""),
            t_geometry=f"{t.get('geometry', 0):.4f}",
            t_visibility_a=f"{t.get('visibility_a', 0):.4f}",
            t_visibility_b=f"{t.get('visibility_b', 0):.4f}",
            planes=len(report.planes),
            objects=len(report.objects),
            shadow_pixels_a=report.views[0].shadow_pixels,
            shadow_pixels_b=report.views[1].shadow_pixels,
            warnings=len(report.warnings),
            message="; ".join(report.warnings)[:500],
        )
    row["seconds"] = f"{time.perf_counter() - start:.3f}"
    return row


def _check_outputs(jobs: list[PairJob], out_root: Path, detect: bool, overwrite: bool, protect: tuple) -> None:
    """Refuse the batch (one line) when a pair's outputs or the summary could replace an input
    of any pair, or, without ``overwrite``, an earlier batch's outputs."""
    inputs = [p for job in jobs for p in (job.image_a, job.image_b, job.points)] + list(protect)
    for job in jobs:
        names = RUN_OUTPUTS if detect or job.points is None else POINTS_RUN_OUTPUTS
        check_output_folder(out_root / job.name, names, inputs, overwrite)
    check_output_folder(out_root, ("summary.csv",), inputs, overwrite, previous=("summary.csv",), what="a batch's summary")


def _progress(done: int, total: int, row: dict) -> None:
    width = 30
    filled = int(width * done / total)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {row['pair'][:30]:30s} {row['status']:14s}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _worker_context() -> multiprocessing.context.BaseContext:
    """How the worker processes start: from a fork server where there is one (the default from
    Python 3.14 on), else spawned; never forked from this process. A run keeps thread pools
    (``detectors.parallel``, OpenCV's, OpenBLAS's), and a process forked while threads run
    can deadlock in its child on a lock a thread held (Python 3.12+ warns of it)."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_batch(root: str | Path, out_root: str | Path, config: Config, workers: int = 1, progress: bool = True,
              detect: bool = False, overwrite: bool = False, protect: tuple = ()) -> tuple[Path, list[dict]]:
    """Run every pair under ``root``; write ``OUT/summary.csv``; return its path and rows.

    ``detect``: ignore the pairs' ``points.json`` and detect everything. Every pair's output
    folder is checked before any pair runs (:func:`pipeline.outputs.check_output_folder`):
    none may replace an input, nor, without ``overwrite``, an earlier run's outputs.
    """
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    jobs = find_pairs(root)
    out_root = Path(out_root)
    _check_outputs(jobs, out_root, detect, overwrite, protect)
    out_root.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    if workers == 1:
        for n, job in enumerate(jobs, 1):
            rows[job.name] = _run_one(job, out_root, config, detect, overwrite, protect)
            if progress:
                _progress(n, len(jobs), rows[job.name])
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=_worker_context()) as pool:
            futures = {pool.submit(_run_one, job, out_root, config, detect, overwrite, protect): job for job in jobs}
            for n, future in enumerate(as_completed(futures), 1):
                row = future.result()
                rows[row["pair"]] = row
                if progress:
                    _progress(n, len(jobs), row)
    ordered = [rows[j.name] for j in jobs]
    summary = out_root / "summary.csv"
    with open(summary, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_FIELDS)
        writer.writeheader()
        writer.writerows(ordered)
    return summary, ordered
