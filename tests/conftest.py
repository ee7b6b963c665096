"""Shared fixtures: physical synthetic scenes and their 3D truth, built once per session."""

from __future__ import annotations

import functools
import importlib.abc
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from pipeline import synthetic as syn

SIZE = (200, 150)
ROOT = Path(__file__).resolve().parents[1]


@functools.cache
def scene(kind: str, seed: int = 1) -> syn.Scene3D:
    return syn.make_scene(kind, seed=seed, size=SIZE)


@functools.cache
def truth(kind: str, view: int, seed: int = 1, mu_range=(0.0, 1.0)) -> np.ndarray:
    return syn.truth_visibility(scene(kind, seed), view, mu_range)


def view_inputs(kind: str, view: int, seed: int = 1, noise_px: float = 0.0):
    """(geometry, correspondences, lifted objects) of one view, from exact (or noisy) 2D data."""
    return syn.view_inputs(scene(kind, seed), view, np.random.default_rng(seed), noise_px)


def collinear_points_and_homography(seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Four well-separated collinear points and a strongly projective homography that keeps
    them on one side of its line at infinity, or None for a draw that does not qualify."""
    rng = np.random.default_rng(seed)
    p, q = rng.uniform(0, 500, 2), rng.uniform(0, 500, 2)
    ts = np.sort(rng.uniform(-0.5, 1.5, 4))
    if np.min(np.diff(ts)) < 0.05 or np.linalg.norm(q - p) < 50:
        return None
    pts = p + ts[:, None] * (q - p)
    H = np.eye(3) + rng.normal(0, 0.5, (3, 3))
    H[2, :2] = rng.normal(0, 2e-3, 2)
    w = (np.c_[pts, np.ones(4)] @ H.T)[:, 2]
    if np.any(np.abs(w) < 0.2) or np.any(np.sign(w) != np.sign(w[0])):
        return None
    return pts, H


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class _ScriptFinder(importlib.abc.MetaPathFinder):
    """Finds a bare top-level name as a script in one folder (after every other finder has missed it)."""

    def __init__(self, folder: Path):
        self.folder = folder

    def find_spec(self, fullname, path=None, target=None):
        file = self.folder / f"{fullname}.py"
        if path is None and "." not in fullname and file.is_file():
            return importlib.util.spec_from_file_location(fullname, file)
        return None


def script_module(relpath: str) -> ModuleType:
    """Import a repository script (``bench/auto_run.py``, ``data/generate.py``) as a module.

    Its name is the file's stem, as ``python bench/auto_run.py`` would import a sibling; the
    scripts it imports from its own folder by bare name (``from auto_speed import write_pair``)
    are found there while it loads, as when it runs with its folder as ``sys.path[0]``; the
    packages come from the installed project. ``sys.path`` is left alone. Loaded once per session.
    """
    file = ROOT / relpath
    name = file.stem
    if (loaded := sys.modules.get(name)) is not None and Path(getattr(loaded, "__file__", "")) == file:
        return loaded
    finder = _ScriptFinder(file.parent)
    sys.meta_path.append(finder)
    try:
        spec = importlib.util.spec_from_file_location(name, file)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses and pickling look the module up by name
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        return module
    finally:
        sys.meta_path.remove(finder)
